"""Prescribed actuator-test motions: band, amplitude and consistent derivatives."""
import numpy as np
import pytest
from conftest import short_config
from rths_bringup.offline import run_offline
from rths_numerical.trajectory import band_limited_motion, chirp_motion, file_motion

DT = 1 / 1024


def assert_consistent_derivatives(m, dt):
    """v and a agree with central differences of x and v."""
    for lower, upper in ((0, 1), (1, 2)):
        diff = (m[lower, 2:] - m[lower, :-2]) / (2 * dt)
        scale = np.max(np.abs(m[upper]))
        assert np.max(np.abs(diff - m[upper, 1:-1])) < 1e-2 * scale  # differences' own error


def test_blwn_has_the_band_and_rms_asked_for():
    m = band_limited_motion(int(20 / DT), DT, 0.0, 20.0, 1e-3, seed=4, ramp=0.0)
    assert np.sqrt(np.mean(m[0] ** 2)) == pytest.approx(1e-3, rel=1e-9)
    f = np.fft.rfftfreq(m.shape[1], DT)
    power = np.abs(np.fft.rfft(m[0])) ** 2
    assert power[f > 20.5].sum() < 1e-20 * power.sum()
    assert_consistent_derivatives(m, DT)


def test_blwn_ramps_start_and_end_at_rest():
    m = band_limited_motion(int(5 / DT), DT, 0.0, 10.0, 1e-3, seed=1, ramp=1.0)
    np.testing.assert_allclose(m[:, 0], 0.0, atol=1e-15)
    assert np.max(np.abs(m[0, -3:])) < 1e-6
    assert_consistent_derivatives(m, DT)


def test_chirp_derivatives_are_exact():
    m = chirp_motion(int(10 / DT), DT, 1.0, 20.0, 2e-3, ramp=0.5)
    assert np.max(np.abs(m[0])) == pytest.approx(2e-3, rel=1e-3)
    assert_consistent_derivatives(m, DT)


def test_file_trajectory_and_bad_file(tmp_path):
    t = np.arange(0, 2, 0.01)
    path = tmp_path / 'motion.txt'
    np.savetxt(path, np.stack([t, 1e-3 * np.sin(2 * np.pi * t)], 1))
    m = file_motion(path, int(1.5 / DT), DT)
    k = int(0.25 / DT)
    assert m[0, k] == pytest.approx(1e-3, rel=1e-4)
    assert m[1, k] == pytest.approx(0.0, abs=1e-5)
    path.write_text('0 0\n')
    with pytest.raises(ValueError, match='motion.txt'):
        file_motion(path, 10, DT)


def test_actuator_test_runs_through_the_offline_loop():
    cfg = short_config('benchmark_el_centro', duration=2.0, trajectory__kind='blwn',
                       trajectory__f_max=10.0, trajectory__ramp=0.2)
    rec = run_offline(cfg, progress=False)
    assert np.sqrt(np.mean(rec.desired_position ** 2)) > 5e-4
    # the benchmark rig's nominal feedforward model is good to ~1 % below 20 Hz
    err = rec.measured_position - rec.desired_position
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * np.sqrt(np.mean(rec.desired_position ** 2))
