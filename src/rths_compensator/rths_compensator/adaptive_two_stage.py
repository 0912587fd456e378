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
window (the adaptation diverges); frozen, it returns to identity, the fixed stages, with
the time constant ``fallback``. Its fit's target, the motion asked of the fixed stages, is
what the first stage realizes (its output through the model it inverts), so the fit
identifies the loop whatever theta; realized through the truncated polynomials and the
curvature's low-pass, the correction follows its fit only to about 15 Hz, so it acts only
while x_d's power lies below ``band`` (otherwise it returns to identity and holds).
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
from typing import NamedTuple

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import flags, kernel

from rths_compensator.base import Compensator, register_compensator
from rths_compensator.feedforward import PolynomialFeedforward, PolynomialState, \
    polynomial_step
from rths_compensator.two_stage import IDENTITY_SECTION, SosFilter, SosState, \
    TwoStageCompensator, sos_step
from rths_compensator.windowed_fit import (FitState, WindowedInverseFit, fit_ready,
                                           residual_channel, solve_channel, window_add)


@dataclass(frozen=True)
class AdaptationSettings:
    """The online correction's window (s), low-pass (Hz), excitation floor (m RMS), bounds
    (-, s, s^2), divergence threshold (relative RMS residual of its fit), its band (Hz) and
    the largest share of x_d's power above it, and the time constant (s) of its return to
    identity."""

    window: float = 2.0
    cutoff: float = 20.0
    min_rms: float = 1.0e-4
    gain_range: float = 0.1
    max_lead: float = 0.005
    #: s^2: at 2.5e-5 the yielding frame's perturbed plants (and the MR damper's, the
    #: two-story rig's) asked 3-4e-5 for a whole window, froze and fell back to the fixed
    #: stages (J2true 3.6-4.4 against 2.0 %); 5e-5 is 5 % of gain at 5 Hz
    max_curvature: float = 5.0e-5
    max_residual: float = 0.1
    #: the correction acts on motion whose power lies below ``band``: realized through the
    #: first stage's truncated polynomials and the curvature's low-pass, it follows its fit
    #: to about 15 Hz on the benchmark rig and is worse than none above (the paper's W20-C30
    #: were up to 4.4 times the fixed stages' true RMSE); while more than
    #: ``max_power_above`` of x_d's power over the window lies above ``band`` (and that
    #: power is above the excitation floor, ``min_rms`` squared) it returns to identity, the
    #: fixed stages, and does not refit
    band: float = 12.0
    max_power_above: float = 0.1
    #: a frozen or held-out correction returns to identity with this time constant: the
    #: fixed stages are what is known to be good, and a step back to them would jolt the
    #: command by up to max_lead times the velocity
    fallback: float = 0.25

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            positive = name in ('window', 'cutoff', 'max_residual', 'band', 'max_power_above',
                                'fallback')
            if not np.isfinite(value) or value < 0 or (positive and value == 0):
                raise ValueError(f'adaptation.{name} must be finite and '
                                 f'{"positive" if positive else ">= 0"}, got {value}')
        if self.gain_range >= 1:
            raise ValueError(f'adaptation.gain_range must be below 1, got {self.gain_range}')
        if self.max_power_above > 1:
            raise ValueError(f'adaptation.max_power_above is a share of the power, at most 1, '
                             f'got {self.max_power_above}')


def first_stage_model(coefficients: np.ndarray, dt: float) -> np.ndarray:
    """(channels, sections, 6): per channel the model the first stage inverts,
    1 / sum_k c_k s^k (``coefficients`` (order + 1, channels), lowest power first: G_m with
    its lead), as digital sections by Tustin at ``dt``; channels of a lower order padded
    with identity sections."""
    per_channel = []
    for c in np.asarray(coefficients, dtype=float).T:
        degree = int(np.flatnonzero(c)[-1])
        num, den = scipy.signal.bilinear([1.0], c[:degree + 1][::-1], fs=1.0 / dt)
        per_channel.append(scipy.signal.tf2sos(num, den))
    sections = max(len(sos) for sos in per_channel)
    return np.stack([np.vstack([sos] + [IDENTITY_SECTION] * (sections - len(sos)))
                     for sos in per_channel])


