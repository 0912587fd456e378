"""Loop messages <-> numpy arrays.

Every array is ordered like ``names`` (the actuator names of the run). Building a message
takes the step index and dt and stamps it per :mod:`rths_msgs_py.stamps`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_msgs_py.stamps import nanoseconds_to_step, step_to_nanoseconds

# DiagnosticStatus levels (bytes, as the message defines them), re-exported.
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def stamp(step: int, dt: float) -> Time:
    """Header stamp of ``step``."""
    ns = step_to_nanoseconds(step, dt)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def step_of(header_stamp: Time, dt: float) -> int:
    """Step index carried by a header stamp."""
    return nanoseconds_to_step(header_stamp.sec * 1_000_000_000 + header_stamp.nanosec, dt)


def _check_names(received: Sequence[str], names: Sequence[str], topic: str) -> None:
    if list(received) != list(names):
        raise ValueError(f'{topic}: actuator names {list(received)} do not match the configured '
                         f'{list(names)}')


def desired_to_msg(motion: InterfaceMotion, names: Sequence[str], dt: float) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = stamp(motion.step, dt)
    msg.joint_names = list(names)
    point = JointTrajectoryPoint()
    point.positions = motion.position.tolist()
    point.velocities = motion.velocity.tolist()
    point.accelerations = motion.acceleration.tolist()
    msg.points = [point]
    return msg


def msg_to_desired(msg: JointTrajectory, names: Sequence[str], dt: float) -> InterfaceMotion:
    _check_names(msg.joint_names, names, 'desired')
    if len(msg.points) != 1:
        raise ValueError(f'desired: expected one trajectory point, got {len(msg.points)}')
    p = msg.points[0]
    return InterfaceMotion(step_of(msg.header.stamp, dt), np.array(p.positions, dtype=float),
                           np.array(p.velocities, dtype=float),
                           np.array(p.accelerations, dtype=float))


def command_to_msg(step: int, command: np.ndarray, names: Sequence[str], dt: float) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp(step, dt)
    msg.name = list(names)
    msg.position = command.tolist()
    return msg


def msg_to_command(msg: JointState, names: Sequence[str], dt: float) -> tuple[int, np.ndarray]:
    _check_names(msg.name, names, 'command')
    return step_of(msg.header.stamp, dt), np.array(msg.position, dtype=float)


def measurement_to_msg(m: Measurement, names: Sequence[str], dt: float) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp(m.step, dt)
    msg.name = list(names)
    msg.position = m.position.tolist()
    msg.effort = m.force.tolist()
    return msg


def msg_to_measurement(msg: JointState, names: Sequence[str], dt: float) -> Measurement:
    _check_names(msg.name, names, 'measurement')
    return Measurement(step_of(msg.header.stamp, dt), np.array(msg.position, dtype=float),
                       np.array(msg.effort, dtype=float))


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
