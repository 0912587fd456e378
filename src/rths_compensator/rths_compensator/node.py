"""ROS 2 node of the compensator: desired interface motion in, displacement command out.

``algorithm`` (see :data:`rths_compensator.registry.ALGORITHMS`) and the algorithm's
parameters come from a ROS 2 parameter file (see :mod:`rths_compensator.registry`). Each
desired step is compensated on arrival, in both modes (:mod:`rths_msgs_py.loop_schedule`),
then passes the safety stage (:mod:`rths_msgs_py.limits`: stroke, velocity and the force
interlock on the last measured force), so no command beyond the run's limits leaves the node,
whoever the actuator is. Lock-step: one command per desired step, in order, each computed
once measurement n - 1 has been observed (the interlock and an adaptive algorithm read it),
so the result does not depend on which message DDS delivers first. Real-time: any newer step
is compensated at once, with the newest measurement. At the end of the run (the NS's end on
diagnostics) the node commands no more and exits.

New parameters can be set on the running node (``ros2 param set``, or a whole file with
``AsyncParameterClient.load_parameter_file_atomically``) only where the run allows it
(``accept_parameter_changes``, default false: any node of the domain could otherwise change a
running test); a refused request is logged with the reason. Every set request is validated by
building the compensator it describes; if anything is wrong the request is rejected whole
and the running compensator is untouched. An accepted one takes effect at the next step,
after the new compensator has been primed with the last ``PRIME_STEPS`` desired motions so
its derivative history and filter states continue smoothly. dt, actuator_names and mode
cannot change while running.
"""
from __future__ import annotations

import sys
from collections import deque

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.task import Future
from rths_msgs_py import conversions as cv
from rths_msgs_py.in_process import LoopPublisher, subscribe_loop
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter, limit_values
from rths_msgs_py.loop_schedule import StepGate
from rths_msgs_py.node_support import (LOOP_DEFAULTS, NODE_OPTIONS, LoopSettings,
                                       create_side_publisher, flush_publishers,
                                       read_parameters, report_at_run_end, run_node)
from rths_msgs_py.qos import control_loop_qos, diagnostics_qos
from rths_msgs_py.signals import InterfaceMotion
from rths_msgs_py.topics import COMMAND, DESIRED, DIAGNOSTICS, MEASUREMENT

from rths_compensator.feedback import figures_line
from rths_compensator.registry import make_compensator

NODE_DEFAULTS: dict[str, object] = {
    **LOOP_DEFAULTS, 'algorithm': 'none', 'accept_parameter_changes': False,
    # the safety stage: no command beyond these leaves the node (the benchmark actuator's)
    'limits.stroke': ActuatorLimits.stroke, 'limits.velocity': ActuatorLimits.velocity,
    'limits.force': ActuatorLimits.force}
PRIME_STEPS = 256
FIXED_WHILE_RUNNING = ('dt', 'actuator_names', 'mode', 'limits.stroke', 'limits.velocity',
                       'limits.force', 'accept_parameter_changes')


