"""Feedback on the measured displacement, added to a feedforward: the model-based
feedforward-feedback (FF-FB) loop of Phillips and Spencer (2013, J. Struct. Eng. 139(7)), with
LQG or, as in the paper's section 5, LQI feedback (method.md, "Feedforward-feedback").

    u = u_ff + u_fb

u_ff is any feedforward's command (``feedforward``, ``two_stage``, ``adaptive_two_stage``);
u_fb regulates the tracking error the feedforward leaves. The design model is the identified
G_m(s) = b0 / (s^n + ... + a0) discretized with a zero-order hold at the loop rate, in the
loop's own timing: command k is held over [t_{k-1}, t_k) and measurement k samples t_k, so
the feedback part of command k + 1 is computed from measurement k, one step after it was
sampled (and the lock-step node waits for it, as for an adaptive compensator):

    x[k+1] = A x[k] + B u_fb[k+1],   e[k] = x_d[k] - x_m[k] = -C x[k] + noise,

x the deviation of the plant's state from the one the feedforward asks for. A Kalman filter
(current estimator: x^[k] = x-[k] + M (x_m[k] - x_d[k] - C x-[k])) estimates it; the LQR gain
K minimizes sum(q_e e^2 + u_fb^2) (LQG), and LQI adds the integral of the tracking error,
q[k+1] = q[k] + dt e[k], weighted q_i q^2 (a static gain error goes to zero):

    u_fb[k+1] = -K x^[k] - K_q q[k].

While the safety stage clips a channel's command (:meth:`Compensator.limited`), the error
its measurement shows answers a command the loop did not ask for: the integral does not
take it (anti-windup by conditional integration). A measurement that arrives after the next
command (real time, late) is not used: the estimate advances on the model alone
(``late`` on diagnostics counts them). An adaptive feedforward inside the loop learns from
the measurement less the model's response to the feedback commands (a state driven by
u_fb alone), so that the loop it fits is the feedforward's, not the feedback's.

Gains come from :func:`scipy.linalg.solve_discrete_are` on the identified model when the
compensator is built (a parameter file is loaded); :func:`design_feedback` refuses a design
whose nominal loop is unstable or whose gain or phase margin is below the settings' floor,
with the figures.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.signal
from rths_msgs_py.compiled import flags, kernel, kernel_array
from rths_msgs_py.signals import InterfaceMotion, Measurement

from rths_compensator.base import (Compensator, compensate, on_limited, on_measurement,
                                   register_compensator)
from rths_compensator.feedforward import AllPoleModel

#: the feedback loops there are, and ``none``
KINDS = ('none', 'lqg', 'lqi')


class FeedbackDesignError(ValueError):
    """A feedback design that the nominal loop refuses (unstable, margins below the floor);
    the message gives the figures."""


@dataclass(frozen=True)
class FeedbackSettings:
    """The LQG/LQI weights and noise model. ``error_weight`` (-): q_e, the weight of the
    squared tracking error (m^2) against the squared feedback command (m^2);
    ``integral_weight`` (s^-2): q_i, of the squared integral of the error ((m s)^2), LQI
    only; ``process_noise`` (m RMS per step): the disturbance at the plant's input the Kalman
    filter expects (what the feedforward misses, in command units); ``sensor_noise`` (m
    RMS): the displacement sensor's noise; ``min_gain_margin`` (dB) and ``min_phase_margin``
    (deg): the nominal loop's floors."""

    kind: str = 'lqg'
    #: tuned with ``rths compare`` on the rigs (El Centro and Kobe, 20 perturbed plants): at
    #: q_e 30, q_i 1e5 and 3e-5 m the LQI loop crosses over at 10 Hz with 12 dB and 68 deg
    #: on the benchmark and two-story rigs (9.1 dB on the MR damper's, the least), |S| 0.10
    #: at 1 Hz and 0.30 at 3 Hz; at 5e-5 m (7.8 dB there) the MR damper frame's Kobe runs
    #: were worse than the two stages alone (J2true 5.1 against 4.0 %: the damper post-yield
    #: is far from the G_m identified pre-yield), at q_i 3e4 the two-story frame's worst J4
    #: rose from 3.6 to 5.5 %
    error_weight: float = 30.0
    integral_weight: float = 1.0e5
    process_noise: float = 3.0e-5
    #: m: where a parameter file gives none (rths identify writes the one it reads off its
    #: recording, identification.feedback_settings_of); the benchmark's sensor's
    sensor_noise: float = 1.6e-5
    min_gain_margin: float = 6.0
    min_phase_margin: float = 30.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS[1:]:
            raise ValueError(f'feedback.kind must be one of {list(KINDS[1:])}, got '
                             f'{self.kind!r}')
        for f in fields(self):
            if f.name == 'kind':
                continue
            value = getattr(self, f.name)
            positive = f.name in ('error_weight', 'process_noise', 'sensor_noise')
            if not np.isfinite(value) or value < 0 or (positive and value == 0):
                raise ValueError(f'feedback.{f.name} must be finite and '
                                 f'{"above 0" if positive else ">= 0"}, got {value}')
        if self.kind == 'lqi' and self.integral_weight == 0:
            raise ValueError('feedback.integral_weight must be above 0 for lqi (the integral '
                             'is what lqi adds to lqg)')


