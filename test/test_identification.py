"""Plant identification from recordings: the FRF estimate, the all-pole fit, the refusals,
and bags written by the project's recorder and by others."""
import dataclasses
import re

import numpy as np
import pytest
import scipy.signal
from conftest import short_config
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.specimens import spring_mass_damper
from rths_bringup.graph import run_graph
from rths_bringup.offline import run_offline
from rths_compensator.feedforward import AllPoleModel
from rths_compensator.frequency_response import FrequencyResponse, estimate_frf
from rths_compensator.identification import IdentificationSettings, feedback_settings_of, \
    identify_bag, identify_recording
from rths_compensator.model_fit import FitError, all_pole_response, fit_all_pole
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from rths_compensator.registry import make_compensator
from rths_msgs_py.bag import read_recording, write_recording

KNOWN = AllPoleModel(b0=2.9e6, a=(2.9e6, 7.5e4, 300.0))


def actuator_test(duration=20.0, rms=3e-4, f_max=50.0, **overrides):
    """A BLWN actuator test on the benchmark rig, no compensation (u = x_d)."""
    return short_config('benchmark_el_centro', duration=duration, trajectory__kind='blwn',
                        trajectory__f_max=f_max, trajectory__rms=rms, trajectory__seed=3,
                        trajectory__ramp=1.0, **{'compensator__algorithm': 'none', **overrides})


def test_frf_of_the_simulated_plant_within_2_percent_and_2_degrees():
    """High signal-to-noise BLWN through the actuator simulator (noise, A/D on): the H1
    estimate matches the plant's transfer function over 0-30 Hz. The step convention holds
    u[n] over the interval before x_m[n] is sampled: a half-sample lead on G(j w)."""
    rec = run_offline(actuator_test(), progress=False)
    frf = estimate_frf(rec.command[:, 0], rec.measured_position[:, 0], rec.dt, segment=2.0)
    band = frf.band(0.5, 30.0)
    plant = ServoHydraulicPlant(ServoHydraulicParameters(), spring_mass_damper(), rec.dt)
    num, den = plant.transfer_function()
    _, g = scipy.signal.freqs(num, den, 2 * np.pi * band.frequency)
    ratio = band.response / (g * np.exp(1j * np.pi * band.frequency * rec.dt))
    assert np.max(np.abs(np.abs(ratio) - 1)) < 0.02
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 2.0


