"""The adaptive compensators on a scenario that takes every branch of their refits, printed as
one JSON line (test_compiled_kernels runs it with the kernels compiled and as Python).

Five channels: the first adapts, the second meets a plant at half the gain (its correction
held at its bound freezes), the third a response unrelated to its command (it freezes on its
residual), the fourth stays below the excitation floor, and the safety stage clips the
fifth now and then (it holds).
"""
import hashlib
import json

import numpy as np
from rths_compensator.adaptive_time_series import AdaptiveTimeSeriesCompensator, AtsSettings
from rths_compensator.adaptive_two_stage import AdaptationSettings, AdaptiveTwoStageCompensator
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.two_stage import SosFilter, TwoStageCompensator
from rths_msgs_py.signals import InterfaceMotion, Measurement

DT, M, N = 1 / 4096, 5, 3 * 4096


def digest(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype=float).tobytes()).hexdigest()


def run(comp) -> np.ndarray:
    t = np.arange(N) * DT
    x = 2e-3 * np.sin(2 * np.pi * np.outer(t, [0.7, 1.3, 1.9, 0.9, 2.3]))
    x[:, 3] *= 1e-3                                           # below the excitation floor
    v = np.gradient(x, DT, axis=0)
    acc = np.gradient(v, DT, axis=0)
    gains, delays = np.array([0.95, 0.5, 1.0, 0.95, 0.9]), np.array([8, 4, 0, 8, 6])
    hum = 1e-3 * np.sin(2 * np.pi * 2.3 * t)
    noise = 1.6e-5 * np.random.default_rng(2).standard_normal((N, M))
    u = np.zeros((N, M))
    for k in range(N):
        u[k] = comp.step(InterfaceMotion(k, x[k], v[k], acc[k]))
        late = np.maximum(k - delays, 0)
        xm = gains * u[late, np.arange(M)] * (k >= delays)
        xm[2] = hum[k]                                        # a response unrelated to u
        if k % 1500 < 40:
            comp.limited(np.arange(M) == 4)                   # the safety stage clips ch. 4
        comp.observe(Measurement(k, xm + noise[k], np.zeros(M)))
    return u


def main() -> None:
    p = 2 * np.pi * 2000.0
    model = AllPoleModel(p ** 3, (p ** 3, 3 * p ** 2, 3 * p))
    identity = np.array([[1.0, 0, 0, 1.0, 0, 0]])
    ats2 = AdaptiveTwoStageCompensator(TwoStageCompensator(
        ModelFeedforward([model] * M, DT), [SosFilter(identity)] * M),
        AdaptationSettings(window=0.5), DT)
    ats = AdaptiveTimeSeriesCompensator(
        [AtsSettings((1.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.2, 0.004, 1e-4), window=0.5)] * M, DT)
    out = {}
    for name, comp in (('adaptive_two_stage', ats2), ('ats', ats)):
        commands = run(comp)
        out[name] = {'commands': digest(commands), 'coefficients': digest(comp.coefficients),
                     'updates': np.asarray(comp.updates).tolist()}
    out['adaptive_two_stage'].update(frozen=ats2.frozen.tolist(),
                                     frozen_reason=ats2.frozen_reason,
                                     held_steps=ats2.held_steps.tolist())
    print(json.dumps(out))


if __name__ == '__main__':
    main()
