"""Peer compensators (Horiuchi et al. 1999, Chen & Ricles 2009, Chae et al. 2013) against
what each one exactly inverts, and the ATS's measurement-paced lock-step over DDS."""
import numpy as np
import pytest
import scipy.signal
import yaml
from conftest import short_config
from rths_bringup.graph import run_graph
from rths_bringup.offline import run_offline
from rths_compensator.adaptive_time_series import AdaptiveTimeSeriesCompensator, AtsSettings
from rths_compensator.inverse_compensation import InverseCompensation
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from rths_compensator.polynomial_extrapolation import (PolynomialExtrapolation,
                                                       extrapolation_coefficients)
from rths_compensator.registry import ALGORITHMS, CompensatorConfigError, make_compensator
from rths_msgs_py.bag import read_recording
from rths_msgs_py.signals import InterfaceMotion, Measurement
from test_graph import assert_same_run

DT = 1.0 / 1024


def motion(k, x, v=0.0, a=0.0):
    return InterfaceMotion(k, np.atleast_1d(x), np.atleast_1d(v), np.atleast_1d(a))


def test_horiuchi_coefficients_closed_form():
    a = 2.7
    expected = [(a + 1) * (a + 2) * (a + 3) / 6, -a * (a + 2) * (a + 3) / 2,
                a * (a + 1) * (a + 3) / 2, -a * (a + 1) * (a + 2) / 6]
    np.testing.assert_allclose(extrapolation_coefficients(a, 3), expected, rtol=1e-14)
    np.testing.assert_allclose(extrapolation_coefficients(a, 1), [1 + a, -a], rtol=1e-14)


@pytest.mark.parametrize('order, spacing', [(1, 1), (2, 7), (3, 0), (3, 5)])
def test_polynomial_extrapolation_is_exact_on_polynomials(order, spacing):
    tau = 0.0213
    coeffs = [1e-3, -2e-3, 5e-2, 3e-1][:order + 1]
    x = lambda t: np.polyval(coeffs[::-1], t)  # noqa: E731
    comp = PolynomialExtrapolation([tau], DT, order, spacing)
    t = np.arange(400) * DT
    out = np.array([comp.step(motion(k, x(tk)))[0] for k, tk in enumerate(t)])
    full = comp.spacing[0] * order  # from here the history holds the polynomial only
    np.testing.assert_allclose(out[full:], x(t[full:] + tau), rtol=1e-9, atol=1e-12)


def test_inverse_compensation_inverts_its_first_order_model():
    tau = 0.011
    comp = InverseCompensation([tau], DT)
    alpha = 1 + tau / DT
    t = np.arange(2000) * DT
    xd = 1e-3 * np.sin(2 * np.pi * 3 * t) * np.sin(np.pi * t / t[-1])
    xm, out = 0.0, []
    for k, x in enumerate(xd):
        u = comp.step(motion(k, x))[0]
        xm = xm + (u - xm) / alpha  # Chen & Ricles' discrete actuator model
        out.append(xm)
    np.testing.assert_allclose(out, xd, atol=1e-15)
    # and its lag is the delay it was given: x_m of the uncompensated model lags by tau
    raw = scipy.signal.lfilter([1 / alpha], [1, -(alpha - 1) / alpha], xd)
    lag = np.argmax([np.dot(xd[:-j or None], raw[j:]) for j in range(40)])
    assert abs(lag * DT - tau) <= DT


def second_order_actuator(a, dt):
    """x = u / (a2 s^2 + a1 s + a0), exactly discretized: its inverse is the ATS's model."""
    sys = scipy.signal.cont2discrete(([1.0], a[::-1]), dt, method='foh')
    return scipy.signal.dlti(*sys[:2], dt=dt)


def run_ats(settings, true, seconds=12.0, rms=2e-3, seed=3):
    n = int(seconds / DT)
    rng = np.random.default_rng(seed)
    sos = scipy.signal.butter(4, 8.0, fs=1 / DT, output='sos')
    xd = scipy.signal.sosfiltfilt(sos, rng.standard_normal(n))
    xd *= rms / np.std(xd)
    vd, ad = np.gradient(xd, DT), np.gradient(np.gradient(xd, DT), DT)
    plant = second_order_actuator(true, DT)
    b, a = plant.num.ravel(), plant.den.ravel()
    comp = AdaptiveTimeSeriesCompensator([settings], DT)
    u_hist, x_hist = np.zeros(len(b)), np.zeros(len(a) - 1)
    xm = np.empty(n)
    for k in range(n):
        u = comp.step(motion(k, xd[k], vd[k], ad[k]))[0]
        u_hist = np.roll(u_hist, 1)
        u_hist[0] = u
        x = (b @ u_hist - a[1:] @ x_hist) / a[0]  # the plant's difference equation
        x_hist = np.roll(x_hist, 1)
        x_hist[0] = x
        xm[k] = x
        comp.observe(Measurement(k, np.array([x]), np.zeros(1)))
    return comp, xd, xm


