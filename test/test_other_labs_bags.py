"""Recordings from other labs (issue 12, part 4): a plain rosbag2 bag without the project's
metadata, stamped by the lab's own clock, gives its dt from the stamps; a dt that the stamps
contradict is refused instead of silently dropping half the messages."""
import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rths_bringup.offline import run_offline
from rths_compensator.identification import IdentificationSettings, identify_bag
from rths_msgs_py.bag import TYPESTORE, RecordingError, read_recording

from test_identification import actuator_test

DT = 1 / 1024
TOPICS = {'command': '/lab/act0/command', 'measurement': '/lab/act0/measurement'}


def lab_bag(path, rec, epoch_ns=1_765_000_000_123_456_789, jitter_ns=40_000, seed=0):
    """Command and measurement as JointState, stamped at epoch + k dt + jitter, with the
    storage's own metadata only (no rths.dt, no actuator names)."""
    t = TYPESTORE.types
    JointState, Header, Time = t['sensor_msgs/msg/JointState'], t['std_msgs/msg/Header'], \
        t['builtin_interfaces/msg/Time']
    rng = np.random.default_rng(seed)
    with Writer(path, version=9) as writer:
        conns = {k: writer.add_connection(v, 'sensor_msgs/msg/JointState', typestore=TYPESTORE)
                 for k, v in TOPICS.items()}
        for i in range(len(rec.steps)):
            ns = epoch_ns + int(round(i * DT * 1e9)) + int(rng.integers(-jitter_ns, jitter_ns))
            header = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                            frame_id='')
            for key, (pos, eff) in {'command': (rec.command[i], np.zeros(1)),
                                    'measurement': (rec.measured_position[i],
                                                    rec.measured_force[i])}.items():
                msg = JointState(header=header, name=['act0'], position=np.asarray(pos, float),
                                 velocity=np.zeros(0), effort=np.asarray(eff, float))
                writer.write(conns[key], ns, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
    return path


@pytest.fixture(scope='module')
def recording():
    return run_offline(actuator_test(duration=8.0, dt=DT), progress=False)


def test_dt_comes_from_the_stamps(tmp_path, recording):
    bag = lab_bag(tmp_path / 'lab', recording)
    rec = read_recording(bag, topic_names=TOPICS, required=('command', 'measurement'))
    assert rec.dt == pytest.approx(DT, rel=1e-6)
    assert len(rec.steps) == len(recording.steps)
    np.testing.assert_array_equal(rec.command[:, 0], recording.command[:, 0])
    np.testing.assert_array_equal(rec.measured_position[:, 0], recording.measured_position[:, 0])
    plants = identify_bag(bag, tmp_path / 'p.yaml', IdentificationSettings(segment=1.0, f_min=1.0),
                          topic_names=TOPICS, progress=False)
    assert plants[0].model.b0 / plants[0].model.a[0] == pytest.approx(1.0075, abs=0.02)


@pytest.mark.parametrize('wrong', [2 * DT, DT / 2, 1e-3])
def test_a_dt_the_stamps_contradict_is_refused(tmp_path, recording, wrong):
    bag = lab_bag(tmp_path / 'lab', recording)
    with pytest.raises(RecordingError, match=r'contradicts the stamps, which are 0.000976'):
        read_recording(bag, topic_names=TOPICS, required=('command', 'measurement'), dt=wrong)
    # the right one, given, is taken
    assert read_recording(bag, topic_names=TOPICS, required=('command', 'measurement'),
                          dt=DT).dt == DT


@pytest.mark.parametrize('bad', [0.0, -1e-3, float('nan')])
def test_a_dt_that_is_not_a_period_is_a_one_line_error(tmp_path, recording, bad):
    bag = lab_bag(tmp_path / 'lab', recording)
    with pytest.raises(RecordingError, match='dt must be a positive number of seconds'):
        read_recording(bag, topic_names=TOPICS, required=('command', 'measurement'), dt=bad)
