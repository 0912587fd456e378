"""The loop messages through LoopCodec: round trips over real serialization, and bad input."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rths_msgs_py.conversions import JointState, JointTrajectory, LoopCodec
from rths_msgs_py.signals import InterfaceMotion, Measurement

NAMES, DT = ['actuator_1', 'actuator_2'], 1 / 4096


def over_the_wire(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_every_loop_message_round_trips_through_serialization():
    codec = LoopCodec(NAMES, DT)
    motion = InterfaceMotion(40961, np.array([1e-3, -2e-3]), np.array([0.1, 0.2]),
                             np.array([3.0, -4.0]))
    back = codec.desired(over_the_wire(codec.desired_msg(motion)))
    assert back.step == motion.step
    for field in ('position', 'velocity', 'acceleration'):
        np.testing.assert_array_equal(getattr(back, field), getattr(motion, field))
    step, command = codec.command(over_the_wire(codec.command_msg(7, np.array([5e-4, 6e-4]))))
    assert step == 7 and command.tolist() == [5e-4, 6e-4]
    m = codec.measurement(over_the_wire(codec.measurement_msg(
        Measurement(12, np.array([1e-4, 2e-4]), np.array([10.0, -20.0])))))
    assert m.step == 12 and m.position.tolist() == [1e-4, 2e-4] and m.force.tolist() == [10, -20]


def test_outgoing_messages_are_refilled_not_rebuilt():
    codec = LoopCodec(NAMES, DT)
    first = codec.command_msg(1, np.zeros(2))
    second = codec.command_msg(2, np.ones(2))
    assert first is second and codec.command(over_the_wire(second))[0] == 2


def test_other_actuator_names_are_refused_with_both_lists():
    msg = JointState(name=['actuator_2', 'actuator_1'], position=[0.0, 0.0], effort=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"measurement: actuator names \['actuator_2'"):
        LoopCodec(NAMES, DT).measurement(over_the_wire(msg))


def test_a_field_of_the_wrong_length_is_refused():
    msg = JointState(name=list(NAMES), position=[0.0, 0.0], effort=[0.0])
    with pytest.raises(ValueError, match=r'measurement: expected 2 value\(s\) per field.*\[2, 1\]'):
        LoopCodec(NAMES, DT).measurement(over_the_wire(msg))
    traj = JointTrajectory(joint_names=list(NAMES))
    with pytest.raises(ValueError, match='desired: expected one trajectory point, got 0'):
        LoopCodec(NAMES, DT).desired(over_the_wire(traj))


def test_messages_built_in_python_with_lists_convert_too():
    codec = LoopCodec(NAMES, DT)
    msg = JointState(name=list(NAMES), position=[1.0, 2.0])
    msg.effort = [3.0, 4.0]  # a list next to an array('d')
    m = codec.measurement(msg)
    assert m.position.tolist() == [1.0, 2.0] and m.force.tolist() == [3.0, 4.0]
    assert codec.command(codec.command_msg(5, np.array([7.0, 8.0])))[1].tolist() == [7.0, 8.0]
