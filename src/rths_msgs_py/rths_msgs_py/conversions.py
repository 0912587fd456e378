"""Loop messages <-> numpy arrays.

Every array is ordered like the run's actuator names; every loop message of step n is
stamped per :mod:`rths_msgs_py.stamps`. :class:`LoopCodec` converts the three loop topics.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_msgs_py.stamps import nanoseconds_to_step, step_to_nanoseconds

# DiagnosticStatus levels (bytes, as the message defines them), re-exported.
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def _sec_nanosec(step: int, dt: float) -> tuple[int, int]:
    return divmod(step_to_nanoseconds(step, dt), 1_000_000_000)


def stamp(step: int, dt: float) -> Time:
    """Header stamp of ``step``."""
    sec, nanosec = _sec_nanosec(step, dt)
    return Time(sec=sec, nanosec=nanosec)


def step_of(header_stamp: Time, dt: float) -> int:
    """Step index carried by a header stamp."""
    return nanoseconds_to_step(header_stamp.sec * 1_000_000_000 + header_stamp.nanosec, dt)


class LoopCodec:
    """The loop messages of one run <-> numpy. Arrays are ordered like ``names`` (the run's
    actuator names); stamps map to steps with ``dt``.

    Each outgoing message (desired, command, measurement) is built once and refilled every
    step: rclpy serializes a message inside ``publish``, and building one costs about five
    times refilling it (7 against 1.3 us for the desired motion), three times a step. So
    publish what a ``*_msg`` method returns before calling it again, and do not keep it.
    """

    def __init__(self, names: Sequence[str], dt: float) -> None:
        self.names = [str(n) for n in names]
        self.dt = float(dt)
        self._desired = JointTrajectory(joint_names=list(self.names),
                                        points=[JointTrajectoryPoint()])
        self._command = JointState(name=list(self.names))
        self._measurement = JointState(name=list(self.names))

    def _check(self, received: Sequence[str], topic: str) -> None:
        if received != self.names and list(received) != self.names:
            raise ValueError(f'{topic}: actuator names {list(received)} do not match the '
                             f'configured {self.names}')

    def _stamp(self, header: Header, step: int) -> None:
        header.stamp.sec, header.stamp.nanosec = _sec_nanosec(step, self.dt)

    def desired_msg(self, motion: InterfaceMotion) -> JointTrajectory:
        msg = self._desired
        self._stamp(msg.header, motion.step)
        point = msg.points[0]
        point.positions = motion.position.tolist()
        point.velocities = motion.velocity.tolist()
        point.accelerations = motion.acceleration.tolist()
        return msg

    def desired(self, msg: JointTrajectory) -> InterfaceMotion:
        self._check(msg.joint_names, 'desired')
        if len(msg.points) != 1:
            raise ValueError(f'desired: expected one trajectory point, got {len(msg.points)}')
        p = msg.points[0]
        x, v, a = self._values((p.positions, p.velocities, p.accelerations), 'desired')
        return InterfaceMotion(step_of(msg.header.stamp, self.dt), x, v, a)

    def _values(self, fields: tuple, topic: str) -> np.ndarray:
        """The message's arrays as rows of one array, each one value per actuator."""
        m = len(self.names)
        for f in fields:
            if len(f) != m:
                raise ValueError(f'{topic}: expected {m} value(s) per field for {self.names}, '
                                 f'got {[len(f) for f in fields]}')
        # A received message holds array('d') fields: one view of their joined bytes costs a
        # third of converting each. Messages built in Python may hold lists.
        try:
            joined = fields[0]
            for f in fields[1:]:
                joined = joined + f
            if joined.typecode == 'd':
                return np.frombuffer(joined).reshape(len(fields), m)
        except (TypeError, AttributeError):
            pass
        return np.array(fields, dtype=float).reshape(len(fields), m)

    def command_msg(self, step: int, command: np.ndarray) -> JointState:
        msg = self._command
        self._stamp(msg.header, step)
        msg.position = command.tolist()
        return msg

    def command(self, msg: JointState) -> tuple[int, np.ndarray]:
        self._check(msg.name, 'command')
        return step_of(msg.header.stamp, self.dt), self._values((msg.position,), 'command')[0]

    def measurement_msg(self, m: Measurement) -> JointState:
        msg = self._measurement
        self._stamp(msg.header, m.step)
        msg.position = m.position.tolist()
        msg.effort = m.force.tolist()
        return msg

    def measurement(self, msg: JointState) -> Measurement:
        self._check(msg.name, 'measurement')
        x, f = self._values((msg.position, msg.effort), 'measurement')
        return Measurement(step_of(msg.header.stamp, self.dt), x, f)


def structure_to_msg(step: int, dof_names: Sequence[str], displacement: np.ndarray,
                     velocity: np.ndarray, dt: float) -> JointState:
    """The NS state of ``step``: displacement (m) and velocity (m/s) relative to the ground."""
    msg = JointState()
    msg.header.stamp = stamp(step, dt)
    msg.name = list(dof_names)
    msg.position = displacement.tolist()
    msg.velocity = velocity.tolist()
    return msg


def diagnostic_array(node_name: str, level: bytes, message: str, values: Mapping[str, object],
                     step: int, dt: float) -> DiagnosticArray:
    """One-status DiagnosticArray named after the node, values as strings."""
    status = DiagnosticStatus(level=level, name=node_name, message=message,
                              hardware_id='rths')
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = stamp(step, dt)
    arr.status = [status]
    return arr