def shifted(coefficients: np.ndarray, k: int) -> np.ndarray:
    """The polynomial times s^k, truncated to the same order (rows: lowest power first)."""
    out = np.zeros_like(coefficients)
    out[k:] = coefficients[:len(coefficients) - k]
    return out


#: why a channel froze (the refit's codes)
_RESIDUAL, _AT_BOUNDS = 1, 2


class CorrectionState(NamedTuple):
    """The basis (the three polynomials of the first stage, 3 x channels, then the second
    stage on each), the low-passes of the motion asked and of the curvature's term, theta
    (channels, 3) [g, tau (s), kappa (s^2)], the motion asked of the fixed stages at the
    step (m), the fit, and per channel: steps since the safety stage clipped, steps held
    for it, the bounds (channels, 3), frozen, steps at a bound, refits, the last fit and its
    residual, ``freezes`` (channels, 5) [why (0: not frozen), residual, fit] when it froze;
    the high-pass at the band's edge, x_d's mean square and that above the band, averaged
    over about a window (channels, 2, m^2), per channel whether x_d is outside the band and
    the steps it was;
    ``hold_steps[0]``, ``thresholds`` [min_rms^2 (m^2), max_residual,
    max_power_above, the power average's and the fallback's rates per step], and the
    step's buffers: ``work`` (8, 3 channels) for the motion, the basis and the filtered
    terms, ``live`` (channels,) the channels refitted and ``clipped`` (3,) a fit within
    bounds."""

    basis: PolynomialState
    second: SosState
    asked_filter: SosState
    curvature_filter: SosState
    first_stage_model: SosState
    coefficients: np.ndarray
    asked: np.ndarray
    fit: FitState
    since_limited: np.ndarray
    held_steps: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    frozen: np.ndarray
    clipped_for: np.ndarray
    updates: np.ndarray
    fitted: np.ndarray
    residual: np.ndarray
    freezes: np.ndarray
    band_filter: SosState
    band_power: np.ndarray
    outside: np.ndarray
    outside_steps: np.ndarray
    hold_steps: np.ndarray
    thresholds: np.ndarray
    work: np.ndarray
    live: np.ndarray
    clipped: np.ndarray


def _correction_step(state: CorrectionState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                     out: np.ndarray) -> None:
    """The basis (its three polynomials, then the second stage), the motion asked, and
    u = sum_k theta_k basis_k, the curvature's term low-passed; a channel frozen, or whose
    motion is outside the band, first returns theta toward identity."""
    m, work, rates = x.shape[0], state.work, state.thresholds
    above, power = work[6, m:2 * m], state.band_power
    sos_step(state.band_filter, x, above)
    for c in range(m):
        power[c, 0] += rates[3] * (x[c] * x[c] - power[c, 0])
        power[c, 1] += rates[3] * (above[c] * above[c] - power[c, 1])
        # outside: a large share of the power above the band, and enough of it to notice
        # (the excitation floor): the noise of a structure at rest is not
        state.outside[c] = power[c, 1] > rates[2] * power[c, 0] and power[c, 1] > rates[0]
        if state.outside[c]:
            state.outside_steps[c] += 1
        if state.frozen[c] or state.outside[c]:
            theta = state.coefficients
            theta[c, 0] += rates[4] * (1.0 - theta[c, 0])
            theta[c, 1] -= rates[4] * theta[c, 1]
            theta[c, 2] -= rates[4] * theta[c, 2]
    x3, v3, a3, first, basis = work[0], work[1], work[2], work[3], work[4]
    for k in range(3):
        for c in range(m):
            x3[k * m + c], v3[k * m + c], a3[k * m + c] = x[c], v[c], a[c]
    polynomial_step(state.basis, x3, v3, a3, first)
    sos_step(state.second, first, basis)
    first_curvature, filtered_first, realized = work[5, :m], work[5, m:2 * m], work[5, 2 * m:]
    filtered_curvature, curvature = work[6, :m], work[7, :m]
    for c in range(m):
        first_curvature[c], curvature[c] = first[2 * m + c], basis[2 * m + c]
    sos_step(state.asked_filter, first_curvature, filtered_first)
    sos_step(state.curvature_filter, curvature, filtered_curvature)
    theta = state.coefficients
    for c in range(m):
        out[c] = theta[c, 0] * basis[c] + theta[c, 1] * basis[m + c] + \
            theta[c, 2] * filtered_curvature[c]
        # the first stage's output as realized (its truncated polynomials, the low-pass)
        realized[c] = theta[c, 0] * first[c] + theta[c, 1] * first[m + c] + \
            theta[c, 2] * filtered_first[c]
    # the motion asked of the fixed stages: what the first stage realizes, through the model
    # it inverts (at identity, x_d); the fit's target is then the loop's input whatever theta
    sos_step(state.first_stage_model, realized, state.asked)


