"""Adaptive two-stage compensation: the paper's two stages (Zhou et al.), then an online
correction of what they leave, refitted every step from the measured response.

    x^_d = g x_d + tau v_d + kappa a_d          the correction, theta = [g, tau, kappa]
    u    = G_e^-1 G_m^-1 x^_d                   the two fixed stages, as identified

The fixed stages carry the plant; the correction only the error of its identification and
what differs in the specimen under test (a perturbed plant, a stiffer specimen): a gain, a
delay and a curvature about identity, theta = [1, 0, 0] at the start. It is realized with no
derivative beyond the first stage's own: G_m^-1(s) (g + tau s + kappa s^2), truncated to
G_m's order, is g P0 + tau P1 + kappa P2 with P_k = s^k G_m^-1 truncated, three polynomials
of the same order; each drives the second stage, and u = sum_k theta_k G_e^-1 P_k x_d, the
curvature's term low-passed at ``cutoff`` (its jerk is the noisiest signal of the three).

theta is the inverse of the loop the fixed stages leave, L = X_m / X^_d: the windowed least
squares fit of x^_d ~ theta0 x_m + theta1 x_m' + theta2 x_m'' (the estimator of the adaptive
time series compensator, Chae et al. 2013, :mod:`rths_compensator.windowed_fit`). It holds
its value until the window is full and the RMS of x_m over it exceeds ``min_rms`` (below
that the fit would be noise); it is clipped to 1 +- ``gain_range``, +-``max_lead`` s and
+-``max_curvature`` s^2; and it freezes, per actuator and reported on diagnostics, when the
fit's relative residual exceeds ``max_residual`` or a coefficient stays clipped for a whole
window (the adaptation diverges; the fixed stages and the last good correction run on).
While the safety stage clips a channel's command (:meth:`limited`), the response answers
a command the correction did not ask for: that channel holds until the clipped steps have
left its window and the low-pass has settled (on the benchmark's Kobe record, the stroke
limit's 0.06-0.15 s of clipping had driven every run's curvature to its bound and frozen the
correction at a gain of 1.03-1.06 for the rest of the run).

What is new against ATS: ATS fits the whole inverse plant with three terms, which cannot
hold a third-order plant's phase and amplitude across a band and must adapt from a guessed
start; here the identified stages hold the plant across the band and the online fit only
corrects a small residual about identity, so it starts right, moves little and is bounded
tightly.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import kernel, kernel_array
from rths_msgs_py.signals import InterfaceMotion, Measurement

from rths_compensator.base import Compensator
from rths_compensator.feedforward import _POLYNOMIAL_STEP, PolynomialFeedforward
from rths_compensator.two_stage import _SOS_STEP, SosFilter, TwoStageCompensator
from rths_compensator.windowed_fit import (_RESIDUAL_CHANNEL, _SOLVE_CHANNEL,
                                           WindowedInverseFit)


@dataclass(frozen=True)
class AdaptationSettings:
    """The online correction's window (s), low-pass (Hz), excitation floor (m RMS), bounds
    (-, s, s^2) and divergence threshold (relative RMS residual of its fit)."""

    window: float = 2.0
    cutoff: float = 20.0
    min_rms: float = 1.0e-4
    gain_range: float = 0.1
    max_lead: float = 0.005
    max_curvature: float = 2.5e-5
    max_residual: float = 0.1

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            positive = name in ('window', 'cutoff', 'max_residual')
            if not np.isfinite(value) or value < 0 or (positive and value == 0):
                raise ValueError(f'adaptation.{name} must be finite and '
                                 f'{"positive" if positive else ">= 0"}, got {value}')
        if self.gain_range >= 1:
            raise ValueError(f'adaptation.gain_range must be below 1, got {self.gain_range}')


def shifted(coefficients: np.ndarray, k: int) -> np.ndarray:
    """The polynomial times s^k, truncated to the same order (rows: lowest power first)."""
    out = np.zeros_like(coefficients)
    out[k:] = coefficients[:len(coefficients) - k]
    return out


#: why a channel froze (the refit kernel's codes)
_RESIDUAL, _AT_BOUNDS = 1, 2


def _refit_correction(xtx: np.ndarray, xty: np.ndarray, yty: np.ndarray, window_steps: int,
                      min_ms: float, since_limited: np.ndarray, hold_steps: int,
                      lower: np.ndarray, upper: np.ndarray, max_residual: float,
                      frozen: np.ndarray, held_steps: np.ndarray, clipped_for: np.ndarray,
                      coefficients: np.ndarray, updates: np.ndarray, fitted: np.ndarray,
                      residual: np.ndarray, froze: np.ndarray) -> None:
    """AdaptiveTwoStageCompensator._refit's numpy code, channel by channel; ``froze`` is
    set to _RESIDUAL or _AT_BOUNDS where a channel froze (the caller words why), else 0."""
    m = frozen.shape[0]
    live = np.zeros(m, dtype=np.bool_)
    for c in range(m):
        froze[c] = 0
        clean = since_limited[c] > hold_steps
        if not clean and not frozen[c]:
            held_steps[c] += 1
        live[c] = clean and not frozen[c] and xtx[c, 0, 0] / window_steps >= min_ms
    if not live.any():
        return
    for c in range(m):
        solved = live[c] and _SOLVE_CHANNEL(xtx, xty, c, fitted[c])
        if solved:
            for i in range(3):
                solved = solved and np.isfinite(fitted[c, i])
        if not solved:
            clipped_for[c] = 0
            continue
        residual[c] = _RESIDUAL_CHANNEL(xtx, xty, yty, c, fitted[c])
        clipped = np.empty(3)
        at_bound = False
        for i in range(3):
            clipped[i] = min(max(fitted[c, i], lower[c, i]), upper[c, i])
            at_bound = at_bound or clipped[i] != fitted[c, i]
        clipped_for[c] = clipped_for[c] + 1 if at_bound else 0
        if residual[c] > max_residual:
            frozen[c], froze[c] = True, _RESIDUAL
        elif clipped_for[c] >= window_steps:
            frozen[c], froze[c] = True, _AT_BOUNDS
        else:
            coefficients[c] = clipped
            updates[c] += 1


_REFIT = kernel(_refit_correction) if _SOLVE_CHANNEL is not None else None


def _correction_step(w_x: np.ndarray, w_v: np.ndarray, w_a: np.ndarray, acc: np.ndarray,
                     latest: np.ndarray, shift: bool, second: np.ndarray,
                     second_state: np.ndarray, asked_filter: np.ndarray,
                     asked_state: np.ndarray, curvature_filter: np.ndarray,
                     curvature_state: np.ndarray, theta: np.ndarray, x: np.ndarray,
                     v: np.ndarray, a: np.ndarray, asked: np.ndarray, out: np.ndarray) -> None:
    """AdaptiveTwoStageCompensator.step in one call, in its numpy code's order: the basis
    (the three polynomials of the first stage, then the second stage), the motion asked and
    the command; ``latest`` keeps the basis' newest acceleration for its next step (shifted
    into its history then, if ``shift``)."""
    m = x.shape[0]
    x3, v3, a3 = np.empty(3 * m), np.empty(3 * m), np.empty(3 * m)
    for k in range(3):
        for c in range(m):
            x3[k * m + c], v3[k * m + c], a3[k * m + c] = x[c], v[c], a[c]
    first, basis = np.empty(3 * m), np.empty(3 * m)
    _POLYNOMIAL_STEP(w_x, w_v, w_a, acc, latest, shift, x3, v3, a3, first)
    latest[:] = a3
    _SOS_STEP(second, second_state, first, basis)
    filtered_a, filtered_curvature, curvature = np.empty(m), np.empty(m), np.empty(m)
    _SOS_STEP(asked_filter, asked_state, a, filtered_a)
    curvature[:] = basis[2 * m:]
    _SOS_STEP(curvature_filter, curvature_state, curvature, filtered_curvature)
    for c in range(m):
        asked[c] = theta[c, 0] * x[c] + theta[c, 1] * v[c] + theta[c, 2] * filtered_a[c]
        out[c] = theta[c, 0] * basis[c] + theta[c, 1] * basis[m + c] + \
            theta[c, 2] * filtered_curvature[c]


_CORRECTION_STEP = kernel(_correction_step) \
    if _POLYNOMIAL_STEP is not None and _SOS_STEP is not None else None


class AdaptiveTwoStageCompensator(Compensator):
    """A :class:`TwoStageCompensator` (one channel per actuator or batch row) with the
    correction above; every channel adapts, holds and freezes on its own."""

    uses_measurement = True

    def __init__(self, two_stage: TwoStageCompensator, settings: AdaptationSettings,
                 dt: float) -> None:
        self.settings, self.dt = settings, dt
        c = two_stage.feedforward.coefficients  # (order + 1, channels)
        self.channels = m = c.shape[1]
        self._basis = PolynomialFeedforward(np.concatenate([c, shifted(c, 1), shifted(c, 2)],
                                                           axis=1), dt)
        self._second = SosFilter(np.concatenate([two_stage.second_stage.sos] * 3), (3 * m,))
        # kappa's basis holds the first stage's jerk times its a1 / b0: the backward
        # difference of a force-noisy a_d, which at kappa's bound alone moved the command by
        # 0.2 m/s (the velocity limit is 0.3); its band is the structure's, so low-pass it
        # (and a_d by the same filter in the motion asked: the fit's target is what the
        # command realizes, or the filter's phase above the cutoff biases the fit)
        lowpass = scipy.signal.butter(2, settings.cutoff, fs=1.0 / dt, output='sos')
        self._curvature_filter = SosFilter(lowpass, (m,))
        self._asked_filter = SosFilter(lowpass, (m,))
        self.window_steps = max(8, int(round(settings.window / dt)))
        # five time constants of the fit's 2nd-order Butterworth (damping 0.707)
        settle = 5.0 / (2 * np.pi * settings.cutoff * np.sqrt(0.5))
        self.hold_steps = self.window_steps + int(np.ceil(settle / dt))
        self._fit = WindowedInverseFit(m, dt, self.window_steps, settings.cutoff)
        s = settings
        lower = np.array([1 - s.gain_range, -s.max_lead, -s.max_curvature], dtype=float)
        upper = np.array([1 + s.gain_range, s.max_lead, s.max_curvature], dtype=float)
        self._lower, self._upper = np.tile(lower, (m, 1)), np.tile(upper, (m, 1))
        self._fitted, self._residual = np.zeros((m, 3)), np.zeros(m)
        self._froze = np.zeros(m, dtype=np.int64)
        self.reset()
        if _REFIT is not None:  # compiled now, not in a loop's first step
            self._refit()
            self.reset()
        if _CORRECTION_STEP is not None:
            zeros = np.zeros(m)
            self.step(InterfaceMotion(0, zeros, zeros, zeros))
            self.reset()

    def reset(self) -> None:
        m = self.channels
        self._basis.reset()
        self._second.reset()
        self._curvature_filter.reset()
        self._asked_filter.reset()
        self._fit.reset()
        self.coefficients = np.tile([1.0, 0.0, 0.0], (m, 1))  # (m, 3): g, tau, kappa
        self._asked = np.zeros(m)
        self._clipped_for = np.zeros(m, dtype=int)
        self._since_limited = np.full(m, self.hold_steps + 1)
        self.held_steps = np.zeros(m, dtype=int)  # steps held because the safety stage clipped
        self.frozen = np.zeros(m, dtype=bool)
        self.frozen_reason = [''] * m
        self.updates = np.zeros(m, dtype=int)
        # the kernel's: the basis' newest acceleration, and whether it has one
        self._basis_latest, self._basis_shift = np.zeros(3 * m), False

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        if _CORRECTION_STEP is not None:
            out, self._asked = np.empty(self.channels), np.empty(self.channels)
            _CORRECTION_STEP(*self._basis.kernel_state, self._basis_latest, self._basis_shift,
                             *self._second.kernel_state, *self._asked_filter.kernel_state,
                             *self._curvature_filter.kernel_state, self.coefficients,
                             kernel_array(desired.position), kernel_array(desired.velocity),
                             kernel_array(desired.acceleration), self._asked, out)
            self._basis_shift = True
            return out
        x, v, a = desired.position, desired.velocity, desired.acceleration
        basis = self._second.step(self._basis.step(InterfaceMotion(
            desired.step, np.concatenate((x, x, x)), np.concatenate((v, v, v)),
            np.concatenate((a, a, a))))).reshape(3, -1)
        th = self.coefficients
        self._asked = th[:, 0] * x + th[:, 1] * v + th[:, 2] * self._asked_filter.step(a)
        return th[:, 0] * basis[0] + th[:, 1] * basis[1] + \
            th[:, 2] * self._curvature_filter.step(basis[2])

    def prepare_next(self) -> None:
        if _CORRECTION_STEP is None:  # the kernel prepares in its step
            self._basis.prepare_next()

    def limited(self, changed: np.ndarray) -> None:
        self._since_limited[changed] = 0

    def observe(self, measured: Measurement) -> None:
        self._fit.add(self._asked, measured.position)
        self._since_limited += 1
        if self._fit.ready:
            self._refit()

    def _refit(self) -> None:
        if _REFIT is not None:
            s, fit = self.settings, self._fit
            _REFIT(fit._xtx, fit._xty, fit._yty, fit.window_steps, float(s.min_rms) ** 2,
                   self._since_limited, self.hold_steps, self._lower, self._upper,
                   float(s.max_residual), self.frozen, self.held_steps, self._clipped_for,
                   self.coefficients, self.updates, self._fitted, self._residual,
                   self._froze)
            for i in np.flatnonzero(self._froze):
                self.frozen_reason[i] = self._freeze_reason(
                    self._froze[i], self._residual[i], self._fitted[i])
            return
        clean = self._since_limited > self.hold_steps
        self.held_steps += ~clean & ~self.frozen
        live = clean & ~self.frozen & \
            (self._fit.output_mean_square() >= self.settings.min_rms ** 2)
        if not live.any():
            return
        fitted = self._fit.solve()
        solved = np.isfinite(fitted).all(axis=1)
        live &= solved
        residual = self._fit.residual_ratio(np.where(solved[:, None], fitted, 0.0))
        clipped = np.clip(fitted, self._lower, self._upper)
        at_bound = (clipped != fitted).any(axis=1)
        self._clipped_for = np.where(live & at_bound, self._clipped_for + 1, 0)
        for i in np.flatnonzero(live & (residual > self.settings.max_residual)):
            self.frozen[i] = True
            self.frozen_reason[i] = self._freeze_reason(_RESIDUAL, residual[i], fitted[i])
        for i in np.flatnonzero(live & ~self.frozen & (self._clipped_for >= self.window_steps)):
            self.frozen[i] = True
            self.frozen_reason[i] = self._freeze_reason(_AT_BOUNDS, residual[i], fitted[i])
        live &= ~self.frozen
        self.coefficients = np.where(live[:, None], clipped, self.coefficients)
        self.updates += live

    def _freeze_reason(self, why: int, residual: float, fitted: np.ndarray) -> str:
        if why == _RESIDUAL:
            return f'fit residual {residual:.3g} above max_residual {self.settings.max_residual:g}'
        return (f'held at its bounds for {self.settings.window:g} s: '
                f'{[round(float(v), 6) for v in fitted]}')

    def diagnostics(self, names: Sequence[str]) -> dict[str, object]:
        out: dict[str, object] = {}
        for i, name in enumerate(names):
            g, tau, kappa = (float(v) for v in self.coefficients[i])
            out.update({f'{name}.adaptive_gain': g, f'{name}.adaptive_lead_s': tau,
                        f'{name}.adaptive_curvature_s2': kappa,
                        f'{name}.adaptive_updates': int(self.updates[i]),
                        f'{name}.adaptive_held_steps': int(self.held_steps[i])})
            if self.frozen[i]:
                out[f'{name}.adaptive_frozen'] = self.frozen_reason[i]
        return out
