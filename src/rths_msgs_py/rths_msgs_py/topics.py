"""Topic names and message types of the RTHS control loop.

All topics live under one namespace, ``/rths`` by default. One message per topic per step.

Message choices (all from ROS 2 ``common_interfaces``, so any ROS tool can read them):

``desired`` -- ``trajectory_msgs/msg/JointTrajectory`` with exactly one point.
    The numerical substructure's target interface motion. A trajectory point is the standard
    carrier of position, velocity *and* acceleration (the feedforward compensator needs all
    three), and ``JointTrajectory`` adds the header stamp and ``joint_names`` that
    ``JointTrajectoryPoint`` alone lacks. Units: m, m/s, m/s^2.
``command`` -- ``sensor_msgs/msg/JointState``, ``position`` only.
    The compensated displacement command sent to the actuator controller, m.
``measurement`` -- ``sensor_msgs/msg/JointState``, ``position`` and ``effort``.
    Measured actuator displacement (m) and load-cell force (N): exactly what the
    ``JointState`` fields mean for a prismatic joint.
``structure`` -- ``sensor_msgs/msg/JointState``, ``position`` and ``velocity``, one entry per
    DOF of the numerical substructure (``name`` = its DOF names, e.g. floor_1): the NS's
    displacement (m) and velocity (m/s) relative to the ground, each step. Not part of the
    loop (no node waits for it): it is what the benchmark's J4-J9 compare with the reference
    structure. Absent in actuator tests (no structure).
``truth`` -- ``sensor_msgs/msg/JointState``, ``position`` and ``effort``, per actuator.
    The simulated plant's true rod displacement (m) and specimen force (N), before sensor
    noise and A/D: what only a simulator knows, recorded so that a rehearsal can be scored
    against the truth (J2true, J3true). Not part of the loop; lab hardware has none.
``diagnostics`` -- ``diagnostic_msgs/msg/DiagnosticArray``.
    Per-node status: progress, limit events, deadline misses, loop latency, run end.

Arrays are indexed by actuator name (``joint_names`` / ``name``), so a second actuator is a
configuration change. Every loop message of step n carries the stamp n*dt (simulation time,
see :mod:`rths_msgs_py.stamps`).

On the wire these are the standard messages; the loop nodes only publish and take them in
their serialized form (``raw=True``) and convert in place
(:class:`rths_msgs_py.conversions.LoopCodec`). Any other publisher of the same types works
(a lab controller's driver, ``ros2 topic pub``): a message laid out otherwise (a frame id,
extra fields) is deserialized and checked the ordinary way.
"""
from __future__ import annotations

from dataclasses import dataclass

DEFAULT_NAMESPACE = '/rths'


@dataclass(frozen=True)
class Topic:
    """One topic of the contract: its name relative to the namespace and its message type."""

    key: str
    relative_name: str
    msgtype: str  # ROS 2 type name as rosbag2 stores it, e.g. 'sensor_msgs/msg/JointState'

    def name(self, namespace: str = DEFAULT_NAMESPACE) -> str:
        """Fully qualified topic name under ``namespace``."""
        return join_namespace(namespace, self.relative_name)


DESIRED = Topic('desired', 'desired', 'trajectory_msgs/msg/JointTrajectory')
COMMAND = Topic('command', 'command', 'sensor_msgs/msg/JointState')
MEASUREMENT = Topic('measurement', 'measurement', 'sensor_msgs/msg/JointState')
STRUCTURE = Topic('structure', 'structure', 'sensor_msgs/msg/JointState')
TRUTH = Topic('truth', 'truth', 'sensor_msgs/msg/JointState')
DIAGNOSTICS = Topic('diagnostics', 'diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')

LOOP_TOPICS: tuple[Topic, ...] = (DESIRED, COMMAND, MEASUREMENT)
#: One message per step too, but no node waits for them and a run may have none.
SIDE_TOPICS: tuple[Topic, ...] = (STRUCTURE, TRUTH)
#: What a recording of a run holds.
RECORDED_TOPICS: tuple[Topic, ...] = LOOP_TOPICS + SIDE_TOPICS + (DIAGNOSTICS,)
#: The ``state`` values with which the numerical substructure ends a run on diagnostics (its
#: status also gives ``last_step``).
END_STATES = ('finished', 'failed')


def join_namespace(namespace: str, relative: str) -> str:
    """'/rths' + 'desired' -> '/rths/desired'; validates the namespace."""
    ns = namespace.strip()
    if not ns.startswith('/'):
        ns = '/' + ns
    ns = ns.rstrip('/')
    if any(not part or not (part[0].isalpha() or part[0] == '_') for part in ns.split('/')[1:]):
        raise ValueError(f'namespace {namespace!r} is not a valid ROS namespace')
    return f'{ns}/{relative}'