def _correction_limited(state: CorrectionState, changed: np.ndarray) -> None:
    """A clipped channel holds until the clipped steps have left its window."""
    for c in range(changed.shape[0]):
        if changed[c]:
            state.since_limited[c] = 0


@kernel
def _refit_correction(state: CorrectionState) -> None:
    """theta refitted per channel that is clean of clipping, not frozen and excited,
    clipped to its bounds; a channel freezes on its residual or held at a bound for a whole
    window (why, with the residual and the fit, in ``freezes``)."""
    s = state
    xtx, xty, yty, window_steps = s.fit.xtx, s.fit.xty, s.fit.yty, s.fit.counts[1]
    min_ms, max_residual = s.thresholds[0], s.thresholds[1]
    m = s.frozen.shape[0]
    live, clipped = s.live, s.clipped
    for c in range(m):
        clean = s.since_limited[c] > s.hold_steps[0]
        if not clean and not s.frozen[c]:
            s.held_steps[c] += 1
        live[c] = clean and not s.outside[c] and not s.frozen[c] and \
            xtx[c, 0, 0] / window_steps >= min_ms
    if not live.any():
        return
    for c in range(m):
        fitted = s.fitted[c]
        solved = live[c] and solve_channel(xtx, xty, c, fitted, s.fit.work)
        if solved:
            for i in range(3):
                solved = solved and np.isfinite(fitted[i])
        if not solved:
            s.clipped_for[c] = 0
            continue
        s.residual[c] = residual_channel(xtx, xty, yty, c, fitted)
        at_bound = False
        for i in range(3):
            clipped[i] = min(max(fitted[i], s.lower[c, i]), s.upper[c, i])
            at_bound = at_bound or clipped[i] != fitted[i]
        s.clipped_for[c] = s.clipped_for[c] + 1 if at_bound else 0
        why = 0
        if s.residual[c] > max_residual:
            why = _RESIDUAL
        elif s.clipped_for[c] >= window_steps:
            why = _AT_BOUNDS
        else:
            for i in range(3):
                s.coefficients[c, i] = clipped[i]
            s.updates[c] += 1
        if why != 0:
            s.frozen[c] = True
            s.freezes[c, 0] = why
            s.freezes[c, 1] = s.residual[c]
            for i in range(3):
                s.freezes[c, 2 + i] = fitted[i]


def _correction_measurement(state: CorrectionState, position: np.ndarray,
                            force: np.ndarray) -> None:
    """The motion asked and the measured displacement into the fit; a refit once it is
    full."""
    window_add(state.fit, state.asked, position)
    for c in range(state.since_limited.shape[0]):
        state.since_limited[c] += 1
    if fit_ready(state.fit):
        _refit_correction(state)


