"""The loop messages through LoopCodec: its CDR bytes against rclpy's own serializer both ways,
messages laid out otherwise, and bad input."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rths_msgs_py.conversions import (JointState, JointTrajectory, LoopCodec, StructureCodec,
                                      stamp)
from rths_msgs_py.fixed_layout import FixedLayout
from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_msgs_py.stamps import (nanoseconds_to_step, nanoseconds_to_steps, step_to_nanoseconds,
                                 steps_to_nanoseconds)
from trajectory_msgs.msg import JointTrajectoryPoint

NAMES, DT = ['actuator_1', 'actuator_2'], 1 / 4096
MOTION = InterfaceMotion(40961, np.array([1e-3, -2e-3]), np.array([0.1, 0.2]),
                         np.array([3.0, -4.0]))


def test_written_bytes_are_what_rclpy_deserializes():
    codec = LoopCodec(NAMES, DT)
    msg = deserialize_message(codec.desired_cdr(MOTION), JointTrajectory)
    assert msg.joint_names == NAMES and msg.header.stamp == stamp(MOTION.step, DT)
    assert len(msg.points) == 1 and list(msg.points[0].positions) == [1e-3, -2e-3]
    assert list(msg.points[0].velocities) == [0.1, 0.2]
    assert list(msg.points[0].accelerations) == [3.0, -4.0]
    cmd = deserialize_message(codec.command_cdr(7, np.array([5e-4, 6e-4])), JointState)
    assert cmd.name == NAMES and list(cmd.position) == [5e-4, 6e-4] and not cmd.effort
    meas = deserialize_message(codec.measurement_cdr(
        Measurement(12, np.array([1e-4, 2e-4]), np.array([10.0, -20.0]))), JointState)
    assert list(meas.position) == [1e-4, 2e-4] and list(meas.effort) == [10.0, -20.0]
    assert meas.header.stamp == stamp(12, DT)


def test_the_structure_state_is_what_rclpy_deserializes():
    codec = StructureCodec(['floor_1', 'floor_2', 'roof'], DT)
    x, v = np.array([1e-3, 2e-3, -3e-3]), np.array([0.01, -0.02, 0.03])
    msg = deserialize_message(codec.cdr(4097, x, v), JointState)
    assert msg.name == ['floor_1', 'floor_2', 'roof'] and msg.header.stamp == stamp(4097, DT)
    assert list(msg.position) == x.tolist() and list(msg.velocity) == v.tolist()
    assert not msg.effort and msg.header.frame_id == ''


def test_every_loop_message_round_trips():
    codec = LoopCodec(NAMES, DT)
    back = codec.desired(codec.desired_cdr(MOTION))
    assert back.step == MOTION.step
    for field in ('position', 'velocity', 'acceleration'):
        np.testing.assert_array_equal(getattr(back, field), getattr(MOTION, field))
    step, command = codec.command(codec.command_cdr(7, np.array([5e-4, 6e-4])))
    assert step == 7 and command.tolist() == [5e-4, 6e-4]
    m = codec.measurement(codec.measurement_cdr(
        Measurement(12, np.array([1e-4, 2e-4]), np.array([10.0, -20.0]))))
    assert m.step == 12 and m.position.tolist() == [1e-4, 2e-4] and m.force.tolist() == [10, -20]


def test_read_arrays_are_the_callers_own():
    codec = LoopCodec(NAMES, DT)
    raw = codec.measurement_cdr(Measurement(3, np.array([1.0, 2.0]), np.array([3.0, 4.0])))
    m = codec.measurement(raw)
    m.position += 1.0  # writable, and not a view of the next message written
    codec.measurement_cdr(Measurement(4, np.zeros(2), np.zeros(2)))
    assert m.position.tolist() == [2.0, 3.0] and m.force.tolist() == [3.0, 4.0]


def test_another_publishers_layout_is_read_field_by_field():
    """A frame id and a velocity field move every offset: the in-place reader must not match."""
    codec = LoopCodec(NAMES, DT)
    msg = JointState(name=list(NAMES), position=[1e-3, 2e-3], velocity=[9.0, 9.0],
                     effort=[5.0, 6.0])
    msg.header.stamp = stamp(99, DT)
    msg.header.frame_id = 'lab_frame'
    raw = serialize_message(msg)
    assert codec._measurement.read(raw) is None
    m = codec.measurement(raw)
    assert m.step == 99 and m.position.tolist() == [1e-3, 2e-3] and m.force.tolist() == [5, 6]
    traj = JointTrajectory(joint_names=list(NAMES), points=[JointTrajectoryPoint(
        positions=[1.0, 2.0], velocities=[3.0, 4.0], accelerations=[5.0, 6.0],
        effort=[7.0, 8.0])])
    traj.header.stamp = stamp(5, DT)
    d = codec.desired(serialize_message(traj))
    assert d.step == 5 and d.acceleration.tolist() == [5.0, 6.0]


def test_other_actuator_names_are_refused_with_both_lists():
    msg = JointState(name=['actuator_2', 'actuator_1'], position=[0.0, 0.0], effort=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"measurement: actuator names \['actuator_2'"):
        LoopCodec(NAMES, DT).measurement(serialize_message(msg))


def test_a_field_of_the_wrong_length_is_refused():
    msg = JointState(name=list(NAMES), position=[0.0, 0.0], effort=[0.0])
    with pytest.raises(ValueError, match=r'measurement: expected 2 value\(s\) per field.*\[2, 1\]'):
        LoopCodec(NAMES, DT).measurement(serialize_message(msg))
    traj = JointTrajectory(joint_names=list(NAMES))
    with pytest.raises(ValueError, match='desired: expected one trajectory point, got 0'):
        LoopCodec(NAMES, DT).desired(serialize_message(traj))


def test_message_objects_built_in_python_convert_too():
    codec = LoopCodec(NAMES, DT)
    msg = JointState(name=list(NAMES), position=[1.0, 2.0])
    msg.effort = [3.0, 4.0]  # a list next to an array('d')
    m = codec.measurement(msg)
    assert m.position.tolist() == [1.0, 2.0] and m.force.tolist() == [3.0, 4.0]


def test_a_layout_whose_values_cannot_be_located_is_refused():
    """Extracting the wrong field makes the build-time check against rclpy fail."""
    def fill(msg, rows):
        msg.position = rows[0].tolist()

    with pytest.raises(ValueError, match='JointState: the serialized layout does not read back'):
        FixedLayout(JointState(name=['a']), 1, 1, fill, lambda msg: (msg.effort,))


def test_written_bytes_are_what_rosbags_reads_and_writes():
    """A recording holds the bytes as sent: rosbags must read them, and they must be exactly as
    long as its own serialization (it refuses trailing bytes)."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    codec = LoopCodec(NAMES, DT)
    raw = codec.measurement_cdr(Measurement(12, np.array([1e-4, 2e-4]), np.array([1.0, 2.0])))
    msg = store.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert list(msg.name) == NAMES and msg.effort.tolist() == [1.0, 2.0]
    assert len(store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')) == len(raw)
    raw = codec.desired_cdr(MOTION)
    msg = store.deserialize_cdr(raw, 'trajectory_msgs/msg/JointTrajectory')
    assert msg.points[0].accelerations.tolist() == [3.0, -4.0]
    assert len(store.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory')) == len(raw)


def test_messages_from_another_process_are_read_in_place_whatever_their_padding():
    """The serializer leaves alignment padding uninitialized: it must not defeat the reader."""
    codec = LoopCodec(['a', 'actuator_22'], DT)  # names of odd lengths: padding after each
    msg = JointState(name=['a', 'actuator_22'], position=[1.0, 2.0], effort=[3.0, 4.0])
    msg.header.stamp = stamp(8, DT)
    raw = bytearray(serialize_message(msg))
    (sec, nanosec), values = codec._measurement.read(bytes(raw))

    def ignored(i):
        read = codec._measurement.read(bytes(raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:]))
        return read is not None and read[0] == (sec, nanosec) and np.array_equal(read[1], values)

    padding = [i for i in range(len(raw)) if ignored(i)]
    # by hand: encapsulation 0-3, stamp 4-11, frame id length 12-15 and NUL 16, padding
    # 17-19, name count 20-23, 'a': length 24-27 and 28-29, padding 30-31, ...
    assert {17, 18, 19, 30, 31} <= set(padding)
    for i in padding:
        raw[i] = 0xAA
    m = codec.measurement(bytes(raw))
    assert m.step == 8 and m.force.tolist() == [3.0, 4.0]
    assert deserialize_message(bytes(raw), JointState) == msg  # padding indeed


@pytest.mark.parametrize('dt', [1.0 / 4096, 1.0 / 1024, 1e-3, 1.0 / 3000])
def test_many_stamps_round_as_one_does(dt):
    """The bags' array forms of the stamp convention are the nodes' scalar ones."""
    steps = np.concatenate([np.arange(0, 5000), np.arange(10 ** 7 - 3000, 10 ** 7)])
    stamps = steps_to_nanoseconds(steps, dt)
    assert stamps.tolist() == [step_to_nanoseconds(int(k), dt) for k in steps]
    off = stamps + np.arange(len(stamps)) % 7 - 3   # a few ns off, as another clock stamps
    assert nanoseconds_to_steps(off, dt).tolist() == [nanoseconds_to_step(int(ns), dt)
                                                      for ns in off]
    assert nanoseconds_to_steps(stamps, dt).tolist() == steps.tolist()