def discrete_plant(model: AllPoleModel, dt: float) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """(A, B, C) of G_m by zero-order hold at ``dt`` s: x[k+1] = A x[k] + B u, y = C x (no
    feedthrough: G_m is strictly proper). The controllable canonical form, balanced
    (its states differ by powers of the bandwidth, 1e2-1e3 rad/s, which leaves the Riccati
    and Lyapunov equations ill-conditioned)."""
    a, b, c, _ = scipy.signal.tf2ss([model.b0], model.denominator)
    _, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    a, b, c = a * scale[None, :] / scale[:, None], b / scale[:, None], c * scale[None, :]
    ad, bd, cd, _, _ = scipy.signal.cont2discrete((a, b, c, np.zeros((1, 1))), dt,
                                                  method='zoh')
    return ad, bd[:, 0], cd[0]


@dataclass(frozen=True)
class FeedbackDesign:
    """One actuator's controller on its identified model: the plant (A, B, C), the Kalman
    gain M, the state gain K and the integral's K_q (0 for LQG), at ``dt`` s; and what the
    nominal loop is (:func:`loop_figures`)."""

    kind: str
    dt: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    M: np.ndarray
    K: np.ndarray
    Kq: float
    figures: dict

    def controller(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Ac, Bc, Cc, Dc): the controller from the deviation x_m - x_d to u_fb, its state
        [x-, q] (the prediction, the integral), with feedthrough (u_fb of the next command
        reads the newest measurement)."""
        n = len(self.B)
        filtered = np.eye(n) - np.outer(self.M, self.C)           # I - M C
        closed = self.A - np.outer(self.B, self.K)                 # A - B K
        ac = np.zeros((n + 1, n + 1))
        ac[:n, :n] = closed @ filtered
        ac[:n, n] = -self.B * self.Kq
        ac[n, n] = 1.0
        bc = np.concatenate([closed @ self.M, [-self.dt]])
        cc = np.concatenate([-self.K @ filtered, [-self.Kq]])
        dc = -float(self.K @ self.M)
        if self.kind == 'lqg':   # no integral: drop its state
            return ac[:n, :n], bc[:n], cc[:n], dc
        return ac, bc, cc, dc

    def closed_loop(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(A_cl, B_n, C_u, D_u): the nominal loop (plant and controller) from sensor noise
        (m, added to the measurement) to u_fb."""
        ac, bc, cc, dc = self.controller()
        n, m = len(self.B), len(bc)
        a_cl = np.zeros((n + m, n + m))
        a_cl[:n, :n] = self.A + dc * np.outer(self.B, self.C)
        a_cl[:n, n:] = np.outer(self.B, cc)
        a_cl[n:, :n] = np.outer(bc, self.C)
        a_cl[n:, n:] = ac
        b_n = np.concatenate([self.B * dc, bc])
        c_u = np.concatenate([dc * self.C, cc])
        return a_cl, b_n, c_u, dc

    def loop_gain(self, frequencies: np.ndarray) -> np.ndarray:
        """L(e^{j w dt}) = -K(z) P(z) at ``frequencies`` (Hz): the loop broken at the plant's
        input, negative feedback convention (the sensitivity is 1 / (1 + L))."""
        z = np.exp(2j * np.pi * np.asarray(frequencies, dtype=float) * self.dt)
        ac, bc, cc, dc = self.controller()

        def response(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            """(zI - a)^-1 b at every z, (frequencies, states)."""
            return np.linalg.solve(z[:, None, None] * np.eye(len(b)) - a,
                                   np.broadcast_to(b, (len(z), len(b)))[..., None])[..., 0]
        return -(response(ac, bc) @ cc + dc) * (response(self.A, self.B) @ self.C)


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """K = (r + B'SB)^-1 B'SA, S the discrete Riccati equation's solution."""
    s = scipy.linalg.solve_discrete_are(a, b[:, None], q, np.array([[r]]))
    return (b @ s @ a) / (r + b @ s @ b)


def kalman_gain(a: np.ndarray, b: np.ndarray, c: np.ndarray, w: float,
                 v: float) -> np.ndarray:
    """The current estimator's M = P C' / (C P C' + v), P the a priori covariance of the
    filter for process noise of variance ``w`` at the input and measurement noise ``v``."""
    p = scipy.linalg.solve_discrete_are(a.T, c[:, None], w * np.outer(b, b), np.array([[v]]))
    return (p @ c) / (c @ p @ c + v)


#: Hz: the loop's figures are read on this many log-spaced frequencies up to Nyquist
FIGURE_POINTS = 2000
#: Hz: the lowest of them
FIGURE_LOW = 0.01


def loop_figures(design: FeedbackDesign, sensor_noise: float) -> dict:
    """The nominal loop: ``stable`` (its poles inside the unit circle), ``spectral_radius``,
    ``gain_margin_db`` (the smallest, up or down, at a -180 deg crossing of L; inf for
    none), ``phase_crossover_hz``, ``phase_margin_deg`` (the smallest at |L| = 1; inf for
    none), ``crossover_hz``, ``peak_sensitivity`` (max |S|), ``command_noise_rms`` (m: the
    sensor noise the loop puts into the command, its H2 norm times ``sensor_noise``)."""
    a_cl, b_n, c_u, d_u = design.closed_loop()
    radius = float(np.max(np.abs(np.linalg.eigvals(a_cl))))
    frequencies = np.geomspace(FIGURE_LOW, 0.5 / design.dt, FIGURE_POINTS)
    loop = design.loop_gain(frequencies)
    phase = np.unwrap(np.angle(loop))
    magnitude = np.abs(loop)
    gain_margin, phase_crossover = np.inf, None
    turns = (phase + np.pi) / (2 * np.pi)      # a crossing of -180 deg (mod 360)
    for i in np.flatnonzero(np.diff(np.floor(turns)) != 0):
        t = (np.ceil(min(turns[i], turns[i + 1])) - turns[i]) / (turns[i + 1] - turns[i])
        m = magnitude[i] * (magnitude[i + 1] / magnitude[i]) ** t
        margin = -20 * np.log10(m)
        if abs(margin) < abs(gain_margin):
            gain_margin = margin
            phase_crossover = float(frequencies[i] * (frequencies[i + 1] / frequencies[i]) ** t)
    phase_margin, crossover = np.inf, None
    above = magnitude >= 1.0
    for i in np.flatnonzero(above[:-1] != above[1:]):
        t = np.log(magnitude[i]) / (np.log(magnitude[i]) - np.log(magnitude[i + 1]))
        p = phase[i] + t * (phase[i + 1] - phase[i])
        margin = np.degrees((p + np.pi) % (2 * np.pi) - np.pi) + 180.0
        margin = margin - 360.0 if margin > 180.0 else margin
        if abs(margin) < abs(phase_margin):
            phase_margin = float(margin)
            crossover = float(frequencies[i] * (frequencies[i + 1] / frequencies[i]) ** t)
    noise_rms = np.nan
    if radius < 1.0:
        gramian = scipy.linalg.solve_discrete_lyapunov(a_cl, np.outer(b_n, b_n), 'bilinear')
        noise_rms = float(sensor_noise * np.sqrt(c_u @ gramian @ c_u + d_u ** 2))
    return {'stable': bool(radius < 1.0), 'spectral_radius': radius,
            'gain_margin_db': float(gain_margin), 'phase_crossover_hz': phase_crossover,
            'phase_margin_deg': float(phase_margin), 'crossover_hz': crossover,
            'peak_sensitivity': float(np.max(np.abs(1.0 / (1.0 + loop)))),
            'command_noise_rms': noise_rms}


def design_feedback(model: AllPoleModel, settings: FeedbackSettings, dt: float,
                    name: str = 'actuator') -> FeedbackDesign:
    """The LQG or LQI controller of ``settings`` on ``model`` at ``dt`` s, its nominal loop
    checked: unstable, or a gain or phase margin below the floor, raises
    :class:`FeedbackDesignError` naming ``name`` and the figures."""
    a, b, c = discrete_plant(model, dt)
    n = len(b)
    m_gain = kalman_gain(a, b, c, settings.process_noise ** 2, settings.sensor_noise ** 2)
    if settings.kind == 'lqi':
        aa = np.zeros((n + 1, n + 1))
        aa[:n, :n], aa[n, :n], aa[n, n] = a, -dt * c, 1.0
        q = np.zeros((n + 1, n + 1))
        q[:n, :n] = settings.error_weight * np.outer(c, c)
        q[n, n] = settings.integral_weight
        gain = lqr_gain(aa, np.concatenate([b, [0.0]]), q, 1.0)
        k, kq = gain[:n], float(gain[n])
    else:
        k, kq = lqr_gain(a, b, settings.error_weight * np.outer(c, c), 1.0), 0.0
    design = FeedbackDesign(settings.kind, dt, a, b, c, m_gain, k, kq, {})
    design.figures.update(loop_figures(design, settings.sensor_noise))
    check_design(design, settings, name)
    return design


def check_design(design: FeedbackDesign, settings: FeedbackSettings,
                 name: str = 'actuator') -> None:
    """Raise :class:`FeedbackDesignError`, naming ``name`` and the figures, where the
    design's nominal loop (``design.figures``) is unstable or a margin is below the floor."""
    figures = design.figures
    problems = []
    if not figures['stable']:
        problems.append(f'the nominal loop is unstable (spectral radius '
                        f'{figures["spectral_radius"]:.4f})')
    if abs(figures['gain_margin_db']) < settings.min_gain_margin:
        problems.append(f'gain margin {figures["gain_margin_db"]:.2f} dB at '
                        f'{figures["phase_crossover_hz"]:.1f} Hz is below '
                        f'feedback.min_gain_margin {settings.min_gain_margin:g} dB')
    if abs(figures['phase_margin_deg']) < settings.min_phase_margin:
        problems.append(f'phase margin {figures["phase_margin_deg"]:.1f} deg at '
                        f'{figures["crossover_hz"]:.1f} Hz is below '
                        f'feedback.min_phase_margin {settings.min_phase_margin:g} deg')
    if problems:
        raise FeedbackDesignError(f'feedback ({design.kind}) on {name}: '
                                  + '; '.join(problems) + ': lower feedback.error_weight '
                                  '(and feedback.integral_weight) or raise '
                                  'feedback.sensor_noise')

class FeedbackState(NamedTuple):
    """The feedforward's state, and per channel (padded to the highest order N): the plant
    A (channels, N, N), B, C, the Kalman gain M, the state gain K (channels, N), K_q; the
    estimate x^ and the prediction x- (channels, N), the model's state driven by the
    feedback commands alone and a buffer (channels, N), the integral q (m s), the newest error e (m), the
    last feedback command (m), the desired displacement of the step last commanded (m), the
    measurement less the feedback's response (m, a buffer); flags per channel: measured
    since the last command, its command clipped,
    measurements that came late; ``dt[0]`` (s)."""

    feedforward: NamedTuple
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    M: np.ndarray
    K: np.ndarray
    Kq: np.ndarray
    estimate: np.ndarray
    prediction: np.ndarray
    response: np.ndarray
    scratch: np.ndarray
    integral: np.ndarray
    error: np.ndarray
    command: np.ndarray
    desired: np.ndarray
    feedforward_share: np.ndarray
    measured: np.ndarray
    clipped: np.ndarray
    late: np.ndarray
    commanded: np.ndarray
    dt: np.ndarray


@kernel
def model_step(A: np.ndarray, B: np.ndarray, x: np.ndarray, c: int, u: float,
               out: np.ndarray) -> None:
    """Channel ``c`` of the design model one step on: out[c] = A[c] x[c] + B[c] u."""
    n = B.shape[1]
    for i in range(n):
        s = B[c, i] * u
        for j in range(n):
            s += A[c, i, j] * x[c, j]
        out[c, i] = s


def _feedback_step(state: FeedbackState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                   out: np.ndarray) -> None:
    """u = u_ff + u_fb, u_fb = -K x^ - K_q q; then q takes the newest error and the
    estimate is predicted to the next measurement."""
    compensate(state.feedforward, x, v, a, out)
    state.commanded[0] += 1
    A, B, K, xhat, xbar = state.A, state.B, state.K, state.estimate, state.prediction
    n = B.shape[1]
    for c in range(out.shape[0]):
        if state.measured[c] == 0:   # no measurement since the last command: the model's
            for i in range(n):
                xhat[c, i] = xbar[c, i]
            state.error[c] = 0.0
        u = -state.Kq[c] * state.integral[c]
        for i in range(n):
            u -= K[c, i] * xhat[c, i]
        state.integral[c] += state.dt[0] * state.error[c]
        model_step(A, B, xhat, c, u, xbar)
        # the feedback's own response, through a buffer row (its new state reads its old)
        model_step(A, B, state.response, c, u, state.scratch)
        for i in range(n):
            state.response[c, i] = state.scratch[c, i]
        state.command[c] = u
        state.desired[c] = x[c]
        state.measured[c] = 0
        out[c] += u


def _feedback_limited(state: FeedbackState, changed: np.ndarray) -> None:
    """A clipped command's error is not integrated (anti-windup)."""
    on_limited(state.feedforward, changed)
    for c in range(changed.shape[0]):
        if changed[c]:
            state.clipped[c] = 1


def _feedback_measurement(state: FeedbackState, position: np.ndarray,
                          force: np.ndarray) -> None:
    """The current estimator's correction by the deviation x_m - x_d of the step; the
    feedforward (an adaptive one learns from it) measures x_m less the model's response to
    the feedback commands: the loop it fits is its own, not the feedback's."""
    C, M, xhat, xbar = state.C, state.M, state.estimate, state.prediction
    n = C.shape[1]
    share, z = state.feedforward_share, state.response
    for c in range(position.shape[0]):
        own = position[c]
        for i in range(n):
            own -= C[c, i] * z[c, i]
        share[c] = own
    on_measurement(state.feedforward, share, force)
    for c in range(position.shape[0]):
        deviation = position[c] - state.desired[c]
        innovation = deviation
        for i in range(n):
            innovation -= C[c, i] * xbar[c, i]
        for i in range(n):
            xhat[c, i] = xbar[c, i] + M[c, i] * innovation
        state.error[c] = 0.0 if state.clipped[c] else -deviation
        state.clipped[c] = 0
        state.measured[c] = 1


register_compensator(FeedbackState, _feedback_step, _feedback_limited, _feedback_measurement)


class FeedbackLoop(Compensator):
    """A feedforward with an LQG or LQI loop on each channel's measured displacement (see the
    module docstring): ``designs`` one per channel, from :func:`design_feedback`."""

    uses_measurement = True

    def __init__(self, feedforward: Compensator, designs: Sequence[FeedbackDesign]) -> None:
        if len(designs) != feedforward.channels:
            raise ValueError(f'feedback needs one design per channel: {feedforward.channels} '
                             f'channels, {len(designs)} designs')
        self.feedforward = feedforward
        self.designs = list(designs)
        self.channels = feedforward.channels
        n = max(len(d.B) for d in designs)

        def padded(values: np.ndarray) -> np.ndarray:
            out = np.zeros((n,) * np.ndim(values))
            out[tuple(slice(0, s) for s in np.shape(values))] = values
            return out
        self._plant = [kernel_array([padded(getattr(d, key)) for d in designs])
                       for key in ('A', 'B', 'C', 'M', 'K')]
        self._kq = kernel_array([d.Kq for d in designs])
        self._dt = kernel_array([designs[0].dt])
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        self.feedforward.reset()
        m, n = self.channels, self._plant[1].shape[1]
        self.state = FeedbackState(self.feedforward.state, *self._plant, self._kq,
                                   np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n)),
                                   np.zeros((m, n)), np.zeros(m), np.zeros(m), np.zeros(m),
                                   np.zeros(m), np.zeros(m), flags(*[1] * m),
                                   flags(*[0] * m), flags(*[0] * m), flags(-1), self._dt)

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        self.state.commanded[0] = desired.step - 1   # the kernel counts it to desired.step
        return super().step(desired)

    def prepare_next(self) -> None:
        self.feedforward.prepare_next()

    def observe(self, measured: Measurement) -> None:
        """The measurement of the step last commanded corrects the estimate; an older one
        (real time: it came after the next command) only reaches the feedforward."""
        if measured.step != self.state.commanded[0]:
            self.state.late[:] += 1
            own = measured.position - np.sum(self.state.C * self.state.response, axis=1)
            self.feedforward.observe(Measurement(measured.step, own, measured.force))
            return
        super().observe(measured)

    def diagnostics(self, names: Sequence[str]) -> dict[str, object]:
        values = dict(self.feedforward.diagnostics(names))
        for c, name in enumerate(names):
            values[f'{name}.feedback_command'] = float(self.state.command[c])
            values[f'{name}.feedback_integral'] = float(self.state.integral[c])
            values[f'{name}.feedback_late'] = int(self.state.late[c])
        return values