register_compensator(CorrectionState, _correction_step, _correction_limited,
                     _correction_measurement)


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
        self._first_stage_model = SosFilter(first_stage_model(c, dt), (m,))
        if not settings.band < 0.5 / dt:
            raise ValueError(f'adaptation.band {settings.band:g} Hz must be below the loop\'s '
                             f'Nyquist frequency {0.5 / dt:g} Hz')
        self._band_filter = SosFilter(scipy.signal.butter(4, settings.band, 'highpass',
                                                          fs=1.0 / dt, output='sos'), (m,))
        self.window_steps = max(8, int(round(settings.window / dt)))
        # five time constants of the fit's 2nd-order Butterworth (damping 0.707)
        settle = 5.0 / (2 * np.pi * settings.cutoff * np.sqrt(0.5))
        self.hold_steps = self.window_steps + int(np.ceil(settle / dt))
        self._fit = WindowedInverseFit(m, dt, self.window_steps, settings.cutoff)
        s = settings
        lower = np.array([1 - s.gain_range, -s.max_lead, -s.max_curvature], dtype=float)
        upper = np.array([1 + s.gain_range, s.max_lead, s.max_curvature], dtype=float)
        self._lower, self._upper = np.tile(lower, (m, 1)), np.tile(upper, (m, 1))
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        m = self.channels
        for part in (self._basis, self._second, self._asked_filter, self._curvature_filter,
                     self._first_stage_model, self._band_filter, self._fit):
            part.reset()
        s = self.settings
        self.state = CorrectionState(
            self._basis.state, self._second.state, self._asked_filter.state,
            self._curvature_filter.state, self._first_stage_model.state,
            np.tile([1.0, 0.0, 0.0], (m, 1)), np.zeros(m),
            self._fit.state, np.full(m, self.hold_steps + 1, dtype=np.int64),
            np.zeros(m, dtype=np.int64), self._lower, self._upper, np.zeros(m, dtype=bool),
            np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64), np.zeros((m, 3)),
            np.zeros(m), np.zeros((m, 5)), self._band_filter.state, np.zeros((m, 2)),
            np.zeros(m, dtype=bool), np.zeros(m, dtype=np.int64), flags(self.hold_steps),
            np.array([float(s.min_rms) ** 2, float(s.max_residual), float(s.max_power_above),
                      self.dt / s.window, 1.0 - np.exp(-self.dt / s.fallback)]),
            np.zeros((8, 3 * m)), np.zeros(m, dtype=bool), np.zeros(3))

    @property
    def coefficients(self) -> np.ndarray:
        """theta in force, (channels, 3): g, tau (s), kappa (s^2)."""
        return self.state.coefficients

    @property
    def frozen(self) -> np.ndarray:
        """Per channel: the adaptation froze (its correction returns to identity)."""
        return self.state.frozen

    @property
    def updates(self) -> np.ndarray:
        """Per channel: steps at which theta was refitted."""
        return self.state.updates

    @property
    def held_steps(self) -> np.ndarray:
        """Per channel: steps held because the safety stage clipped."""
        return self.state.held_steps

    @property
    def outside_steps(self) -> np.ndarray:
        """Per channel: steps at which x_d had more than ``max_power_above`` of its power
        above ``band`` (the correction returned to identity and held)."""
        return self.state.outside_steps

    @property
    def frozen_reason(self) -> list[str]:
        """Per channel: why it froze ('' where it did not)."""
        return [self._freeze_reason(int(why), residual, fitted) if why else ''
                for why, residual, *fitted in self.state.freezes]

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
                        f'{name}.adaptive_held_steps': int(self.held_steps[i]),
                        f'{name}.adaptive_outside_band_steps': int(self.outside_steps[i])})
            if self.frozen[i]:
                out[f'{name}.adaptive_frozen'] = self.frozen_reason[i]
        return out
