"""A windowed least-squares fit of an inverse model, per channel, updated every step:

    input ~ c0 y + c1 y' + c2 y''

over the last ``window_steps`` steps, the output y (a measured displacement) and the input
(what was asked of the system that produced it). Both pass through the same causal
2nd-order Butterworth low-pass (``cutoff``), which keeps the linear relation between them
and takes the sensor noise out of the regressors, before y' and y'' are taken by central
differences (so the row of step j is complete one step later). The normal equations'
sums are kept incrementally and re-summed exactly once per window.

Chae et al. (2013) fit the actuator's inverse this way for the adaptive time series
compensator (input: the command); the adaptive two-stage compensator fits the inverse of
what the two fixed stages leave (input: the motion asked of them).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import ENABLED, flags, kernel, kernel_array

from rths_compensator.two_stage import SosFilter, SosState, sos_step


class FitState(NamedTuple):
    """The fit's low-pass (inputs then outputs, 2 x channels signals), the step's pair and
    its filtered values (buffers), the filtered inputs and outputs (3, channels) newest
    first, the window's rows (window, channels, 3) and targets (window, channels), the
    normal equations' sums, ``counts`` [steps added, window steps], ``steps``
    [2 dt, dt^2] (s, s^2) and the buffer of :func:`solve_channel` (5, 3)."""

    filter: SosState
    pair: np.ndarray
    filtered: np.ndarray
    uf: np.ndarray
    xf: np.ndarray
    rows: np.ndarray
    targets: np.ndarray
    xtx: np.ndarray
    xty: np.ndarray
    yty: np.ndarray
    counts: np.ndarray
    steps: np.ndarray
    work: np.ndarray


def _window_add(state: FitState, value_in: np.ndarray, value_out: np.ndarray) -> None:
    """The input and the output of one step, per channel: filtered, the row of the step
    before completed (central differences) and swapped into the window's sums for the
    oldest one; every ``window`` steps the sums are taken afresh (their roundoff dropped)."""
    s = state
    uf, xf, rows, targets, xtx, xty, yty = s.uf, s.xf, s.rows, s.targets, s.xtx, s.xty, s.yty
    m = uf.shape[1]
    for c in range(m):
        s.pair[c], s.pair[m + c] = value_in[c], value_out[c]
    window = s.counts[1]
    slot = s.counts[0] % window
    two_dt, dt2 = s.steps[0], s.steps[1]
    for k in range(2, 0, -1):
        for c in range(m):
            uf[k, c], xf[k, c] = uf[k - 1, c], xf[k - 1, c]
    sos_step(s.filter, s.pair, s.filtered)
    for c in range(m):
        uf[0, c], xf[0, c] = s.filtered[c], s.filtered[m + c]
        x_next, x, x_prev = xf[0, c], xf[1, c], xf[2, c]
        row = ((x, (x_next - x_prev) / two_dt, (x_next - 2 * x + x_prev) / dt2))
        target, old_target = uf[1, c], targets[slot, c]
        for i in range(3):
            old_i = rows[slot, c, i]
            for j in range(3):
                xtx[c, i, j] += row[i] * row[j] - old_i * rows[slot, c, j]
            xty[c, i] += row[i] * target - old_i * old_target
        yty[c] += target * target - old_target * old_target
        for i in range(3):
            rows[slot, c, i] = row[i]
        targets[slot, c] = target
    s.counts[0] += 1
    if s.counts[0] % window == 0:
        resum_window(rows, targets, xtx, xty, yty)


def _solve_channel(xtx: np.ndarray, xty: np.ndarray, c: int, out: np.ndarray,
                   work: np.ndarray) -> bool:
    """The normal equations of channel ``c`` into ``out`` (3,) (``work`` (5, 3) a buffer:
    the scaled system and the scales): scaled to a unit diagonal
    (their columns differ by 1e6), then Gaussian elimination with partial pivoting, as
    LAPACK's gesv (the row swaps, then L, then U column by column; the same numbers on every
    machine, where LAPACK's differ with its BLAS kernels: these systems are ill-conditioned
    enough that they do); False where a pivot is zero (singular)."""
    a, b, scale = work[:3], work[3], work[4]
    for i in range(3):
        scale[i] = np.sqrt(xtx[c, i, i]) + 1e-300
    for i in range(3):
        for j in range(3):
            a[i, j] = xtx[c, i, j] / (scale[i] * scale[j])
        b[i] = xty[c, i] / scale[i]
    for k in range(3):
        p = k
        for i in range(k + 1, 3):
            if abs(a[i, k]) > abs(a[p, k]):
                p = i
        if a[p, k] == 0.0:
            return False
        if p != k:
            for j in range(3):
                a[k, j], a[p, j] = a[p, j], a[k, j]
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, 3):
            a[i, k] = a[i, k] / a[k, k]
            for j in range(k + 1, 3):
                a[i, j] -= a[i, k] * a[k, j]
            b[i] -= a[i, k] * b[k]
    for j in range(2, -1, -1):
        b[j] = b[j] / a[j, j]
        for i in range(j):
            b[i] -= b[j] * a[i, j]
    for i in range(3):
        out[i] = b[i] / scale[i]
    return True


def _residual_channel(xtx: np.ndarray, xty: np.ndarray, yty: np.ndarray, c: int,
                      coefficients: np.ndarray) -> float:
    """RMS of input - rows @ coefficients over the RMS of the input, channel ``c``."""
    sse = yty[c]
    cross = 0.0
    for i in range(3):
        cross += coefficients[i] * xty[c, i]
    sse -= 2 * cross
    quadratic = 0.0
    for i in range(3):
        for j in range(3):
            quadratic += coefficients[i] * xtx[c, i, j] * coefficients[j]
    sse += quadratic
    return np.sqrt(max(sse, 0.0) / max(yty[c], 1e-300))


def _resum_window(rows: np.ndarray, targets: np.ndarray, xtx: np.ndarray, xty: np.ndarray,
                  yty: np.ndarray) -> None:
    """The normal equations' sums afresh from the window's rows and targets, in place, each
    summed over the window in slot order."""
    n, m = targets.shape
    for c in range(m):
        for i in range(3):
            for j in range(3):
                total = 0.0
                for k in range(n):
                    total += rows[k, c, i] * rows[k, c, j]
                xtx[c, i, j] = total
            total = 0.0
            for k in range(n):
                total += rows[k, c, i] * targets[k, c]
            xty[c, i] = total
        total = 0.0
        for k in range(n):
            total += targets[k, c] * targets[k, c]
        yty[c] = total


#: the fit's kernels, for the compensators that adapt with it
window_add = kernel(_window_add)
solve_channel = kernel(_solve_channel)
residual_channel = kernel(_residual_channel)
resum_window = kernel(_resum_window)


def _fit_ready(state: FitState) -> bool:
    """The window is full of complete rows (the first rows predate two outputs)."""
    return state.counts[0] >= state.counts[1] + 2


fit_ready = kernel(_fit_ready)


class WindowedInverseFit:
    """The fit above for ``channels`` channels at ``dt``; ``state`` its arrays."""

    def __init__(self, channels: int, dt: float, window_steps: int, cutoff: float) -> None:
        if cutoff >= 0.5 / dt:
            raise ValueError(f'cutoff {cutoff} Hz must be below the Nyquist frequency '
                             f'{0.5 / dt:g} Hz')
        if window_steps < 8:
            raise ValueError(f'the fit window must hold at least 8 steps, got {window_steps}')
        self.channels, self.dt, self.window_steps = channels, dt, window_steps
        sos = scipy.signal.butter(2, cutoff, fs=1.0 / dt, output='sos')
        self._filter = SosFilter(sos, (2, channels))  # row 0: inputs, row 1: outputs
        self.reset()
        if ENABLED:  # compiled now, not in a loop's first step
            self.add(np.zeros(channels), np.zeros(channels))
            self.solve()
            self.reset()

    def reset(self) -> None:
        m, n = self.channels, self.window_steps
        self._filter.reset()
        self.state = FitState(self._filter.state, np.zeros(2 * m), np.zeros(2 * m),
                              np.zeros((3, m)), np.zeros((3, m)), np.zeros((n, m, 3)),
                              np.zeros((n, m)), np.zeros((m, 3, 3)), np.zeros((m, 3)),
                              np.zeros(m), flags(0, n), np.array([2 * self.dt, self.dt ** 2]),
                              np.zeros((5, 3)))

    def add(self, value_in: np.ndarray, value_out: np.ndarray) -> None:
        """The input and the output of one step, per channel."""
        window_add(self.state, kernel_array(value_in), kernel_array(value_out))

    @property
    def ready(self) -> bool:
        """The window is full of complete rows (the first rows predate two outputs)."""
        return bool(fit_ready(self.state))

    def solve(self) -> np.ndarray:
        """(channels, 3) least-squares coefficients [c0, c1, c2]; NaN for a channel whose
        normal equations are singular (the others are solved all the same)."""
        out = np.empty((self.channels, 3))
        for c in range(self.channels):
            if not solve_channel(self.state.xtx, self.state.xty, c, out[c], self.state.work):
                out[c] = np.nan
        return out
