"""The error model (envelopes, constrained fit, bounded inverse) and the two-stage compensator."""
import numpy as np
import pytest
import scipy.signal
from conftest import short_config
from rths_bringup.offline import run_offline
from rths_compensator.error_model import (EnvelopeTarget, ErrorModel, SecondOrderSection,
                                          envelope_points, envelope_target, fit_error_model)
from rths_compensator.frequency_response import FrequencyResponse, estimate_frf
from rths_compensator.identification import (ErrorModelSettings, IdentificationSettings,
                                             identify_error_recording, identify_recording,
                                             parameter_file_text, two_stage_parameter_text)
from rths_compensator.model_fit import FitError
from rths_compensator.parameters import read_parameter_file
from rths_compensator.registry import CompensatorConfigError, make_compensator
from rths_compensator.two_stage import SosFilter
from rths_msgs_py.signals import InterfaceMotion

F = np.arange(0.05, 40.0, 0.05)
TREND = 1 + 0.2 * (F / 40) ** 2


@pytest.mark.parametrize('envelope, sign', [('lower', 1.0), ('upper', -1.0)])
def test_second_order_extrema_find_a_known_envelope(envelope, sign):
    """A smooth trend plus a slow non-negative ripple touching it every 4 Hz plus a fast
    ripple: first-order extrema follow the fast ripple, second-order ones the trend."""
    ripple = 0.05 * np.abs(np.sin(np.pi * F / 4.0)) + 0.02 * (1 + np.sin(2 * np.pi * F / 0.4))
    y = TREND + sign * ripple
    idx = envelope_points(y, envelope)[1:-1]  # the ends are kept by construction
    assert len(idx) >= 8
    assert np.max(np.abs(y[idx] - TREND[idx])) < 0.015  # the ripple itself reaches 0.09
    first = envelope_points.__globals__['local_extrema'](y, envelope)
    assert len(first) > 5 * len(idx)  # the fast ripple alone gives many more


def test_envelope_target_is_smooth_through_the_points():
    noisy = TREND + 0.05 * np.abs(np.sin(np.pi * F / 4.0)) + 0.02 * (1 + np.sin(2 * np.pi * F / 0.4))
    frf = FrequencyResponse(F, noisy * np.exp(-1j * np.radians(5) * F / 40), np.ones_like(F))
    target = envelope_target(frf)
    inner = (F > 4) & (F < 36)
    assert np.max(np.abs(np.abs(target.response[inner]) - TREND[inner])) < 0.015
    np.testing.assert_allclose(np.angle(target.response[inner]),
                               -np.radians(5) * F[inner] / 40, atol=1e-9)


KNOWN = ErrorModel((SecondOrderSection(500.0, 0.6, 420.0, 0.45),), 1 / 4096)


def test_fit_recovers_a_known_minimum_phase_error_model():
    target = EnvelopeTarget(F, (F, F), (F, F), KNOWN.response(F))
    fitted = fit_error_model(target, KNOWN.dt, sections=1, min_damping=0.3,
                             out_of_band_weight=0.0)
    ratio = fitted.response(F) / KNOWN.response(F)
    assert np.max(np.abs(np.abs(ratio) - 1)) < 0.005
    assert np.max(np.abs(np.angle(ratio))) < np.radians(0.3)


def test_inverse_sections_invert_the_error_model_in_band():
    _, h_inv = scipy.signal.sosfreqz(KNOWN.inverse_sos(), worN=F, fs=1 / KNOWN.dt)
    product = h_inv * KNOWN.response(F)
    assert np.max(np.abs(product - 1)) < 0.01  # Tustin warping, small below 40 Hz at 4096 Hz


def test_inverse_gain_bound_refuses_with_where():
    # a target that falls off like a second-order low-pass asks for a large inverse gain
    s = 2j * np.pi * F
    falling = 1 / (1 + s / 150) ** 2
    target = EnvelopeTarget(F, (F, F), (F, F), falling)
    with pytest.raises(FitError, match=r'inverse error model has gain .* at .* Hz'):
        fit_error_model(target, 1 / 4096, sections=1, max_inverse_gain=1.5,
                        out_of_band_weight=0.0)


