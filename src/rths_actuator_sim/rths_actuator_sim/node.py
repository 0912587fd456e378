"""ROS 2 node of the simulated actuator: command in, measured displacement and force out.

Each command of step n is applied on arrival over [t_{n-1}, t_n) and answered with the
measurement at t_n, then (parameter ``publish_truth``, default on) the plant's true
displacement and force at t_n on ``truth``, off the loop's critical path: in lock step the
commands of every step in order, in real time any newer step's (the NS's deadlines pace the
loop: :mod:`rths_msgs_py.loop_schedule`). Commands beyond the limits are clipped before they
reach the plant and reported on diagnostics.
"""
from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from rths_msgs_py import conversions as cv
from rths_msgs_py.loop_schedule import StepGate
from rths_msgs_py.node_support import (LOOP_DEFAULTS, NODE_OPTIONS, LoopSettings,
                                       create_side_publisher, flush_publishers,
                                       read_parameters, report_at_run_end, run_node)
from rths_msgs_py.qos import control_loop_qos, diagnostics_qos
from rths_msgs_py.signals import Measurement
from rths_msgs_py.topics import COMMAND, DIAGNOSTICS, MEASUREMENT, TRUTH

from rths_actuator_sim.factory import DEFAULTS, actuators_from_parameters, limit_report

NODE_DEFAULTS: dict[str, object] = {**LOOP_DEFAULTS, **DEFAULTS, 'publish_truth': True}


class ActuatorNode(Node):
    LOOP_NODE = True  # run_node gives it real-time scheduling in real time
    def __init__(self, **kwargs: object) -> None:
        super().__init__('actuator', **NODE_OPTIONS, **kwargs)
        params = read_parameters(self, NODE_DEFAULTS)
        self.loop = LoopSettings.from_parameters(params)
        self.bank = actuators_from_parameters(params, self.loop.names, self.loop.dt)
        self.codec = cv.LoopCodec(self.loop.names, self.loop.dt)
        self.done = Future()
        qos = control_loop_qos()
        self.pub = self.create_publisher(cv.JointState, MEASUREMENT.relative_name, qos)
        self.diag = create_side_publisher(self, cv.DiagnosticArray,
                                          DIAGNOSTICS.relative_name, diagnostics_qos())
        self.truth = create_side_publisher(self, cv.JointState, TRUTH.relative_name, qos) \
            if params['publish_truth'] else None
        self.sub = self.create_subscription(cv.JointState, COMMAND.relative_name,
                                            self._on_command, qos, raw=True)
        self.gate = StepGate(self.loop.mode)
        self._reported_limits = 0
        self.create_timer(1.0, self._report)
        report_at_run_end(self, self._report)
        self.get_logger().info(f'{self.bank.channels} actuator(s), specimen '
                               f'{self.bank.configs[0].specimen}, {self.loop.mode}')

    def _apply(self, step: int, command: np.ndarray) -> None:
        result = self.bank.step(step, command)
        self.pub.publish(self.codec.measurement_cdr(
            Measurement(step, result.displacement, result.force)))
        if self.truth is not None:  # off the loop's critical path, like what follows
            self.truth.publish(self.codec.truth_cdr(
                Measurement(step, result.true_displacement, result.true_force)))
        self.bank.prepare_next()

    def _on_command(self, msg: bytes) -> None:
        step, command = self.codec.command(msg)
        if self.gate.admit(step):
            self._apply(step, command)

    def limit_events(self) -> dict[str, object]:
        return limit_report(self.bank, self.loop.names)

    def _report(self) -> None:
        total = int(self.bank.limiter.events.total.sum())
        values = self.limit_events()
        level = cv.WARN if total else cv.OK
        if total > self._reported_limits:
            self.get_logger().warning(f'commands clipped by the safety limits on {total} steps '
                                      f'so far: {values}')
            self._reported_limits = total
        self.diag.publish(cv.diagnostic_array(self.get_fully_qualified_name(), level,
                                              'limits acted' if total else 'running', values,
                                              self.gate.next_step, self.loop.dt))

    def close(self) -> None:
        if not self.context.ok():  # stopped by a signal: the graph is gone
            return
        self._report()
        flush_publishers(self, (self.pub, self.truth, self.diag))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ActuatorNode, args))


if __name__ == '__main__':
    main()
