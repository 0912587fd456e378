"""Scores against the plant's truth and against sensor noise (issue 10, part 1): the
simulated actuator records the true displacement, J2true/J3true use it, and J2 is corrected
for the noise floor estimated where the structure is at rest."""
import numpy as np
import pytest
from conftest import short_config
from rths_bringup.evaluation import reference_response, run_criteria, sensor_noise
from rths_bringup.metrics import benchmark_criteria, estimate_sensor_noise, noise_criteria, \
    quiet_stretch
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import read_recording, write_recording

DT = 1 / 1024


def known_error_run(gain=1.02, sigma=2e-5, quiet=2.0, seed=0):
    """x_d: 2 s at rest, then 10 s of a 2 mm, 1.5 Hz sine; the truth 2 % too large; the
    sensor adds white noise of ``sigma``."""
    t = np.arange(0, quiet + 10.0, DT)
    xd = np.where(t < quiet, 0.0, 2e-3 * np.sin(2 * np.pi * 1.5 * (t - quiet)))
    truth = gain * xd
    xm = truth + np.random.default_rng(seed).normal(0, sigma, len(t))
    return xd, truth, xm


def test_truth_and_noise_corrected_j2_recover_a_known_error():
    xd, truth, xm = known_error_run()
    j = benchmark_criteria(xd, xm, DT, truth=truth)
    assert j['J2true'] == pytest.approx(2.0, rel=1e-9)
    assert j['J3true'] == pytest.approx(2.0, rel=1e-9)
    floor = 100 * 2e-5 / np.std(xd)
    assert j['noise_floor'] == pytest.approx(floor, rel=0.05)
    assert j['J2'] == pytest.approx(np.hypot(2.0, floor), rel=0.02)  # adds in quadrature
    assert j['J2corrected'] == pytest.approx(2.0, abs=0.05)
    assert abs(j['J2'] - 2.0) > 0.5  # the noise moved J2 itself well away from the truth


def test_quiet_stretch_and_given_noise():
    xd, truth, xm = known_error_run()
    quiet = quiet_stretch(xd, DT)
    assert quiet.start == 0 and abs(quiet.stop * DT - 2.0) < 0.01
    assert estimate_sensor_noise(xd, xm, DT) == pytest.approx(2e-5, rel=0.05)
    _, _, xm_no_rest = known_error_run(quiet=0.0)
    xd_no_rest = known_error_run(quiet=0.0)[0]
    none = noise_criteria(xd_no_rest, xm_no_rest, DT)
    assert none['J2corrected'] is None and none['noise_floor'] is None and none['J2true'] is None
    given = noise_criteria(xd_no_rest, xm_no_rest, DT, noise_sigma=2e-5)
    assert given['J2corrected'] == pytest.approx(2.0, abs=0.05)


def test_an_offline_recording_carries_the_truth_and_scores_it(tmp_path):
    """The recording of a benchmark run holds the plant's true displacement: x_m differs from
    it by the sensor's noise alone, and evaluate's J2true is J2 computed with it."""
    cfg = short_config('benchmark_el_centro', duration=7.0)
    rec = read_recording(write_recording(run_offline(cfg, progress=False), tmp_path / 'rec'))
    assert rec.true_position is not None and rec.true_force is not None
    residual = rec.measured_position[:, 0] - rec.true_position[:, 0]
    assert np.std(residual) == pytest.approx(1.6e-5, rel=0.1)  # the benchmark's sensor
    criteria = run_criteria(rec, reference_response(cfg))['actuator_1']
    expected = benchmark_criteria(rec.desired_position[:, 0], rec.measured_position[:, 0],
                                  rec.dt, truth=rec.true_position[:, 0])
    assert criteria['J2true'] == pytest.approx(expected['J2true'], rel=1e-12)
    assert criteria['J2true'] < criteria['J2']
    noise = sensor_noise(rec)['actuator_1']  # El Centro: the NS is at rest for 0.5 s or more
    assert noise['source'].startswith('quiet stretch')
    assert noise['sigma_m'] == pytest.approx(1.6e-5, rel=0.25)
    rec.true_position[5, 0] = np.nan  # a lost truth message: no truth score at all
    assert run_criteria(rec, None)['actuator_1']['J2true'] is None
