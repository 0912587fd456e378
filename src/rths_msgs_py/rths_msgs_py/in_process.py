"""Loop messages between the nodes of one process, handed over in the process
(``processes: composed``).

rclpy has no intra-process delivery (rclcpp's): a message from one node to another of the
same process goes through the middleware like any other, and each hop costs the receiver a
wake-up, a wait and a take of the executor (measured here, real time at 1024 Hz with the
recorder: the loop container took 773 us of CPU per step over the middleware, 452 us with
the hops in process, 381-428 us with the writes to the middleware after the chain, too:
``benchmarks/cpu_budget.py``; in lock step it runs 14 000 steps/s, against 2 000 for
separate processes). A process that holds publisher and subscribers of a loop topic (the
loop container holds all three loop nodes) enables :class:`InProcessDelivery` for those
topics before its nodes are built; then a :class:`LoopPublisher` still publishes every
message through the middleware, for the other processes (the recorder, a viewer), and
queues its bytes for the subscribers in the process, which
:class:`~rths_msgs_py.loop_executor.LoopExecutor` serves, in order, before it waits.
Those subscribers hold no middleware subscription (rclpy cannot tell one to ignore its own
process's publications, and taking every message twice is what this saves): ``ros2 topic
info`` lists the recorder, not them; :func:`subscriber_count` counts both.

The bytes are the publisher's own (immutable), so a subscriber reads exactly what the
recorder records, and a lock-step run gives the same numbers as over the middleware.
"""
from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable

from rclpy.node import Node
from rclpy.publisher import Publisher

_PROCESS: InProcessDelivery | None = None


class InProcessDelivery:
    """The queue of messages of ``topics`` (names relative to the nodes' namespace) from
    publishers to subscribers of this process, and the outbox of what the process's
    :class:`LoopPublisher` objects send through the middleware: written after the chain in
    the process has answered (the queue is empty), back to back, in the order published.
    A write into Fast DDS costs its caller 10 us a message in a burst and about twice that
    one at a time (its writer thread woken for each, measured here), and a message to
    another process need not delay the next node of the chain."""

    def __init__(self, topics: Iterable[str]) -> None:
        self.topics = frozenset(topics)
        self._subscribers: dict[str, list[Callable[[bytes], None]]] = {}
        self._queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self._outbox: list[tuple[Publisher, object]] = []

    def carries(self, relative_name: str) -> bool:
        return relative_name in self.topics

    def subscribe(self, topic: str, callback: Callable[[bytes], None]) -> None:
        """``callback(raw)`` for each message published on ``topic`` (its resolved name)."""
        self._subscribers.setdefault(topic, []).append(callback)

    def subscribers(self, topic: str) -> int:
        return len(self._subscribers.get(topic, ()))

    def deliver(self, topic: str, raw: bytes) -> None:
        for callback in self._subscribers.get(topic, ()):
            self._queue.append((callback, raw))

    def send_later(self, publisher: Publisher, msg: object) -> None:
        self._outbox.append((publisher, msg))

    @property
    def pending(self) -> bool:
        """Whether messages wait to be served or sent."""
        return bool(self._queue) or bool(self._outbox)

    def serve(self, until: float) -> None:
        """Call the queued callbacks in order, those they queue too, until the queue is
        empty or the monotonic clock passes ``until`` (s): a lock-step chain queues its
        next message as it serves one, and the executor's own entities must have their
        turn. Then send the outbox."""
        queue = self._queue
        while queue:
            callback, raw = queue.popleft()
            callback(raw)
            if time.monotonic() >= until:
                break
        self.send()

    def send(self) -> None:
        """Write the outbox into the middleware."""
        outbox, self._outbox = self._outbox, []
        for publisher, msg in outbox:
            publisher.publish(msg)


def deliver_in_process(topics: Iterable[str]) -> InProcessDelivery:
    """Enable in-process delivery of ``topics`` for the nodes built from now on in this
    process (one delivery per process, as one executor spins it)."""
    global _PROCESS
    _PROCESS = InProcessDelivery(topics)
    return _PROCESS


def process_delivery() -> InProcessDelivery | None:
    """This process's delivery, if one is enabled."""
    return _PROCESS


def stop_delivering() -> None:
    """Nodes built from now on publish and subscribe through the middleware only."""
    global _PROCESS
    _PROCESS = None


class LoopPublisher:
    """A loop node's publisher: through the middleware, and where the process delivers in
    process (:class:`InProcessDelivery`), to its subscribers there directly (a topic it
    carries, serialized messages) and to the middleware after the chain has answered. A
    loop topic the process does not carry (the command to a lab's driver in another
    process) is the chain's next hop: written at once, after what waits in the outbox (the
    recorder receives the process's messages in the order published: its receive times
    tell which hop was late). ``side``: a topic off the loop
    (diagnostics, the NS state, the truth), written after the chain where the process
    delivers in process. ``event_callbacks``: rclpy's (None: its default QoS-event
    handlers)."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: object,
                 event_callbacks: object = None, side: bool = False) -> None:
        self.publisher: Publisher = node.create_publisher(msg_type, topic, qos,
                                                          event_callbacks=event_callbacks)
        self.topic_name = self.publisher.topic_name
        self._delivery = process_delivery()
        self._local = self._delivery is not None and self._delivery.carries(topic)
        self._later = self._local or side

    def publish(self, msg: object) -> None:
        if self._delivery is None:
            self.publisher.publish(msg)
        elif self._later:
            if self._local:
                self._delivery.deliver(self.topic_name, msg)
            self._delivery.send_later(self.publisher, msg)
        else:
            self._delivery.send()
            self.publisher.publish(msg)

    def get_subscription_count(self) -> int:
        """Subscribers through the middleware and in this process."""
        local = self._delivery.subscribers(self.topic_name) if self._local else 0
        return self.publisher.get_subscription_count() + local

    def wait_for_all_acked(self, timeout: object) -> bool:
        if self._delivery is not None:
            self._delivery.send()
        return self.publisher.wait_for_all_acked(timeout)


def subscribe_loop(node: Node, msg_type: type, topic: str, callback: Callable[[bytes], None],
                   qos: object) -> object:
    """Subscribe ``callback(raw)`` to a loop topic: in the process where
    :class:`InProcessDelivery` carries it, else through the middleware (``raw=True``)."""
    delivery = process_delivery()
    if delivery is not None and delivery.carries(topic):
        delivery.subscribe(node.resolve_topic_name(topic), callback)
        return None
    return node.create_subscription(msg_type, topic, callback, qos, raw=True)


def subscriber_count(node: Node, topic: str) -> int:
    """Subscribers of ``topic`` (resolved name) through the middleware and in this process."""
    delivery = process_delivery()
    local = delivery.subscribers(topic) if delivery is not None else 0
    return node.count_subscribers(topic) + local