class CompensatorNode(Node):
    LOOP_NODE = True  # run_node gives it real-time scheduling in real time
    def __init__(self, **kwargs: object) -> None:
        super().__init__('compensator', **NODE_OPTIONS, **kwargs)
        params = read_parameters(self, NODE_DEFAULTS)
        self.loop = LoopSettings.from_parameters(params)
        self.compensator = make_compensator(str(params['algorithm']), params, self.loop.names,
                                            self.loop.dt)
        self.codec = cv.LoopCodec(self.loop.names, self.loop.dt)
        self.safety = CommandLimiter(ActuatorLimits.from_parameters(params), self.loop.dt,
                                     len(self.loop.names))
        self._force = np.zeros(len(self.loop.names))  # the last measured force (N)
        self._reported_limits = 0
        self._params = params
        self._pending = None
        self._recent: deque[InterfaceMotion] = deque(maxlen=PRIME_STEPS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.done = Future()  # completes at the end of the run (or on shutdown)
        qos = control_loop_qos()
        self.pub = LoopPublisher(self, cv.JointState, COMMAND.relative_name, qos)
        self.diag = create_side_publisher(self, cv.DiagnosticArray,
                                          DIAGNOSTICS.relative_name, diagnostics_qos())
        self.sub = subscribe_loop(self, cv.JointTrajectory, DESIRED.relative_name,
                                  self._on_desired, qos)
        self.gate = StepGate(self.loop.mode)
        self._waiting: InterfaceMotion | None = None  # desired motion awaiting a measurement
        self._observed = -1  # last measurement step the compensator has seen
        # the safety stage's force interlock reads the measured force: always subscribed
        self._measurement_sub = subscribe_loop(self, cv.JointState, MEASUREMENT.relative_name,
                                               self._on_measurement, qos)
        self._last_command = np.zeros(len(self.loop.names))
        self._last_step = 0
        self.create_timer(1.0, self._report)
        report_at_run_end(self, self._end_of_run)
        self.get_logger().info(f'algorithm {params["algorithm"]}, {self.loop.mode}')
        for name, design in zip(self.loop.names, getattr(self.compensator, 'designs', ())):
            self.get_logger().info(f'feedback {figures_line(name, design)}')

    def _on_set_parameters(self, parameters: list) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        if not self._params['accept_parameter_changes']:
            reason = ('this run does not accept parameter changes while it runs '
                      '(compensator.accept_parameter_changes: false in its configuration)')
            self.get_logger().warning(f'refused a change of {sorted(changes)}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        fixed = [k for k in FIXED_WHILE_RUNNING if k in changes and changes[k] != self._params[k]]
        if fixed:
            return SetParametersResult(successful=False,
                                       reason=f'{fixed} cannot change while the node runs')
        candidate = {**self._params, **changes}
        try:
            new = make_compensator(str(candidate['algorithm']), candidate, self.loop.names,
                                   self.loop.dt)
        except (ValueError, TypeError) as exc:
            self.get_logger().error(f'rejected new compensator parameters: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self._params = candidate
        self._pending = new
        self.get_logger().info(f'accepted new compensator parameters (algorithm '
                               f'{candidate["algorithm"]}); active from step {self.gate.next_step}')
        return SetParametersResult(successful=True)

    def _swap_in_pending(self) -> None:
        new, self._pending = self._pending, None
        for motion in self._recent:  # prime derivative history and filter states
            new.step(motion)
        self.compensator = new

    def _compensate(self, desired: InterfaceMotion) -> None:
        if self._pending is not None:
            self._swap_in_pending()
        # the safety stage, with the force of the measurement before: what leaves is safe
        self._last_command, acted = self.safety.apply(
            desired.step, self.compensator.step(desired), self._force)
        if np.count_nonzero(acted):
            self.compensator.limited(acted.any(axis=1))
        self._last_step = desired.step
        self.pub.publish(self.codec.command_cdr(desired.step, self._last_command))
        # off the loop's critical path: the actuator is already at work
        self._recent.append(desired)
        self.compensator.prepare_next()

    def _on_desired(self, msg: bytes) -> None:
        desired = self.codec.desired(msg)
        expected = self.gate.next_step
        if not self.gate.admit(desired.step):
            if desired.step > expected:
                self.get_logger().error(f'desired step {desired.step} arrived before step '
                                        f'{expected}; ignoring it')
            return
        # lock step: the measurement before first (the force interlock and an adaptive
        # algorithm read it), so the result does not depend on which DDS delivers first
        if self.gate.waits_for_measurement and self._observed < desired.step - 1:
            self._waiting = desired
            return
        self._compensate(desired)

    def _on_measurement(self, msg: bytes) -> None:
        measured = self.codec.measurement(msg)
        if self.gate.waits_for_measurement:
            if measured.step != self._observed + 1 or measured.step > self._last_step:
                return  # not the measurement of the step last commanded
        elif measured.step <= self._observed:
            return  # older than one observed already
        self._observed = measured.step
        self._force = measured.force
        if self.compensator.uses_measurement:
            self.compensator.observe(measured)
        waiting, self._waiting = self._waiting, None
        if waiting is not None:
            self._compensate(waiting)

    def _report(self) -> None:
        """What the safety stage clipped and what an adaptive compensator says of itself,
        once a second and at the end of the run."""
        values = {**limit_values(self.safety.events, self.loop.names),
                  **self.compensator.diagnostics(self.loop.names)}
        total = int(self.safety.events.total.sum())
        if total > self._reported_limits:
            self.get_logger().warning(f'commands clipped by the safety limits on {total} steps '
                                      'so far')
            self._reported_limits = total
        frozen = any(key.endswith('_frozen') for key in values)
        self.diag.publish(cv.diagnostic_array(
            self.get_fully_qualified_name(), cv.WARN if frozen or total else cv.OK,
            'adaptation frozen' if frozen else 'limits acted' if total else 'running', values,
            self._last_step, self.loop.dt))

    def _end_of_run(self) -> None:
        """The NS ended the run (finished or failed): report, and command no more (the
        actuator holds the last command; the node exits)."""
        self._report()
        if not self.done.done():
            self.done.set_result(0)

    def close(self) -> None:
        flush_publishers(self, (self.pub, self.diag))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(CompensatorNode, args))


if __name__ == '__main__':
    main()
