"""Loop messages <-> numpy arrays.

Every array is ordered like the run's actuator names; every loop message of step n is
stamped per :mod:`rths_msgs_py.stamps`. :class:`LoopCodec` converts the three loop topics
and the simulated plant's truth, :class:`StructureCodec` the NS's state.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rths_msgs_py.fixed_layout import FixedLayout
from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_msgs_py.stamps import STAMP_TOLERANCE_NS, nanoseconds_to_step, step_to_nanoseconds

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


def _step(sec: int, nanosec: int, dt: float) -> int:
    return nanoseconds_to_step(sec * 1_000_000_000 + nanosec, dt)


def step_of(header_stamp: Time, dt: float) -> int:
    """Step index carried by a header stamp."""
    return _step(header_stamp.sec, header_stamp.nanosec, dt)


class StampError(ValueError):
    """A loop message whose stamp is no step's (``step x dt`` to the nanosecond): stamped by
    another clock than the loop's."""


class LoopCodec:
    """The loop messages of one run, serialized (CDR bytes, as rclpy publishes and takes them
    with ``raw=True``) <-> numpy. Arrays are ordered like ``names`` (the run's actuator names);
    stamps map to steps with ``dt``.

    Writing and reading go through a :class:`~rths_msgs_py.fixed_layout.FixedLayout` per
    topic, in place. A received message in any other layout (a frame id, an extra field,
    other names or lengths) is deserialized and checked field by field; the readers also
    take message objects.
    """

    def __init__(self, names: Sequence[str], dt: float) -> None:
        self.names = [str(n) for n in names]
        self.dt = float(dt)
        m = len(self.names)

        def fill_point(msg: JointTrajectory, rows: np.ndarray) -> None:
            p = msg.points[0]
            p.positions, p.velocities, p.accelerations = (r.tolist() for r in rows)

        def fill_position_effort(msg: JointState, rows: np.ndarray) -> None:
            msg.position, msg.effort = (r.tolist() for r in rows)

        def fill_position(msg: JointState, rows: np.ndarray) -> None:
            msg.position = rows[0].tolist()

        self._desired = FixedLayout(
            JointTrajectory(joint_names=list(self.names), points=[JointTrajectoryPoint()]),
            3, m, fill_point,
            lambda msg: (msg.points[0].positions, msg.points[0].velocities,
                         msg.points[0].accelerations))
        self._command = FixedLayout(JointState(name=list(self.names)), 1, m, fill_position,
                                    lambda msg: (msg.position,))
        self._measurement = FixedLayout(JointState(name=list(self.names)), 2, m,
                                        fill_position_effort,
                                        lambda msg: (msg.position, msg.effort))
        self._truth = FixedLayout(JointState(name=list(self.names)), 2, m,
                                  fill_position_effort, lambda msg: (msg.position, msg.effort))

    def _write(self, layout: FixedLayout, step: int, rows: tuple[np.ndarray, ...]) -> bytes:
        sec, nanosec = _sec_nanosec(step, self.dt)
        return layout.write(sec, nanosec, rows)

    def _read(self, layout: FixedLayout, raw: bytes) -> tuple[int, np.ndarray] | None:
        read = layout.read(raw)
        if read is None:
            return None
        (sec, nanosec), rows = read
        return _step(sec, nanosec, self.dt), rows

    def _check(self, received: Sequence[str], topic: str) -> None:
        if received != self.names and list(received) != self.names:
            raise ValueError(f'{topic}: actuator names {list(received)} do not match the '
                             f'configured {self.names}')

    def _values(self, fields: tuple, topic: str) -> np.ndarray:
        """The message's arrays as rows of one array, each one value per actuator."""
        m = len(self.names)
        for f in fields:
            if len(f) != m:
                raise ValueError(f'{topic}: expected {m} value(s) per field for {self.names}, '
                                 f'got {[len(f) for f in fields]}')
        return np.array(fields, dtype=float).reshape(len(fields), m)

    def desired_cdr(self, motion: InterfaceMotion) -> bytes:
        return self._write(self._desired, motion.step,
                           (motion.position, motion.velocity, motion.acceleration))

    def desired(self, msg: bytes | JointTrajectory) -> InterfaceMotion:
        if isinstance(msg, bytes):
            fast = self._read(self._desired, msg)
            if fast is not None:
                step, (x, v, a) = fast
                return InterfaceMotion(step, x, v, a)
            msg = deserialize_message(msg, JointTrajectory)
        self._check(msg.joint_names, 'desired')
        if len(msg.points) != 1:
            raise ValueError(f'desired: expected one trajectory point, got {len(msg.points)}')
        p = msg.points[0]
        x, v, a = self._values((p.positions, p.velocities, p.accelerations), 'desired')
        return InterfaceMotion(step_of(msg.header.stamp, self.dt), x, v, a)

    def command_cdr(self, step: int, command: np.ndarray) -> bytes:
        return self._write(self._command, step, (command,))

    def command(self, msg: bytes | JointState) -> tuple[int, np.ndarray]:
        if isinstance(msg, bytes):
            fast = self._read(self._command, msg)
            if fast is not None:
                return fast[0], fast[1][0]
            msg = deserialize_message(msg, JointState)
        self._check(msg.name, 'command')
        return step_of(msg.header.stamp, self.dt), self._values((msg.position,), 'command')[0]

    def measurement_cdr(self, m: Measurement) -> bytes:
        return self._write(self._measurement, m.step, (m.position, m.force))

    def truth_cdr(self, m: Measurement) -> bytes:
        """The plant's true displacement and force (the ``truth`` topic), same layout as a
        measurement."""
        return self._write(self._truth, m.step, (m.position, m.force))

    def measurement(self, msg: bytes | JointState, exact: bool = False) -> Measurement:
        """The measurement in ``msg``; ``exact``: raise :class:`StampError` unless its stamp
        is a step's (the loop's answers copy the command's: a clock's stamp is refused,
        however near a step it falls)."""
        if isinstance(msg, bytes):
            read = self._measurement.read(msg)
            if read is not None:
                (sec, nanosec), (x, f) = read
                return Measurement(self._step_of(sec, nanosec, exact, 'measurement'), x, f)
            msg = deserialize_message(msg, JointState)
        self._check(msg.name, 'measurement')
        x, f = self._values((msg.position, msg.effort), 'measurement')
        return Measurement(self._step_of(msg.header.stamp.sec, msg.header.stamp.nanosec,
                                         exact, 'measurement'), x, f)

    def _step_of(self, sec: int, nanosec: int, exact: bool, topic: str) -> int:
        step = _step(sec, nanosec, self.dt)
        if exact:
            stamp = int(sec) * 1_000_000_000 + int(nanosec)
            off = stamp - step_to_nanoseconds(step, self.dt)
            if abs(off) > STAMP_TOLERANCE_NS:
                raise StampError(f'{topic}: stamp {stamp * 1e-9:.9f} s is no step\'s: '
                                 f'{off} ns from step {step}\'s')
        return step


class StructureCodec:
    """The NS state of a step (the ``structure`` topic: a JointState of the structure's DOF
    names, displacement in m and velocity in m/s relative to the ground) as CDR bytes,
    written in place like the loop messages (:class:`LoopCodec`)."""

    def __init__(self, dof_names: Sequence[str], dt: float) -> None:
        self.dt = float(dt)

        def fill(msg: JointState, rows: np.ndarray) -> None:
            msg.position, msg.velocity = (r.tolist() for r in rows)

        self._layout = FixedLayout(JointState(name=[str(n) for n in dof_names]), 2,
                                   len(dof_names), fill, lambda msg: (msg.position, msg.velocity))

    def cdr(self, step: int, displacement: np.ndarray, velocity: np.ndarray) -> bytes:
        sec, nanosec = _sec_nanosec(step, self.dt)
        return self._layout.write(sec, nanosec, (displacement, velocity))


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
