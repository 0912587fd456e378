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


def test_a_topic_of_another_type_is_a_one_line_error(tmp_path):
    t = TYPESTORE.types
    Float64 = t['std_msgs/msg/Float64']
    with Writer(tmp_path / 'bag', version=9) as writer:
        conn = writer.add_connection(TOPICS['command'], 'std_msgs/msg/Float64',
                                     typestore=TYPESTORE)
        writer.write(conn, 1, TYPESTORE.serialize_cdr(Float64(data=1.0), 'std_msgs/msg/Float64'))
    with pytest.raises(RecordingError, match='topic /lab/act0/command holds std_msgs/msg/Float64, '
                                             'expected sensor_msgs/msg/JointState'):
        read_recording(tmp_path / 'bag', topic_names=TOPICS, required=('command',))


def test_identify_writes_the_response_as_csv_and_never_overwrites_without_force(tmp_path,
                                                                                recording,
                                                                                capsys):
    from rths_bringup.cli import main
    bag = lab_bag(tmp_path / 'lab', recording)
    out = tmp_path / 'p.yaml'
    args = ['identify', str(bag), '--output', str(out), '--segment', '1', '--f-min', '1',
            '--command-topic', TOPICS['command'], '--measurement-topic', TOPICS['measurement']]
    def run(argv):
        with pytest.raises(SystemExit) as end:
            main(argv)
        return end.value.code

    assert run(args) == 0
    # the dt it took, and from where (issue 22, part 4)
    assert 'at dt = 0.000976562 s (1024 Hz), from the stamps of command (no rths.dt in the ' \
        'bag)' in capsys.readouterr().err
    rows = (tmp_path / 'p_frf.csv').read_text().splitlines()
    assert rows[0] == 'actuator,frequency_hz,magnitude,phase_deg,coherence,real,imag'
    first = rows[1].split(',')
    assert first[0] == 'act0' and len(first) == 7 and len(rows) > 40
    before = out.read_text()
    assert run(args) != 0 and out.read_text() == before
    assert run(args + ['--force']) == 0


def test_every_identify_option_says_its_default(capsys):
    from rths_bringup.cli import main
    for command in ('identify', 'identify-error'):
        with pytest.raises(SystemExit):
            main([command, '--help'])
        text = capsys.readouterr().out
        options = [line.split()[0] for line in text.splitlines()
                   if line.strip().startswith('--') and not line.strip().startswith('--help')]
        assert len(options) >= 8
        blocks = text.split('\n  --')[1:]
        for block in blocks:
            if block.startswith('help') or block.startswith('force'):
                continue
            assert '(default:' in ' '.join(block.split()), (command, block)


def test_a_fit_that_misses_the_structures_band_is_warned_of_with_what_to_try():
    """A third-order G_m of the two-story rig (its upper story's 4 Hz mode loads the
    actuator) misses 0-10 Hz by more than 5 %: the fit says so and what to try; the
    benchmark rig's fit does not warn."""
    from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
    from rths_actuator_sim.specimens import base_excited_story, spring_mass_damper
    from rths_compensator.frequency_response import FrequencyResponse
    from rths_compensator.identification import IdentificationSettings, IdentifiedPlant, \
        fit_warnings
    from rths_compensator.model_fit import band_errors, fit_all_pole
    warned = {}
    for label, specimen in (('two_story', base_excited_story()),
                            ('benchmark', spring_mass_damper())):
        num, den = ServoHydraulicPlant(ServoHydraulicParameters(), specimen,
                                       DT).transfer_function()
        f = np.arange(0.5, 50.01, 0.25)
        frf = FrequencyResponse(f, np.polyval(num, 2j * np.pi * f) / np.polyval(den, 2j * np.pi * f),
                                np.ones_like(f))
        model = fit_all_pole(frf, 3, static_gain=float(num[-1] / den[-1]))
        warned[label] = fit_warnings(IdentifiedPlant('a1', model, frf, band_errors(model, frf)),
                                     IdentificationSettings())
    assert warned['benchmark'] == []
    assert warned['two_story'] and warned['two_story'][0].startswith('a1 0-10 Hz: G_m misses')
    assert '--order 5' in warned['two_story'][0]