def figures_line(name: str, design: FeedbackDesign) -> str:
    """One actuator's nominal loop in a sentence (units in it)."""
    f = design.figures

    def at(value: float | None) -> str:
        return '' if value is None else f' at {value:.1f} Hz'
    return (f'{name} {design.kind} at {1 / design.dt:g} Hz: gain margin '
            f'{f["gain_margin_db"]:.1f} dB{at(f["phase_crossover_hz"])}, phase margin '
            f'{f["phase_margin_deg"]:.1f} deg{at(f["crossover_hz"])}, peak |S| '
            f'{f["peak_sensitivity"]:.2f}, sensor noise into the command '
            f'{1e6 * f["command_noise_rms"]:.2f} um RMS')


def design_figures(models: Sequence[tuple[str, AllPoleModel]], dt: float,
                   settings: FeedbackSettings | None = None) -> list[tuple[str, FeedbackDesign]]:
    """(name, design) of each kind (``lqg``, ``lqi``) on each model with ``settings``' weights
    (default :class:`FeedbackSettings`), the margin floors not enforced (a report shows what
    a refused design would be)."""
    settings = settings or FeedbackSettings()
    out = []
    for kind in KINDS[1:]:
        loose = dataclasses.replace(settings, kind=kind, min_gain_margin=0.0,
                                    min_phase_margin=0.0)
        out += [(name, design_feedback(model, loose, dt, name)) for name, model in models]
    return out


