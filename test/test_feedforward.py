"""Feedforward inverts a known third-order model."""
import numpy as np
import pytest
import scipy.signal
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.registry import CompensatorConfigError, make_compensator
from rths_msgs_py.signals import InterfaceMotion

MODEL = AllPoleModel(b0=2.9e6, a=(2.9e6, 7.5e4, 300.0))


def test_feedforward_exactly_inverts_a_known_third_order_model():
    dt = 1 / 4096
    t = np.arange(int(2.0 / dt)) * dt
    w = 2 * np.pi * 4.0
    ramp = 1 - np.exp(-(t / 0.2) ** 2)  # smooth start from rest
    x = 1e-3 * np.sin(w * t) * ramp
    v = np.gradient(x, dt, edge_order=2)
    a = np.gradient(v, dt, edge_order=2)
    ff = ModelFeedforward([MODEL], dt)
    u = np.array([ff.step(InterfaceMotion(k, x[k:k + 1], v[k:k + 1], a[k:k + 1]))[0]
                  for k in range(len(t))])
    _, y, _ = scipy.signal.lsim(([MODEL.b0], MODEL.denominator), u, t)
    err = np.max(np.abs(y - x)[len(t) // 2:])
    assert err < 2e-3 * 1e-3  # 0.2 % of the amplitude: the backward-difference jerk only
    # without compensation the same model lags visibly
    _, y0, _ = scipy.signal.lsim(([MODEL.b0], MODEL.denominator), x, t)
    assert np.max(np.abs(y0 - x)[len(t) // 2:]) > 50 * err


def test_unstable_model_is_refused():
    with pytest.raises(ValueError, match='unstable'):
        AllPoleModel(b0=1.0, a=(1.0, -2.0, 1.0))


def test_missing_model_parameter_is_named():
    with pytest.raises(CompensatorConfigError, match='model.actuator_1.a'):
        make_compensator('feedforward', {'model.actuator_1.b0': 1.0}, ['actuator_1'], 1e-3)


def test_unknown_algorithm_is_named():
    with pytest.raises(CompensatorConfigError, match="'smith_predictor'"):
        make_compensator('smith_predictor', {}, ['actuator_1'], 1e-3)