def test_sos_filter_matches_scipy_and_refuses_unstable_sections():
    sos = scipy.signal.butter(4, 50, fs=1024, output='sos')
    x = np.random.default_rng(2).standard_normal(500)
    flt = SosFilter(sos)
    np.testing.assert_allclose([flt.step(v) for v in x], scipy.signal.sosfilt(sos, x),
                               atol=1e-12)
    with pytest.raises(ValueError, match='unstable'):
        SosFilter(np.array([[1.0, 0, 0, 1.0, -2.5, 1.5]]))


def test_two_stage_parameters_are_checked():
    base = {'model.actuator_1.b0': 2.9e6, 'model.actuator_1.a': [2.9e6, 7.5e4, 300.0]}
    with pytest.raises(CompensatorConfigError, match='second_stage.actuator_1.sos'):
        make_compensator('two_stage', base, ['actuator_1'], 1 / 4096)
    with pytest.raises(CompensatorConfigError, match='6 coefficients'):
        make_compensator('two_stage', {**base, 'second_stage.actuator_1.sos': [1.0, 0.0]},
                         ['actuator_1'], 1 / 4096)


def test_identity_second_stage_equals_feedforward():
    base = {'model.actuator_1.b0': 2.9e6, 'model.actuator_1.a': [2.9e6, 7.5e4, 300.0]}
    ff = make_compensator('feedforward', base, ['actuator_1'], 1 / 4096)
    ts = make_compensator('two_stage', {**base, 'second_stage.actuator_1.sos':
                                        [1.0, 0, 0, 1.0, 0, 0]}, ['actuator_1'], 1 / 4096)
    t = np.arange(200) / 4096
    for k, tk in enumerate(t):
        m = InterfaceMotion(k, np.array([np.sin(tk)]), np.array([np.cos(tk)]),
                            np.array([-np.sin(tk)]))
        assert ts.step(m)[0] == pytest.approx(ff.step(m)[0], rel=1e-12, abs=1e-15)


def blwn_test(algorithm, params, f_max, duration, seed):
    """Noise-free benchmark rig (the sensor noise of the benchmark swamps a small-amplitude
    W40 on its own), BLWN of 80 um RMS: inside the actuator's velocity limit with feedforward."""
    return short_config('benchmark_el_centro', duration=duration, trajectory__kind='blwn',
                        trajectory__f_max=f_max, trajectory__rms=8e-5, trajectory__seed=seed,
                        trajectory__ramp=1.0, compensator__algorithm=algorithm,
                        compensator__parameters=params, plant__noise=False)


def test_two_stage_brings_xm_over_xd_closer_to_one_than_feedforward(tmp_path):
    """The paper's workflow, offline: identify G_m from W50, run the first stage on a BLWN,
    identify G_e from it, then compare both compensators on W30."""
    rec = run_offline(blwn_test('none', None, 50.0, 20.0, 3), progress=False)
    ff_file = tmp_path / 'ff.yaml'
    ff_file.write_text(parameter_file_text(identify_recording(rec, IdentificationSettings()),
                                           'test', IdentificationSettings()))
    rec = run_offline(blwn_test('feedforward', str(ff_file), 50.0, 20.0, 5), progress=False)
    settings = ErrorModelSettings(magnitude_envelope='none', phase_envelope='none')
    models = identify_error_recording(rec, settings)
    ts_file = tmp_path / 'ts.yaml'
    ts_file.write_text(two_stage_parameter_text(read_parameter_file(ff_file), models, 'test',
                                                settings))
    assert read_parameter_file(ts_file)['algorithm'] == 'two_stage'
    results = {}
    for algorithm, params in (('feedforward', ff_file), ('two_stage', ts_file)):
        r = run_offline(blwn_test(algorithm, str(params), 30.0, 12.0, 11), progress=False)
        frf = estimate_frf(r.desired_position[:, 0], r.measured_position[:, 0], r.dt, 2.0)
        band = frf.band(1.0, 30.0)
        results[algorithm] = (np.mean(np.abs(band.response - 1)),
                              np.max(np.abs(band.phase_deg)))
    assert results['two_stage'][0] < 0.8 * results['feedforward'][0]
    assert results['two_stage'][1] < results['feedforward'][1]
    assert results['two_stage'][1] < 5.5  # degrees up to 30 Hz


def test_non_minimum_phase_or_unstable_sections_are_refused():
    with pytest.raises(FitError, match='not minimum phase'):
        SecondOrderSection(500.0, -0.2, 400.0, 0.4)
    with pytest.raises(FitError, match='unstable'):
        SecondOrderSection(500.0, 0.4, 400.0, -0.1)