def loop_plot(designs: Sequence[tuple[str, FeedbackDesign]], path: Path) -> None:
    """|S| and |T| of each design's nominal loop (the sensitivity, from a disturbance to the
    tracking error; the complementary, from sensor noise to the displacement) and |L|, up to
    Nyquist, with the margins in the legend."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for i, (name, design) in enumerate(designs):
        f = np.geomspace(0.1, 0.5 / design.dt, 600)
        loop = design.loop_gain(f)
        s = 1.0 / (1.0 + loop)
        fig_ = design.figures
        label = (f'{name} {design.kind}: GM {fig_["gain_margin_db"]:.1f} dB, PM '
                 f'{fig_["phase_margin_deg"]:.0f} deg')
        axes[0].loglog(f, np.abs(s), color=f'C{i}', label=f'|S| {label}')
        axes[0].loglog(f, np.abs(loop * s), color=f'C{i}', ls='--', label=f'|T| {name} '
                       f'{design.kind}')
        axes[1].loglog(f, np.abs(loop), color=f'C{i}', label=f'|L| {name} {design.kind}')
    axes[0].axhline(1.0, color='k', lw=0.6)
    axes[0].axvspan(0.3, 10.0, color='0.93', zorder=0, label='where structures respond')
    axes[0].set_ylabel('|S|, |T|')
    axes[0].set_title('feedback loops on the identified G_m (nominal)')
    axes[0].legend(fontsize=7)
    axes[1].axhline(1.0, color='k', lw=0.6)
    axes[1].set_ylabel('|L| (loop at the plant input)')
    axes[1].set_xlabel('frequency (Hz)')
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