def synthetic(model, f, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    h = all_pole_response(model, f) * (1 + noise * (rng.standard_normal(len(f))
                                                    + 1j * rng.standard_normal(len(f))))
    return FrequencyResponse(f, h, np.ones_like(f))


@pytest.mark.parametrize('static_gain', [None, 1.0])
def test_fit_recovers_a_known_third_order_model(static_gain):
    frf = synthetic(KNOWN, np.linspace(0.25, 50, 200), noise=0.005)
    model = fit_all_pole(frf, 3, static_gain=static_gain)
    np.testing.assert_allclose(model.a, KNOWN.a, rtol=0.02)
    assert model.b0 == pytest.approx(KNOWN.b0, rel=0.02)


def test_unstable_fit_is_refused():
    # data of a plant with a right-half-plane pole pair: the best all-pole fit is unstable
    f = np.linspace(0.25, 50, 200)
    s = 2j * np.pi * f
    h = 1e6 / ((s + 100) * (s ** 2 - 20 * s + 1e4))
    with pytest.raises(FitError, match='unstable'):
        fit_all_pole(FrequencyResponse(f, h, np.ones_like(f)), 3)


def test_low_coherence_is_refused_with_where():
    rec = run_offline(actuator_test(duration=10.0), progress=False)
    rec.measured_position[:] = np.random.default_rng(1).standard_normal(
        rec.measured_position.shape) * 1e-3
    with pytest.raises(FitError, match='coherence too low.*worst at'):
        identify_recording(rec, IdentificationSettings(segment=1.0))


def test_recording_with_clipped_commands_is_refused():
    rec = run_offline(actuator_test(duration=6.0, rms=2e-3), progress=False)
    with pytest.raises(FitError, match='velocity_limited_steps'):
        identify_recording(rec, IdentificationSettings(segment=1.0))


def test_identify_a_bag_written_with_other_topic_names(tmp_path):
    rec = run_offline(actuator_test(duration=12.0), progress=False)
    bag = write_recording(rec, tmp_path / 'lab_bag', storage='mcap', namespace='/lab/act0')
    out = tmp_path / 'params.yaml'
    with pytest.raises(Exception, match='no messages on the command topic /rths/command, the '
                                        'measurement topic /rths/measurement'):
        identify_bag(bag, out, IdentificationSettings(segment=2.0), progress=False)
    # a topic given wrong is named as given, not by its role alone (issue 22, part 4)
    with pytest.raises(Exception, match='no messages on the command topic /lab/act0/cmd '):
        identify_bag(bag, out, IdentificationSettings(segment=2.0), progress=False,
                     topic_names={'command': '/lab/act0/cmd',
                                  'measurement': '/lab/act0/measurement'})
    plants = identify_bag(bag, out, IdentificationSettings(segment=2.0),
                          topic_names={'command': '/lab/act0/command',
                                       'measurement': '/lab/act0/measurement'}, progress=False)
    assert plants[0].errors[0].magnitude_percent < 5.0  # 0-10 Hz
    assert (tmp_path / 'params_bode.png').stat().st_size > 10_000


@pytest.mark.parametrize('sigma', [1.6e-5, 5e-5, 0.0])
def test_the_sensor_noise_the_feedback_is_designed_on_is_read_off_the_recording(tmp_path,
                                                                                sigma):
    """Issue 25: the Kalman filter's sensor noise is the rig's, read off the identification
    test above its band (within 3 % of the recorded x_m - x_true; without sensor noise, the
    A/D converter's quantization), not the simulated plant's setting; the parameter file's
    feedback section uses it. A recording with no noise at all keeps the default (a filter
    cannot be designed on none)."""
    from rths_compensator.feedback import FeedbackSettings
    rec = run_offline(actuator_test(duration=12.0, plant__displacement_noise=sigma,
                                    plant__noise=sigma > 0), progress=False)
    recorded = float(np.std(rec.measured_position[:, 0] - rec.true_position[:, 0]))
    out = tmp_path / 'params.yaml'
    plant, = identify_bag(write_recording(rec, tmp_path / 'bag'), out,
                          IdentificationSettings(segment=2.0), progress=False)
    assert plant.sensor_noise == pytest.approx(recorded, rel=0.03)
    assert read_parameter_file(out)['feedback.sensor_noise'] == \
        pytest.approx(plant.sensor_noise)
    assert f'actuator_1 {plant.sensor_noise:.3g} m' in out.read_text()
    quiet = dataclasses.replace(plant, sensor_noise=0.0)
    assert feedback_settings_of([quiet]).sensor_noise == FeedbackSettings().sensor_noise


def test_identify_the_recorders_bag_and_load_the_parameter_file(tmp_path, domain_id):
    """ROS lock-step actuator test -> recorder bag -> identification -> parameter file that
    the compensator builds from; the identified static gain is the plant's (about 1.0075)."""
    cfg = actuator_test(duration=8.0, dt=1 / 1024)
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0
    out = tmp_path / 'identified.yaml'
    plants = identify_bag(result.recording, out, IdentificationSettings(segment=1.0, f_min=1.0),
                          progress=False)
    model = plants[0].model
    rec = read_recording(result.recording)
    assert rec.complete_rows().all(), result.logs['recorder'].read_text()
    assert model.b0 / model.a[0] == pytest.approx(1.0075, abs=0.02), \
        result.logs['recorder'].read_text()
    params = read_parameter_file(out)
    assert params['algorithm'] == 'feedforward'
    ff = make_compensator('feedforward', params, ['actuator_1'], cfg['dt'])
    assert ff.models[0] == model


def test_both_identifications_check_their_band_the_same_way():
    from rths_compensator.identification import ErrorModelSettings, IdentificationSettings
    for cls in (IdentificationSettings, ErrorModelSettings):
        with pytest.raises(ValueError, match='f_min must be >= 0 and below f_max'):
            cls(f_min=30.0, f_max=20.0)
        with pytest.raises(ValueError, match='min_coherence must be in'):
            cls(min_coherence=0.0)
    assert (IdentificationSettings().f_max, ErrorModelSettings().f_max) == (50.0, 40.0)


def test_the_identify_executable_writes_what_identify_bag_writes(tmp_path, domain_id):
    """``ros2 run rths_compensator identify`` (found through the ament index) with the
    settings as ROS parameters: the same parameter file as identify_bag; no bag is named."""
    import os
    import subprocess

    from rths_bringup.graph import executable
    rec = run_offline(actuator_test(duration=12.0), progress=False)
    bag = write_recording(rec, tmp_path / 'bag')
    identify_bag(bag, tmp_path / 'library.yaml', IdentificationSettings(segment=2.0, f_max=40.0),
                 progress=False)
    exe = str(executable('rths_compensator', 'identify'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.run([exe, '--ros-args', '-p', f'bag:={bag}', '-p', 'segment:=2.0',
                           '-p', 'f_max:=40.0', '-p', f'output:={tmp_path / "node.yaml"}'],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert read_parameter_file(tmp_path / 'node.yaml') == \
        read_parameter_file(tmp_path / 'library.yaml')
    proc = subprocess.run([exe], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2 and 'parameter bag is required' in proc.stdout + proc.stderr


def test_another_labs_first_stage_test_gives_its_error_model_through_its_topics(tmp_path,
                                                                               capsys):
    """rths identify-error reads a bag with the lab's own topic names (issue 22, part 4):
    the same second stage as from the same test under the contract's names, and it says
    which dt it read and from where."""
    from rths_bringup.cli import main
    rec = run_offline(actuator_test(duration=12.0, rms=1.2e-4, f_max=40.0,
                                    compensator__algorithm='feedforward'), progress=False)
    ours = write_recording(rec, tmp_path / 'ours')
    theirs = write_recording(rec, tmp_path / 'theirs', namespace='/lab/act0')
    first = str(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    common = ['--first-stage', first, '--segment', '2']

    def run(argv):
        with pytest.raises(SystemExit) as end:
            main(argv)
        return end.value.code

    assert run(['identify-error', str(ours), '--output', str(tmp_path / 'a.yaml'), *common]) == 0
    err = capsys.readouterr().err
    assert "steps of actuator_1 at dt = 0.000244141 s (4096 Hz), from the bag's rths.dt" in err
    assert run(['identify-error', str(theirs), '--output', str(tmp_path / 'b.yaml'),
                *common]) != 0   # the contract's topics are not in their bag
    assert 'no messages on the desired topic /rths/desired' in capsys.readouterr().err
    assert run(['identify-error', str(theirs), '--output', str(tmp_path / 'b.yaml'), *common,
                '--desired-topic', '/lab/act0/desired', '--command-topic', '/lab/act0/command',
                '--measurement-topic', '/lab/act0/measurement']) == 0
    a, b = (read_parameter_file(tmp_path / f'{n}.yaml') for n in 'ab')
    assert a['second_stage.actuator_1.sos'] == b['second_stage.actuator_1.sos']
    # a gain step asked for: said, written, and one more (first-order) inverse section
    assert run(['identify-error', str(ours), '--output', str(tmp_path / 'c.yaml'), *common,
                '--gain-step']) == 0
    said, = [line for line in capsys.readouterr().err.splitlines() if 'gain step x' in line]
    text = (tmp_path / 'c.yaml').read_text()
    assert "'gain_step': True" in text and said.split('gain step ')[1][:7] in text
    sos = np.reshape(read_parameter_file(tmp_path / 'c.yaml')['second_stage.actuator_1.sos'],
                     (-1, 6))
    assert len(sos) == len(a['second_stage.actuator_1.sos']) // 6 + 1
    assert sos[-1][2] == 0.0 and sos[-1][5] == 0.0


def test_a_fit_error_up_to_30_hz_is_warned_of():
    """The paper's W30 and C30 run to 30 Hz: a 29.5 % miss at 20-30 Hz is warned of, one at
    30-40 Hz (the servo-valve mode a third-order G_m leaves to the second stage) is not."""
    from rths_compensator.identification import IdentifiedPlant, fit_warnings
    from rths_compensator.model_fit import BandError
    frf = FrequencyResponse(np.array([1.0]), np.array([1.0 + 0j]), np.ones(1))
    plant = IdentifiedPlant('a1', KNOWN, frf, [BandError(0.0, 10.0, 1.0, 2.0),
                                                BandError(20.0, 30.0, 29.5, 3.0),
                                                BandError(30.0, 40.0, 40.0, 3.0)])
    warned, = fit_warnings(plant, IdentificationSettings())
    assert warned.startswith('a1 20-30 Hz: G_m misses the measured response by 29.5 %')


def amplitude_pair(specimen: str, tmp_path, properties: dict | None = None):
    """Two identification tests of one rig, 12 s each: W50 at 0.2 mm RMS and W15 at 0.7 mm
    (the amplitude of a test), written as recordings."""
    paths = []
    for rms, f_max in ((2e-4, 50.0), (7e-4, 15.0)):
        cfg = actuator_test(duration=12.0, rms=rms, f_max=f_max, dt=1 / 1024,
                            plant__specimen=specimen,
                            plant__specimen_properties=properties or {})
        rec = run_offline(cfg, progress=False)
        assert not any(int(v) for k, v in rec.limit_counts().items() if k.endswith('steps'))
        paths.append(write_recording(rec, tmp_path / f'{specimen}_{rms * 1e3:g}mm'))
    return paths


def test_identify_says_a_yielding_rig_is_amplitude_dependent_and_a_linear_one_is_not(
        tmp_path, capsys):
    """rths identify --compare: the brace's response at 0.7 mm RMS is 3 % above the one G_m
    was fitted to at 0.2 mm (it yielded: softer against the actuator), far beyond the
    estimates' random error, and is warned of, on the console and in the parameter file;
    the linear rig's agree within their error and are not."""
    from rths_bringup.cli import main
    from rths_compensator.identification import amplitude_warnings
    settings = IdentificationSettings(segment=2.0)
    results = {}
    for specimen in ('spring_mass_damper', 'bouc_wen'):
        fitted, other = amplitude_pair(specimen, tmp_path)
        out = tmp_path / f'{specimen}.yaml'
        plant, = identify_bag(fitted, out, settings, progress=False, amplitude_bags=[other])
        comparison, = plant.amplitudes
        assert comparison.rms > 2.5 * comparison.fitted_rms
        results[specimen] = (plant, comparison.bands[0], out.read_text())
    linear, low, text = results['spring_mass_damper']
    assert abs(low.magnitude_percent) < max(0.5, 3 * low.noise_percent)
    assert amplitude_warnings(linear) == [] and 'amplitude dependent' not in text
    brace, low, text = results['bouc_wen']
    assert (low.f_min, low.f_max) == (0.0, 10.0) and low.significant
    assert low.magnitude_percent > 2.0 > 5 * low.noise_percent
    warned = amplitude_warnings(brace)[0]
    assert warned.startswith('actuator_1 0-10 Hz: the response at 0.5') and \
        'the rig is amplitude dependent' in warned
    assert f'# WARNING: {warned}' in text and 'beyond tolerance' in text
    with pytest.raises(SystemExit) as end:
        main(['identify', str(fitted), '--compare', str(other), '--segment', '2',
              '--output', str(tmp_path / 'cli.yaml')])
    assert end.value.code == 0
    assert f'[rths] WARNING: {warned}' in capsys.readouterr().err


def test_a_comparison_recording_of_another_rig_or_clipped_is_refused(tmp_path):
    from rths_compensator.identification import compare_amplitudes, identify_recording
    settings = IdentificationSettings(segment=2.0)
    fitted = run_offline(actuator_test(duration=12.0, rms=2e-4, dt=1 / 1024), progress=False)
    plants = identify_recording(fitted, settings)
    faster = run_offline(actuator_test(duration=12.0, rms=2e-4), progress=False)
    with pytest.raises(FitError, match=re.escape("other.bag: dt 0.000244141 s differs from the "
                                                 "identified recording's 0.000976562 s")):
        compare_amplitudes(plants, fitted, faster, 'other.bag', settings)
    clipped = run_offline(actuator_test(duration=12.0, rms=3e-3, dt=1 / 1024), progress=False)
    with pytest.raises(FitError, match='clipped.bag: the safety limits clipped commands'):
        compare_amplitudes(plants, fitted, clipped, 'clipped.bag', settings)
