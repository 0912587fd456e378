"""The executor the node executables spin (:class:`LoopExecutor`)."""
from __future__ import annotations

import time

from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.subscription import Subscription
from rclpy.task import Future

from rths_msgs_py.in_process import InProcessDelivery

MESSAGE_ONLY = Subscription.CallbackType.MessageOnly


class LoopExecutor(Executor):
    """A single-threaded executor whose wait set is built once, not on every spin.

    rclpy's SingleThreadedExecutor gathers every entity of every node, enters each handle
    and builds a new wait set on each spin, in Python: at a loop node's two wake-ups per step
    that was a large share of its time. Like rclcpp's StaticSingleThreadedExecutor, this one
    collects the entities again only when woken for a change (a node added or removed, an
    entity created: rclpy wakes the executor for both) and otherwise only re-adds them to
    the same wait set. Subscriptions, timers, services, node guard conditions and waitables
    (QoS events) are served, one ready entity after another, in the calling thread; their
    callbacks must be plain functions. A ready subscription is taken until it is empty: a
    node behind its publisher (real time, a busy machine) would otherwise take one message
    per spin and act on ever older ones. Entities created or destroyed by a callback count
    from the next spin; other threads must not destroy entities while it spins.

    Services and QoS events (waitables) are waited on once every :attr:`HOUSEKEEPING` s, not
    in every wait: in rmw_fastrtps a wait costs about 1.5 us per entity in its set, and a
    node's parameter services and its publishers' and subscriptions' event handlers are a
    dozen and more, against the loop's two or three subscriptions (a real-time NS spins five
    times a period; measured here, a spin of the compensator's entities 44 us, of its
    subscriptions and timer alone 12 us). A wait without them is bounded by the next one
    with them, so a parameter request or an incompatible-QoS event is served within
    :attr:`HOUSEKEEPING` s, at any rate of the loop.

    With an ``in_process`` delivery (:mod:`rths_msgs_py.in_process`: the loop nodes of one
    process), a spin that finds messages queued serves them, without a wait, until the
    next housekeeping is due: a lock-step chain in one process never leaves that queue
    empty, and the middleware's entities (timers, the end of the run, a signal's wake-up)
    are then waited on, without blocking, once per :attr:`HOUSEKEEPING`.
    """

    #: Messages taken from one subscription per spin at most (a bound, not a queue depth).
    MAX_TAKES = 1000
    #: s: how often services and QoS events are waited on too.
    HOUSEKEEPING = 0.01

    def __init__(self, *, context: Context | None = None,
                 in_process: InProcessDelivery | None = None) -> None:
        super().__init__(context=context)
        self._in_process = in_process
        self._entities: tuple | None = None
        self._housekeeping_due = 0.0  # monotonic s

    def wake(self) -> None:
        self._entities = None  # collect again: something changed (or only a wake-up)
        super().wake()

    def _collect(self) -> tuple:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.waitable import NumberOfEntities

        subs, timers, services, guards, waitables = [], [], [], [self._guard], []
        for node in self.get_nodes():
            if list(node.clients):
                raise TypeError(f'LoopExecutor serves no service clients ({node.get_name()})')
            subs += node.subscriptions
            timers += node.timers
            services += node.services
            guards += node.guards
            waitables += node.waitables
        counts = NumberOfEntities(len(subs), len(guards), len(timers), 0, len(services))
        for waitable in waitables:
            counts += waitable.get_num_entities()
        with self._context.handle:
            wait_set = _rclpy.WaitSet(counts.num_subscriptions, counts.num_guard_conditions,
                                      counts.num_timers, counts.num_clients,
                                      counts.num_services, counts.num_events,
                                      self._context.handle)
        return (wait_set, {s.handle.pointer: s for s in subs},
                {t.handle.pointer: t for t in timers}, {s.handle.pointer: s for s in services},
                {g.handle.pointer: g for g in guards}, waitables)

    def spin_once_until_future_complete(self, future: Future,
                                        timeout_sec: float | None = None) -> None:
        """One spin (what ``Executor.spin_until_future_complete`` calls)."""
        from rclpy.executors import TimeoutObject
        self.spin_once(timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject)
                       else timeout_sec)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        local = self._in_process
        if local is None or not local.pending:
            self._spin_middleware(timeout_sec)
            return
        if time.monotonic() >= self._housekeeping_due:
            self._spin_middleware(0.0)  # the middleware's turn first, without waiting
        local.serve(until=self._housekeeping_due)

    def _spin_middleware(self, timeout_sec: float | None) -> None:
        from rclpy.executors import ExternalShutdownException

        if self._entities is None:
            self._entities = self._collect()
        wait_set, subs, timers, services, guards, waitables = self._entities
        wait_set.clear_entities()
        for sub in subs.values():
            wait_set.add_subscription(sub.handle)
        for timer in timers.values():
            wait_set.add_timer(timer.handle)
        for guard in guards.values():
            wait_set.add_guard_condition(guard.handle)
        now = time.monotonic()
        housekeeping = now >= self._housekeeping_due
        if housekeeping:
            self._housekeeping_due = now + self.HOUSEKEEPING
            for service in services.values():
                wait_set.add_service(service.handle)
            for waitable in waitables:
                waitable.add_to_wait_set(wait_set)
            timeout = -1 if timeout_sec is None or timeout_sec < 0 else timeout_sec
        else:  # at most until the next wait that has them
            left = self._housekeeping_due - now
            timeout = left if timeout_sec is None or timeout_sec < 0 else min(timeout_sec, left)
        wait_set.wait(-1 if timeout < 0 else int(timeout * 1e9))
        if not self._context.ok():
            raise ExternalShutdownException()
        # A callback that creates or destroys an entity wakes the executor (rclpy does), which
        # drops the collected entities: the rest of this wait is served at the next spin,
        # from entities collected again, not from a list that may hold a destroyed one.
        for pointer in wait_set.get_ready_entities('timer'):
            timer = timers.get(pointer)
            if timer is not None and timer.handle.is_timer_ready():
                timer.handle.call_timer()
                timer.callback()
                if self._entities is None:
                    return
        for pointer in wait_set.get_ready_entities('subscription'):
            sub = subs.get(pointer)
            if sub is None:
                continue
            only_message = sub._callback_type is MESSAGE_ONLY  # noqa: SLF001
            for _ in range(self.MAX_TAKES):  # all that waits: one per spin lets a queue grow
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                sub.callback(taken[0]) if only_message else sub.callback(*taken)
                if self._entities is None:
                    return
        for pointer in wait_set.get_ready_entities('guard_condition'):
            guard = guards.get(pointer)
            if guard is not None and guard is not self._guard and guard.callback:
                guard.callback()
                if self._entities is None:
                    return
        if not housekeeping:
            return
        for pointer in wait_set.get_ready_entities('service'):
            service = services.get(pointer)
            request, header = service.handle.service_take_request(service.srv_type.Request)
            if header is not None:
                service.send_response(service.callback(request, service.srv_type.Response()),
                                      header)
                if self._entities is None:
                    return
        for waitable in waitables:
            if waitable.is_ready(wait_set):
                _run(waitable.execute(waitable.take_data()))
                if self._entities is None:
                    return


def _run(coroutine) -> None:
    """Run a coroutine that does not wait on anything (a waitable's execute) to its end."""
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()
    raise RuntimeError('a waitable awaited something; LoopExecutor cannot serve it')
