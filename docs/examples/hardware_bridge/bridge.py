#!/usr/bin/env python3
"""A lab's actuator driver on the driver kit (rths_msgs_py.driver, README: the hardware path):
the lab writes only :meth:`apply`, "apply this command, read these sensors"; the kit does the
topics, QoS, stamps, the end of the run and the real-time scheduling.

It stands in for a servo-controller driver: each command is "applied" by a first-order lag
of time constant ``tau`` (s) towards it (the lab's hardware would move the rod), and answered
with the displacement and the specimen's force (a spring of ``stiffness`` N/m, times
``force_sign``: -1 is a load cell wired the wrong way round, a lab's mistake the NS's
divergence stop catches). Its parameters are the loop's, from the run's parameter file, and
these three:

    rths params RUN.yaml --output RUN_DIR      (actuator_node: external)
    python3 bridge.py --ros-args -r __ns:=/rths --params-file RUN_DIR/params/actuator.yaml \\
        [-p tau:=0.002 -p stiffness:=9.47e4 -p force_sign:=1.0]
"""
import math

import numpy as np
from rths_msgs_py.driver import ActuatorDriverNode, run_driver

DRIVER_DEFAULTS = {'tau': 0.002, 'stiffness': 9.47e4, 'force_sign': 1.0}  # s, N/m, 1


class Bridge(ActuatorDriverNode):
    def __init__(self) -> None:
        super().__init__('actuator', DRIVER_DEFAULTS)
        tau = float(self.parameters['tau'])
        if not tau > 0:
            raise ValueError(f'tau must be positive (s), got {tau}')
        self.alpha = 1.0 - math.exp(-self.loop.dt / tau)
        self.stiffness = float(self.parameters['stiffness']) * \
            float(self.parameters['force_sign'])
        self.x = np.zeros(len(self.loop.names))  # m, the rod

    def apply(self, step, command):
        self.x += self.alpha * (command - self.x)  # the controller moves the rod ...
        return self.x, self.stiffness * self.x      # ... the sensors read it at t_step

    def on_run_end(self, values):
        self.get_logger().info(f'run {values["state"]}: holding the actuator at {self.x} m')


if __name__ == '__main__':
    run_driver(Bridge)
