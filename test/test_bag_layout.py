"""Recordings are written and read in place (one fixed layout per topic): the bytes must be
what rosbags' serializer writes, and a message of any other layout (another frame id, names,
lengths, or a publisher's uninitialized alignment padding) must read as if deserialized."""
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
from rths_msgs_py import bag
from rths_msgs_py.bag import TYPESTORE, Recording, bag_paths, read_recording, write_recording
from rths_msgs_py.fixed_layout import _cdr_padding

DT = 1 / 1024
FIELDS = ('desired_position', 'desired_velocity', 'desired_acceleration', 'command',
          'measured_position', 'measured_force', 'structure_position', 'structure_velocity',
          'true_position', 'true_force')


def random_recording(steps=300, seed=0):
    rng = np.random.default_rng(seed)
    names, dofs = ['act_a', 'act_b'], ['floor_1', 'floor_2', 'floor_3']

    def signal(width):
        return rng.standard_normal((steps, width)) * 10.0 ** rng.integers(-9, 5, (steps, width))

    return Recording(dt=DT, names=names, steps=np.arange(steps), desired_position=signal(2),
                     desired_velocity=signal(2), desired_acceleration=signal(2),
                     command=signal(2), measured_position=signal(2), measured_force=signal(2),
                     structure_names=dofs, structure_position=signal(3),
                     structure_velocity=signal(3), true_position=signal(2),
                     true_force=signal(2))


def raw_messages(path):
    with AnyReader(bag_paths(path), default_typestore=TYPESTORE) as reader:
        return [(c.msgtype, bytes(raw)) for c, _, raw in reader.messages()]


@pytest.mark.parametrize('block', [bag.WRITE_BLOCK, 7])   # laid out in blocks of steps
def test_a_written_recording_holds_what_rosbags_serializes_and_reads_back(tmp_path, block,
                                                                         monkeypatch):
    monkeypatch.setattr(bag, 'WRITE_BLOCK', block)
    rec = random_recording()
    write_recording(rec, tmp_path / 'rec')
    raws = raw_messages(tmp_path / 'rec')
    assert len(raws) == 5 * len(rec.steps)
    for msgtype, raw in raws:
        again = TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(raw, msgtype), msgtype)
        assert bytes(again) == raw
    back = read_recording(tmp_path / 'rec')
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name), err_msg=name)
    assert back.structure_names == rec.structure_names and back.names == rec.names


def mixed_bag(path, rec, swap_every=0):
    """The recording's command and measurement as JointState, every 5th with a frame id, the
    rest with garbage in the alignment padding (what rclpy leaves uninitialized); with
    ``swap_every``, every such message from the first names the actuators the other way."""
    t = TYPESTORE.types
    JointState, Header, Time = t['sensor_msgs/msg/JointState'], t['std_msgs/msg/Header'], \
        t['builtin_interfaces/msg/Time']
    with Writer(path, version=9) as writer:
        conns = {k: writer.add_connection(TOPICS[k], 'sensor_msgs/msg/JointState',
                                          typestore=TYPESTORE) for k in TOPICS}
        for i in range(len(rec.steps)):
            ns = int(round(i * DT * 1e9))
            header = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                            frame_id='lab_frame' if i % 5 == 0 else '')
            names = rec.names[::-1] if swap_every and i and i % swap_every == 0 else rec.names
            for key, pos, eff in (('command', rec.command[i], np.zeros(2)),
                                  ('measurement', rec.measured_position[i],
                                   rec.measured_force[i])):
                msg = JointState(header=header, name=list(names), position=pos,
                                 velocity=np.zeros(0), effort=eff)
                raw = bytearray(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
                padding, _ = _cdr_padding(msg, bag._rosbags_fields)
                assert padding  # the test needs padding to fill
                for at in padding:
                    raw[at] = 0xA5
                writer.write(conns[key], ns, bytes(raw))
    return path


TOPICS = {'command': '/lab/command', 'measurement': '/lab/measurement'}
LAB = dict(topic_names=TOPICS, required=('command', 'measurement'), dt=DT)


def test_messages_of_other_layouts_mid_bag_read_as_deserialized(tmp_path, monkeypatch):
    rec = random_recording(steps=200, seed=1)
    path = mixed_bag(tmp_path / 'lab', rec)
    fast = read_recording(path, **LAB)
    monkeypatch.setattr(bag, '_layout', lambda msg, key: None)
    generic = read_recording(path, **LAB)
    for got in (fast, generic):
        for name in ('command', 'measured_position', 'measured_force'):
            np.testing.assert_array_equal(getattr(got, name), getattr(rec, name), err_msg=name)


def test_a_message_naming_the_actuators_otherwise_is_refused_mid_bag(tmp_path):
    path = mixed_bag(tmp_path / 'lab', random_recording(steps=50, seed=2), swap_every=7)
    with pytest.raises(bag.RecordingError, match=r"actuator names \['act_b', 'act_a'\]"):
        read_recording(path, **LAB)
