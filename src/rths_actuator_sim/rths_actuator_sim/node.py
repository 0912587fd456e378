"""ROS 2 node of the simulated actuator: command in, measured displacement and force out.

The lab's driver kit (:class:`~rths_msgs_py.driver.ActuatorDriverNode`) with the simulated
plant behind it: each command of step n is applied on arrival over [t_{n-1}, t_n) and
answered with the measurement at t_n, then (parameter ``publish_truth``, default on) the
plant's true displacement and force at t_n on ``truth``, off the loop's critical path: in
lock step the commands of every step in order, in real time any newer step's (the NS's
deadlines pace the loop: :mod:`rths_msgs_py.loop_schedule`). Commands beyond the limits are
clipped before they reach the plant and reported on diagnostics.
"""
from __future__ import annotations

import numpy as np
from rths_msgs_py import conversions as cv
from rths_msgs_py.driver import ActuatorDriverNode, run_driver
from rths_msgs_py.node_support import LOOP_DEFAULTS, create_side_publisher, flush_publishers
from rths_msgs_py.qos import control_loop_qos
from rths_msgs_py.signals import Measurement
from rths_msgs_py.topics import TRUTH

from rths_actuator_sim.factory import DEFAULTS, actuators_from_parameters, limit_report

NODE_DEFAULTS: dict[str, object] = {**LOOP_DEFAULTS, **DEFAULTS, 'publish_truth': True}


class ActuatorNode(ActuatorDriverNode):
    def __init__(self, **kwargs: object) -> None:
        super().__init__('actuator', NODE_DEFAULTS, **kwargs)
        self.bank = actuators_from_parameters(self.parameters, self.loop.names, self.loop.dt)
        self.truth = create_side_publisher(self, cv.JointState, TRUTH.relative_name,
                                           control_loop_qos()) \
            if self.parameters['publish_truth'] else None
        self._result = None
        self._reported_limits = 0
        self.get_logger().info(f'{self.bank.channels} actuator(s), specimen '
                               f'{self.bank.configs[0].specimen}, {self.loop.mode}')

    def apply(self, step: int, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._result = self.bank.step(step, command)
        return self._result.displacement, self._result.force

    def after_answer(self, step: int) -> None:
        if self.truth is not None:
            self.truth.publish(self.codec.truth_cdr(
                Measurement(step, self._result.true_displacement, self._result.true_force)))
        self.bank.prepare_next()

    def limit_events(self) -> dict[str, object]:
        return limit_report(self.bank, self.loop.names)

    def status(self) -> tuple[bytes, str, dict[str, object]]:
        total = int(self.bank.limiter.events.total.sum())
        values = self.limit_events()
        if total > self._reported_limits:
            self.get_logger().warning(f'commands clipped by the safety limits on {total} steps '
                                      f'so far: {values}')
            self._reported_limits = total
        return (cv.WARN, 'limits acted', values) if total else (cv.OK, 'running', values)

    def close(self) -> None:
        super().close()
        if self.context.ok():
            flush_publishers(self, (self.truth,))


def main(args: list[str] | None = None) -> None:
    run_driver(ActuatorNode, args)


if __name__ == '__main__':
    main()