def test_ats_learns_the_inverse_of_a_known_actuator():
    true = np.array([1.05, 0.018, 6.0e-5])  # a0, a1 (s), a2 (s^2)
    start = (1.0, 0.010, 2.0e-5)
    comp, xd, xm = run_ats(AtsSettings(start, (0.5, 0.0, 0.0), (2.0, 0.05, 2e-4),
                                       window=2.0, cutoff=20.0, min_rms=1e-5), true)
    assert comp.updates > 0
    np.testing.assert_allclose(comp.coefficients[0], true, rtol=0.03)
    last = slice(-2048, None)
    assert np.std(xm[last] - xd[last]) < 0.01 * np.std(xd[last])


def test_ats_respects_its_bounds_and_its_excitation_floor():
    true = np.array([1.05, 0.018, 6.0e-5])
    start = (1.0, 0.010, 2.0e-5)
    bounded, _, _ = run_ats(AtsSettings(start, (0.9, 0.0, 0.0), (1.0, 0.012, 1e-4),
                                        window=1.0, min_rms=1e-5), true, seconds=4.0)
    assert bounded.coefficients[0][0] == 1.0 and bounded.coefficients[0][1] == 0.012
    quiet, _, _ = run_ats(AtsSettings(start, (0.5, 0.0, 0.0), (2.0, 0.05, 2e-4),
                                      window=1.0, min_rms=1e-3), true, seconds=4.0, rms=2e-4)
    assert quiet.updates == 0 and tuple(quiet.coefficients[0]) == start


def test_every_algorithm_builds_from_the_nominal_parameter_file():
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    # the two-stage ones need an identified error model: an identity second stage here
    params['second_stage.actuator_1.sos'] = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    for algorithm in ALGORITHMS:
        comp = make_compensator(algorithm, params, ['actuator_1'], DT)
        assert np.isfinite(comp.step(motion(0, 1e-3))).all()


@pytest.mark.parametrize('algorithm, params, words', [
    ('polynomial', {}, ['delay.actuator_1']),
    ('inverse', {'delay.actuator_1': -0.01}, ['delay', '>= 0']),
    ('polynomial', {'delay.actuator_1': 0.01, 'extrapolation.order': 5}, ['order', '1, 2 or 3']),
    ('ats', {}, ['ats.actuator_1.initial']),
    ('ats', {'ats.actuator_1.initial': [1.0, 0.02, 1e-4], 'ats.actuator_1.upper': [0.9, 1, 1]},
     ['ats.actuator_1', 'lower <= initial <= upper']),
    ('ats', {'ats.actuator_1.initial': [1.0, 0.02], }, ['ats.actuator_1', '3 finite']),
])
def test_bad_peer_parameters_name_the_parameter(algorithm, params, words):
    with pytest.raises(CompensatorConfigError) as info:
        make_compensator(algorithm, params, ['actuator_1'], DT)
    for word in words:
        assert word in str(info.value)


def test_ats_over_dds_waits_for_each_measurement_and_equals_offline(tmp_path, domain_id):
    nominal = read_parameter_file(resolve_parameter_file('feedforward_two_story_nominal.yaml'))
    params = {'ats': {'actuator_1': {'initial': nominal['ats.actuator_1.initial'],
                                     'window': 0.05, 'min_rms': 0.0}}}
    path = tmp_path / 'ats.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    cfg = short_config(compensator__algorithm='ats', compensator__parameters=str(path))
    result = run_graph(cfg, tmp_path / 'run', domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['compensator'].read_text()
    offline = run_offline(cfg, progress=False)
    assert_same_run(read_recording(result.recording), offline)
    # it did adapt: the command is not the initial coefficients applied to the desired motion
    a0, a1, a2 = nominal['ats.actuator_1.initial']
    static = a0 * offline.desired_position + a1 * offline.desired_velocity + \
        a2 * offline.desired_acceleration
    assert np.max(np.abs(offline.command - static)) > 1e-3 * np.max(np.abs(static))
