"""The actuator's side of the loop contract, for a lab's driver (README: the hardware path).

A driver subclasses :class:`ActuatorDriverNode` and writes only :meth:`~ActuatorDriverNode.apply`
("apply this command, read these sensors"); the class does the rest of the contract:

- the topics (``/rths/command`` in, ``/rths/measurement`` out, both ``sensor_msgs/JointState``
  with the loop's QoS, ``rths_msgs_py.qos.control_loop_qos``) and ``/rths/diagnostics``
  with its own QoS (reliable, volatile);
- stamping: each measurement carries the stamp of the command it answers (step x dt), never
  a clock's;
- which commands are answered (:class:`~rths_msgs_py.loop_schedule.StepGate`): in lock step
  every step in order, in real time the newest, so a driver that fell behind does not answer
  a queue of stale commands;
- the end: when the NS reports the run ``finished`` or ``failed`` the node calls
  :meth:`~ActuatorDriverNode.on_run_end` (hold the actuator where it is) and its process
  exits with code 0;
- what makes real time hold on a small machine: the executor :class:`LoopExecutor` (no
  wait set rebuilt per spin), no parameter services, SCHED_FIFO at ``realtime_priority``
  for the spinning thread and the middleware's threads in real time where the process may,
  and a CPU of its own (parameter ``cpu``) where one is given.

The node reads the loop's parameters (``dt``, ``actuator_names``, ``mode``,
``realtime_priority``, ``stall_timeout``, ``max_missed_steps``; ``cpu``) from the parameter
file ``rths params`` writes for the actuator (``params/actuator.yaml``); any other parameter
there is the driver's own (:attr:`~ActuatorDriverNode.parameters`). Start it with
:func:`run_driver`::

    class MyDriver(ActuatorDriverNode):
        def apply(self, step, command):
            ...                       # send command (m) to the servo controller
            return displacement, force  # sampled at t_step (m, N), one per actuator

    if __name__ == '__main__':
        run_driver(MyDriver)

    python3 my_driver.py --ros-args -r __ns:=/rths --params-file RUN_DIR/params/actuator.yaml
"""
from __future__ import annotations

import sys
from collections.abc import Mapping

import numpy as np
from rclpy.node import Node
from rclpy.task import Future

from rths_msgs_py import conversions as cv
from rths_msgs_py.in_process import LoopPublisher, subscribe_loop
from rths_msgs_py.loop_schedule import StepGate
from rths_msgs_py.node_support import (LOOP_DEFAULTS, NODE_OPTIONS, LoopSettings,
                                       create_side_publisher, flush_publishers,
                                       read_parameters, report_at_run_end, run_node)
from rths_msgs_py.qos import control_loop_qos, diagnostics_qos
from rths_msgs_py.signals import Measurement
from rths_msgs_py.topics import COMMAND, DIAGNOSTICS, MEASUREMENT

#: s between the driver's periodic diagnostics (its :meth:`ActuatorDriverNode.status`)
REPORT_PERIOD = 1.0


class ActuatorDriverNode(Node):
    """A node in the actuator's place: answers each admitted command of step n with the
    measurement sampled at t_n (m, N), stamped as step n; ends with the run.

    Subclasses implement :meth:`apply`, and may override :meth:`after_answer` (work off the
    loop's critical path), :meth:`status` (values for the diagnostics, such as
    ``<actuator>.stroke_limited_steps``), :meth:`on_run_end` and :meth:`close`.
    ``defaults`` are the node's parameters with their defaults (the loop's, and the
    driver's own, if any).
    """

    LOOP_NODE = True  # run_node gives it real-time scheduling in real time

    def __init__(self, name: str = 'actuator',
                 defaults: Mapping[str, object] = LOOP_DEFAULTS, **kwargs: object) -> None:
        super().__init__(name, **{**NODE_OPTIONS, 'start_parameter_services': False,
                                  **kwargs})
        #: every parameter, flat (``a.b`` names): the loop's and the driver's own
        self.parameters = read_parameters(self, {**LOOP_DEFAULTS, 'cpu': -1, **defaults})
        self.loop = LoopSettings.from_parameters(self.parameters)
        self.codec = cv.LoopCodec(self.loop.names, self.loop.dt)
        self.gate = StepGate(self.loop.mode)
        self.done = Future()  # run_node spins until it completes: the run's end
        self.run_end: dict[str, str] | None = None
        qos = control_loop_qos()
        self.pub = LoopPublisher(self, cv.JointState, MEASUREMENT.relative_name, qos)
        self.diag = create_side_publisher(self, cv.DiagnosticArray,
                                          DIAGNOSTICS.relative_name, diagnostics_qos())
        self.sub = subscribe_loop(self, cv.JointState, COMMAND.relative_name,
                                  self._on_command, qos)
        # its last counts reach the recorder, which closes shortly after
        report_at_run_end(self, self.report, self._ended)
        self.create_timer(REPORT_PERIOD, self.report)

    # -- what a driver writes -----------------------------------------------------------
    def apply(self, step: int, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply the displacement ``command`` (m, one per actuator, in ``loop.names``
        order) held over [t_{n-1}, t_n) for step n = ``step``, and return what the sensors
        read at t_n: the displacement (m) and the specimen's restoring force on the NS (N,
        the load cell), arrays of the same order."""
        raise NotImplementedError(f'{type(self).__name__} must implement apply()')

    def after_answer(self, step: int) -> None:
        """Called after the measurement of ``step`` left: work the next step needs that need
        not delay this one's answer."""

    def status(self) -> tuple[bytes, str, dict[str, object]]:
        """(level, message, values) of the driver's periodic diagnostics (cv.OK, ...)."""
        return cv.OK, 'running', {}

    def on_run_end(self, values: Mapping[str, str]) -> None:
        """The NS ended the run (``values['state']``: finished or failed): hold the actuator
        where it is. The node's process then exits."""

    # -- the contract ---------------------------------------------------------------------
    def _on_command(self, msg: bytes) -> None:
        step, command = self.codec.command(msg)
        if not self.gate.admit(step):
            return
        position, force = self.apply(step, command)
        self.pub.publish(self.codec.measurement_cdr(
            Measurement(step, np.asarray(position, dtype=float),
                        np.asarray(force, dtype=float))))
        self.after_answer(step)

    def _ended(self, values: dict[str, str]) -> None:
        if self.done.done():
            return
        self.run_end = values
        self.on_run_end(values)
        self.done.set_result(0)

    def report(self) -> None:
        """Publish :meth:`status` on diagnostics."""
        level, message, values = self.status()
        self.diag.publish(cv.diagnostic_array(self.get_fully_qualified_name(), level, message,
                                              values, self.gate.next_step, self.loop.dt))

    def close(self) -> None:
        """At exit: the last report and what is still unacknowledged reach the recorder."""
        if not self.context.ok():  # stopped by a signal: the graph is gone
            return
        if self.run_end is None:
            self.report()
        flush_publishers(self, (self.pub, self.diag))


def run_driver(node_class: type[ActuatorDriverNode], args: list[str] | None = None) -> None:
    """The driver's ``main``: spin ``node_class()`` until the run ends or a signal arrives
    (:func:`~rths_msgs_py.node_support.run_node`), then exit with its code."""
    sys.exit(run_node(node_class, args))
