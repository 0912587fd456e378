"""ROS 2 node of the numerical substructure: publishes the desired interface motion each step
and consumes the measured force.

Lock-step: step n+1 is computed when the measurement of step n arrives. Real-time: at the
absolute deadlines of :class:`~rths_msgs_py.loop_schedule.DeadlinePacer` the NS advances with
the newest measured force, from the first measurement on (until the loop has closed once, it
holds step 0); when the chain answers within the period (or the ``measurement_grace`` after
it) that is the measurement of the step before, as in lock step. Either way a measurement
missing too long ends the run with a clear message (exit code 3); the recorder keeps what it
has. A second graph in the ROS domain (more than one publisher on a loop topic) ends it too
(exit code 4).
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from rths_msgs_py import conversions as cv
from rths_msgs_py.in_process import LoopPublisher, subscribe_loop, subscriber_count
from rths_msgs_py.loop_schedule import DeadlinePacer, MachineLoad, RealtimeStats
from rths_msgs_py.node_support import (LOOP_DEFAULTS, NODE_OPTIONS, LoopSettings,
                                       create_side_publisher, flush_publishers,
                                       Watchdog, read_parameters, run_node)
from rths_msgs_py.qos import control_loop_qos, diagnostics_qos
from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_msgs_py.topics import COMMAND, DESIRED, DIAGNOSTICS, MEASUREMENT, STRUCTURE

from rths_numerical.divergence import EXIT_DIVERGED, ClippingWatch, divergence_code, \
    divergence_message
from rths_numerical.factory import DEFAULTS, substructure_from_parameters
from rths_numerical.trajectory import TrajectorySource

NODE_DEFAULTS: dict[str, object] = {
    **LOOP_DEFAULTS, **DEFAULTS,
    'recorders': 0,             # recorders that must see every topic before step 0
    'startup_timeout': 30.0,    # s to wait for the rest of the graph
    # real time: periods past a deadline to wait for the answer to the last step before
    # going on with the newest measurement (loop_schedule.DeadlinePacer), in [0, 0.5)
    'measurement_grace': 0.4,
    # m, per actuator (one value: each): a tracking error beyond it ends the run as diverged
    # (rths_numerical.divergence; rths writes the reference interface peak + 1 mm); 0: none
    'divergence_bound': [0.0],
}

EXIT_STALLED = 3
EXIT_CONFLICT = 4  # another graph in the ROS domain
EXIT_BAD_INPUT = 5  # a measurement that is not of this run (names, sizes)
#: what a measurement must carry, for the messages that refuse one (README: the hardware path)
STAMP_RULE = ('a measurement carries the stamp of the step it answers (header.stamp = step x '
              'dt, copied from that step\'s command), not the hardware\'s clock')
#: s: answers of no published step, with no answer of one since, for this long end the run
#: (one is a stale message a restarted driver still holds; a second of them is its clock);
#: a loop publisher of a QoS no reader matches, for this long, ends the start-up
FOREIGN_STAMP_GRACE = 1.0
#: Steps of desired motion kept to check a measurement against (real time answers late)
DESIRED_KEPT = 1024
#: Steps between looks for a subscriber of the NS state (a recorder is there from step 0;
#: a viewer that joins later gets it within this many steps).
STRUCTURE_CHECK_EVERY = 256


class NumericalSubstructureNode(Node):
    LOOP_NODE = True  # run_node gives it real-time scheduling in real time
    def __init__(self, **kwargs: object) -> None:
        super().__init__('numerical_substructure', **NODE_OPTIONS, **kwargs)
        params = read_parameters(self, NODE_DEFAULTS)
        self.loop = LoopSettings.from_parameters(params)
        self.recorders = int(params['recorders'])
        self.startup_timeout = float(params['startup_timeout'])
        self.ns = substructure_from_parameters(params, self.loop.dt)
        self.codec = cv.LoopCodec(self.loop.names, self.loop.dt)
        self.divergence_bound = _bound(params['divergence_bound'], self.loop.names)
        self._desired_kept = np.zeros((DESIRED_KEPT, len(self.loop.names)))
        self.done = Future()
        qos = control_loop_qos()
        self.pub = LoopPublisher(self, cv.JointTrajectory, DESIRED.relative_name, qos)
        self.diag = create_side_publisher(self, cv.DiagnosticArray,
                                          DIAGNOSTICS.relative_name, diagnostics_qos())
        # the NS state (J4-J9); an actuator test has no structure to publish
        self.structure_pub = create_side_publisher(self, cv.JointState, STRUCTURE.relative_name,
                                                   qos) \
            if not isinstance(self.ns, TrajectorySource) else None
        self._structure_codec = cv.StructureCodec(self.ns.structure.dof_names, self.loop.dt) \
            if self.structure_pub is not None else None
        self.sub = subscribe_loop(self, cv.JointState, MEASUREMENT.relative_name,
                                  self._on_measurement, qos)
        self._ready_recorders: set[str] = set()
        self._structure_wanted = False
        # the recorders' readiness before the start; the stages' clipping during the run
        self.clipping = ClippingWatch(self.loop.names, self.loop.dt) \
            if self.divergence_bound is not None else None
        self._diagnostics_sub = self.create_subscription(
            cv.DiagnosticArray, DIAGNOSTICS.relative_name, self._on_diagnostics,
            diagnostics_qos()) if self.recorders or self.clipping is not None else None
        self._command_topic = self.resolve_topic_name(COMMAND.relative_name)
        self._measurement_topic = self.resolve_topic_name(MEASUREMENT.relative_name)
        self.watchdog = Watchdog()
        self.started = False
        self._progress_every = max(1, self.ns.n_steps // 10)
        self._latest_force = np.zeros(len(self.loop.names))
        self._latest_step = -1
        self._seen_step = -1  # the newest measurement step a tick has seen
        self._missed = 0
        self._foreign_stamp: str | None = None  # the first measurement of no published step
        self._foreign_since: float | None = None  # when, since the last answer of one
        self._mismatch_since: float | None = None  # a publisher of a QoS no reader matches
        self._ending = False  # real time: the last step taken, its measurement awaited
        self._end_wait = 0
        self.stats = RealtimeStats(self.loop.dt)
        self.load: MachineLoad | None = None  # real time: from the loop's start
        grace = float(params['measurement_grace'])
        if not 0.0 <= grace < 0.5:
            raise ValueError(f'measurement_grace must be in [0, 0.5) periods, got {grace}')
        self.pacer = DeadlinePacer(self.loop.dt, self._tick, ready=self._answered,
                                   grace=grace * self.loop.dt) \
            if self.loop.mode == 'realtime' else None
        self.scheduling: dict[str, str] = {}  # run_node's, in real time
        self._startup_timer = self.create_timer(0.02, self._check_startup)
        self.get_logger().info(
            f'{self.ns.name}, {self.ns.n_steps} steps of {self.loop.dt:g} s, '
            f'{self.loop.mode}; waiting for the graph')

    # -- startup -------------------------------------------------------------------------
    def _absent_nodes(self) -> list[str]:
        """The loop nodes the NS has not seen at all, by the topics they serve (what a
        start-up that times out names first: the likely cause, not the counts)."""
        absent = []
        if self.count_publishers(self._command_topic) < 1:
            absent.append(f'the compensator (no publisher of {self._command_topic})')
        if self.count_publishers(self._measurement_topic) < 1:
            absent.append(f'the actuator (no publisher of {self._measurement_topic}: the '
                          'simulated one, or the lab\'s driver, started in this ROS domain?)')
        if not absent and len(self._ready_recorders) < self.recorders:  # not for want of them
            absent.append(f'{self.recorders - len(self._ready_recorders)} recorder(s) not '
                          'ready')
        return absent

    def _missing_peers(self) -> list[str]:
        """What the graph still lacks: the compensator and the actuator, and each recorder
        on every topic (a recorder discovered late would miss the first steps)."""
        missing = []
        wanted = 1 + self.recorders
        if self.pub.get_subscription_count() < wanted:
            missing.append(f'{wanted} subscriber(s) of {self.pub.topic_name} (have '
                           f'{self.pub.get_subscription_count()})')
        if self.structure_pub is not None and \
                self.structure_pub.get_subscription_count() < self.recorders:
            missing.append(f'{self.recorders} subscriber(s) of {self.structure_pub.topic_name}')
        if self.count_publishers(self._command_topic) < 1 or \
                subscriber_count(self, self._command_topic) < wanted:
            missing.append(f'a publisher and {wanted} subscriber(s) of {self._command_topic}')
        if self.count_publishers(self._measurement_topic) < 1 or \
                subscriber_count(self, self._measurement_topic) < wanted:
            missing.append(f'a publisher and {wanted} subscriber(s) of '
                           f'{self._measurement_topic}')
        if len(self._ready_recorders) < self.recorders:
            missing.append(f'{self.recorders} recorder(s) matched on every loop topic (have '
                           f'{len(self._ready_recorders)})')
        return missing

    def _qos_mismatches(self) -> list[str]:
        """Publishers on the loop topics whose QoS the loop's readers cannot match (DDS only
        warns on the reader's side, in another process's log)."""
        from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

        wanted = control_loop_qos()
        found = []
        for topic in (self.pub.topic_name, self._command_topic, self._measurement_topic):
            for info in self.get_publishers_info_by_topic(topic):
                qos = info.qos_profile
                bad = []
                if wanted.durability == DurabilityPolicy.TRANSIENT_LOCAL and \
                        qos.durability == DurabilityPolicy.VOLATILE:
                    bad.append('durability volatile')
                if qos.reliability == ReliabilityPolicy.BEST_EFFORT:
                    bad.append('reliability best effort')
                if bad:
                    found.append(f'the publisher of {topic} in node {info.node_namespace}/'
                                 f'{info.node_name} offers {" and ".join(bad)}, which the '
                                 'loop\'s readers (reliable, transient local: '
                                 'rths_msgs_py.qos.control_loop_qos) cannot match: publish '
                                 'with that QoS')
        return found

    def _on_diagnostics(self, msg: cv.DiagnosticArray) -> None:
        for status in msg.status:
            if self.started:
                if self.clipping is None or self.done.done():
                    return
                stopped = self.clipping.update(
                    status.name.rsplit('/', 1)[-1], cv.step_of(msg.header.stamp, self.loop.dt),
                    {kv.key: kv.value for kv in status.values})
                if stopped:
                    self.finish(EXIT_DIVERGED, cv.ERROR, stopped)
            elif status.name.endswith('recorder') and \
                    any(kv.key == 'ready' and kv.value == 'true' for kv in status.values):
                self._ready_recorders.add(status.name)

    def _other_graph_found(self) -> bool:
        """End the run if a loop topic has more than this graph's one publisher: a second
        graph in the ROS domain, whose compensator would command the same actuator. Checked
        before the start and, as DDS discovery may take a while, during the run."""
        topics = (self.pub.topic_name, self._command_topic, self._measurement_topic)
        counts = {topic: self.count_publishers(topic) for topic in topics}
        others = [f'{n} publishers on {topic}' for topic, n in counts.items() if n > 1]
        if others and not self.done.done():
            self.finish(EXIT_CONFLICT, cv.ERROR,
                        f'{"stopped" if self.started else "refusing to start"} at step '
                        f'{self.ns.step}: {"; ".join(others)} (expected 1 each): another RTHS '
                        f'graph runs in ROS domain {os.environ.get("ROS_DOMAIN_ID", "0")}; stop '
                        'it or set another ROS_DOMAIN_ID; the actuator holds its last command')
        return bool(others)

    def _check_startup(self) -> None:
        if self._other_graph_found():
            return
        missing = self._missing_peers()
        if missing:
            # a publisher the loop's readers cannot match never will: said at once, cause
            # first (a moment's grace for a right one still being discovered beside it)
            mismatches = self._qos_mismatches()
            now = time.monotonic()
            if not mismatches:
                self._mismatch_since = None
            elif self._mismatch_since is None:
                self._mismatch_since = now
            if mismatches and now - self._mismatch_since > FOREIGN_STAMP_GRACE:
                self.finish(EXIT_STALLED, cv.ERROR, 'refusing to start: '
                            + '; '.join(mismatches) + f'; missing: {"; ".join(missing)}')
            elif self.watchdog.idle_for() > self.startup_timeout:
                absent = self._absent_nodes()
                self.finish(EXIT_STALLED, cv.ERROR, 'startup timed out after '
                            f'{self.startup_timeout:g} s in ROS domain '
                            f'{os.environ.get("ROS_DOMAIN_ID", "0")}: '
                            + (f'not seen: {"; ".join(absent)}; ' if absent else '')
                            + f'missing: {"; ".join(missing)}')
            return
        # what only the start-up needed goes: a cancelled timer stays in every wait set
        self.destroy_timer(self._startup_timer)
        if self._diagnostics_sub is not None and self.clipping is None:
            self.destroy_subscription(self._diagnostics_sub)
        self.started = True
        self.watchdog.progress()
        self.get_logger().info('every peer matched: the loop starts')  # graph.LOOP_STARTED
        if self.pacer is None:
            self._publish(self.ns.start())
            self.create_timer(0.05, self._check_stall)
            return
        self.create_timer(1.0, self._report_stats)
        self.load = MachineLoad()
        self._publish(self.ns.start())
        self.pacer.start()

    # -- loop ------------------------------------------------------------------------------
    def _publish(self, motion: InterfaceMotion) -> None:
        self.pub.publish(self.codec.desired_cdr(motion))
        # the rest is off the loop's critical path: the compensator is already at work
        n = motion.step
        self._desired_kept[n % DESIRED_KEPT] = motion.position
        self.ns.prepare_next()
        if self.structure_pub is not None and n % STRUCTURE_CHECK_EVERY == 0:
            self._structure_wanted = self.structure_pub.get_subscription_count() > 0
        if self._structure_wanted:
            state = self.ns.state
            self.structure_pub.publish(self._structure_codec.cdr(n, state.x, state.v))
        if n % self._progress_every == 0 and n > 0:
            self.get_logger().info(f'step {n}/{self.ns.n_steps} ({100 * n // self.ns.n_steps} %)')
            self._diagnose(cv.OK, 'running', {'step': n, 'n_steps': self.ns.n_steps})

    def _on_measurement(self, msg: bytes) -> None:
        if self.done.done():
            return
        try:
            m = self.codec.measurement(msg, exact=True)
        except cv.StampError as exc:  # another clock's, however near a step
            self._foreign(f'a measurement whose {exc} answers no step the NS published')
            return
        except ValueError as exc:  # not this run's: end it, with the end-of-run message
            self.finish(EXIT_BAD_INPUT, cv.ERROR, f'refusing a measurement: {exc}; the '
                        'actuator holds its last command')
            return
        if not 0 <= m.step <= self.ns.step:
            self._foreign(f'a measurement stamped as step {m.step} answers no step the NS '
                          f'published (it is at step {self.ns.step})')
            return
        self._foreign_since = None
        if self._diverged(m):
            return
        if self.loop.mode == 'realtime':
            if m.step > self._latest_step:
                self._latest_step, self._latest_force = m.step, m.force
            return
        if m.step != self.ns.step:
            return  # a late duplicate of a step already taken
        if self.ns.finished:
            self.finish(0, cv.OK, f'finished {self.ns.n_steps} steps')
            return
        self._publish(self.ns.advance(m.force))
        self.watchdog.progress()

    def _foreign(self, what: str) -> None:
        """A measurement of no published step: ignored, said once, and timed (for
        :meth:`_foreign_stamps_persist`)."""
        if self._foreign_stamp is None:
            self._foreign_stamp = f'{what}: {STAMP_RULE}'
            self.get_logger().error(self._foreign_stamp + '; ignoring such measurements')
        if self._foreign_since is None:
            self._foreign_since = time.monotonic()

    def _diverged(self, m: Measurement) -> bool:
        """End the run if the measurement of step ``m.step`` says the loop diverged
        (:mod:`rths_numerical.divergence`, the batch's rule)."""
        if self.divergence_bound is None or self.ns.step - m.step >= DESIRED_KEPT:
            return False
        desired = self._desired_kept[m.step % DESIRED_KEPT]
        if not divergence_code(desired, m.position, self.divergence_bound):
            return False
        self.finish(EXIT_DIVERGED, cv.ERROR, divergence_message(
            m.step, self.loop.dt, self.loop.names, desired, m.position, self.divergence_bound))
        return True

    def _foreign_stamps_persist(self) -> bool:
        """End the run if the measurements have answered no published step for
        FOREIGN_STAMP_GRACE s (a driver stamping with its own clock), rather than wait out
        the start-up or stall timeout."""
        since = self._foreign_since
        if since is None or self.done.done() or time.monotonic() - since < FOREIGN_STAMP_GRACE:
            return False
        self.finish(EXIT_BAD_INPUT, cv.ERROR,
                    f'refusing the measurements: for {FOREIGN_STAMP_GRACE:g} s none answered a '
                    f'step the NS published ({self._foreign_stamp}); the actuator holds its '
                    'last command')
        return True

    def _check_stall(self) -> None:
        # Until the first measurement, DDS matching may still be under way: allow the
        # start-up timeout for step 0, the stall timeout for every later step.
        timeout = self.loop.stall_timeout if self.ns.step > 0 else self.startup_timeout
        if self._other_graph_found() or self._foreign_stamps_persist():
            return
        if not self.done.done() and self.watchdog.idle_for() > timeout:
            self.finish(EXIT_STALLED, cv.ERROR,
                        f'stalled: no measurement of step {self.ns.step} within '
                        f'{timeout:g} s; the actuator holds its last command'
                        + (f' ({self._foreign_stamp})' if self._foreign_stamp else ''))

    def _answered(self) -> bool:
        """Real time: whether the measurement of the step last published has arrived."""
        return self._latest_step >= self.ns.step

    def _tick(self) -> None:
        if self.done.done() or self._foreign_stamps_persist():
            return
        if self._latest_step < 0:
            # The loop has not closed yet: the compensator's and the actuator's own DDS
            # matching may still be under way (the NS sees only its own). Hold step 0.
            if self.watchdog.idle_for() > self.startup_timeout:
                self.finish(EXIT_STALLED, cv.ERROR, f'stalled: no measurement within '
                            f'{self.startup_timeout:g} s of the start'
                            + (f' ({self._foreign_stamp})' if self._foreign_stamp else ''))
            return
        if self._ending:
            # the last step's measurement, still on its way: the recording is to hold it
            self._end_wait += 1
            if self._latest_step >= self.ns.step:
                self.finish(0, cv.OK, f'finished {self.ns.n_steps} steps')
            elif self._end_wait * self.loop.dt > self.loop.stall_timeout:
                # past the last step nothing is paced: the lab's node has the stall timeout
                self.finish(EXIT_STALLED, cv.ERROR, f'no measurement of the last step '
                            f'{self.ns.step} within {self._end_wait} periods of the end '
                            f'(watchdog.stall_timeout {self.loop.stall_timeout:g} s)')
            return
        self.stats.tick(self.pacer.last_deadline)
        # The loop's latency keeps the latest measurement a few steps behind the NS; what
        # must not stop is its progress: a tick without a newer one is a missed step.
        self.stats.lag(self.ns.step - self._latest_step)
        if self._latest_step > self._seen_step:
            self._seen_step = self._latest_step
            self._missed = 0
        else:
            self._missed += 1
            if self._missed > self.loop.max_missed_steps:
                self.finish(EXIT_STALLED, cv.ERROR,
                            f'no new measurement for {self._missed} steps at step '
                            f'{self.ns.step} (the latest is of step {self._latest_step}); '
                            'the actuator holds its last command')
                return
        if self.ns.finished:
            if self._latest_step >= self.ns.step:
                self.finish(0, cv.OK, f'finished {self.ns.n_steps} steps')
            else:
                self._ending, self._end_wait = True, 0
            return
        self._publish(self.ns.advance(self._latest_force))

    def _report_stats(self) -> None:
        if self._other_graph_found():
            return
        self._diagnose(cv.OK, 'running', {'step': self.ns.step, **self._timing()})

    def _timing(self) -> dict[str, object]:
        """The loop's timing and what the machine gave it, so far (real time)."""
        if self.load is None:
            return {**self.stats.as_dict(), **self.scheduling}
        self.load.sample(self.stats.misses)
        return {**self.stats.as_dict(), **self.load.as_dict(), **self.scheduling}

    # -- end -------------------------------------------------------------------------------
    def _diagnose(self, level: bytes, message: str, values: dict) -> None:
        self.diag.publish(cv.diagnostic_array(self.get_fully_qualified_name(), level, message,
                                              values, self.ns.step, self.loop.dt))

    def finish(self, code: int, level: bytes, message: str) -> None:
        """End the run: tell the graph (the recorder stops on it) and complete ``done``."""
        if self.done.done():
            return
        values = {'state': 'finished' if code == 0 else 'failed', 'last_step': self.ns.step,
                  'exit_code': code}
        if self.pacer is not None:
            values.update(self._timing())
        self._diagnose(level, message, values)
        log = self.get_logger().info if code == 0 else self.get_logger().error
        log(message)
        self.done.set_result(code)

    def close(self) -> None:
        flush_publishers(self, (self.pub, self.diag, self.structure_pub))


def _bound(values: object, names: list[str]) -> np.ndarray | None:
    """The ``divergence_bound`` parameter (m): one value or one per actuator, positive, or 0
    for no check (None)."""
    bound = np.atleast_1d(np.asarray(values, dtype=float))
    if len(bound) not in (1, len(names)) or not np.isfinite(bound).all() or (bound < 0).any():
        raise ValueError(f'divergence_bound must be one value or one per actuator {names}, '
                         f'in m, >= 0 (0: no check), got {list(bound)}')
    if not bound.any():
        return None
    if not bound.all():
        raise ValueError(f'divergence_bound: either every actuator\'s bound is 0 (no check) or '
                         f'none is, got {list(bound)}')
    return np.broadcast_to(bound, (len(names),)).copy()


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(NumericalSubstructureNode, args))


if __name__ == '__main__':
    main()
