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

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import kernel

from rths_compensator.two_stage import _SOS_STEP, SosFilter


def _window_add(coefficients: np.ndarray, z: np.ndarray, pair: np.ndarray,
                filtered: np.ndarray, uf: np.ndarray, xf: np.ndarray, rows: np.ndarray,
                targets: np.ndarray, xtx: np.ndarray, xty: np.ndarray, yty: np.ndarray,
                slot: int, two_dt: float, dt2: float) -> None:
    """WindowedInverseFit.add's numpy code, channel by channel, in its operation order
    (``pair``: the step's input and output, (2 * channels,); ``filtered`` a buffer)."""
    m = uf.shape[1]
    for k in range(2, 0, -1):
        for c in range(m):
            uf[k, c], xf[k, c] = uf[k - 1, c], xf[k - 1, c]
    _SOS_STEP(coefficients, z, pair, filtered)
    for c in range(m):
        uf[0, c], xf[0, c] = filtered[c], filtered[m + c]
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


_WINDOW_ADD = kernel(_window_add) if _SOS_STEP is not None else None


def _solve_channel(xtx: np.ndarray, xty: np.ndarray, c: int, out: np.ndarray) -> bool:
    """WindowedInverseFit.solve of channel ``c`` into ``out`` (3,): the scaled normal
    equations by Gaussian elimination with partial pivoting, as LAPACK's gesv (the row
    swaps, then L, then U column by column); False where a pivot is zero (singular)."""
    a, b, scale = np.empty((3, 3)), np.empty(3), np.empty(3)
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
    """WindowedInverseFit.residual_ratio of channel ``c`` for ``coefficients`` (3,)."""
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
    summed over the window in slot order (np.einsum's numbers wherever there are two
    channels or more; with one, its yty is a contiguous sum, unrolled, to rounding)."""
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


_SOLVE_CHANNEL = kernel(_solve_channel)
_RESUM_WINDOW = kernel(_resum_window)
_RESIDUAL_CHANNEL = kernel(_residual_channel)


class WindowedInverseFit:
    """The fit above for ``channels`` channels at ``dt``."""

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
        if _WINDOW_ADD is not None:  # compiled now, not in a loop's first step
            self.add(np.zeros(channels), np.zeros(channels))
            self.reset()

    def reset(self) -> None:
        m, n = self.channels, self.window_steps
        self._filter.reset()
        self._pair = np.zeros((2, m))
        self._filtered = np.zeros(2 * m)
        self._uf = np.zeros((3, m))  # filtered inputs, newest first
        self._xf = np.zeros((3, m))  # filtered outputs, newest first
        self._rows = np.zeros((n, m, 3))
        self._targets = np.zeros((n, m))
        self._count = 0
        self._xtx = np.zeros((m, 3, 3))
        self._xty = np.zeros((m, 3))
        self._yty = np.zeros(m)

    def add(self, value_in: np.ndarray, value_out: np.ndarray) -> None:
        """The input and the output of one step, per channel."""
        if _WINDOW_ADD is not None:
            self._pair[0], self._pair[1] = value_in, value_out
            _WINDOW_ADD(*self._filter.kernel_state, self._pair.reshape(-1), self._filtered,
                        self._uf, self._xf, self._rows, self._targets, self._xtx, self._xty,
                        self._yty,
                        self._count % self.window_steps, 2 * self.dt, self.dt ** 2)
            self._resum()
            return
        self._uf[1:] = self._uf[:-1]
        self._xf[1:] = self._xf[:-1]
        self._pair[0], self._pair[1] = value_in, value_out
        self._uf[0], self._xf[0] = self._filter.step(self._pair)
        x_next, x, x_prev = self._xf
        row = np.empty((len(x), 3))
        row[:, 0] = x
        row[:, 1] = (x_next - x_prev) / (2 * self.dt)
        row[:, 2] = (x_next - 2 * x + x_prev) / self.dt ** 2
        target = self._uf[1]
        slot = self._count % self.window_steps
        old_row, old_target = self._rows[slot], self._targets[slot]
        self._xtx += row[:, :, None] * row[:, None, :] - old_row[:, :, None] * old_row[:, None, :]
        self._xty += row * target[:, None] - old_row * old_target[:, None]
        self._yty += target ** 2 - old_target ** 2
        self._rows[slot], self._targets[slot] = row, target
        self._resum()

    def _resum(self) -> None:
        self._count += 1
        if self._count % self.window_steps == 0:  # drop the roundoff of the running sums
            if _WINDOW_ADD is not None:  # in place, as a kernel stepping this fit does
                _RESUM_WINDOW(self._rows, self._targets, self._xtx, self._xty, self._yty)
                return
            self._xtx = np.einsum('nmi,nmj->mij', self._rows, self._rows)
            self._xty = np.einsum('nmi,nm->mi', self._rows, self._targets)
            self._yty = np.einsum('nm,nm->m', self._targets, self._targets)

    @property
    def ready(self) -> bool:
        """The window is full of complete rows (the first rows predate two outputs)."""
        return self._count >= self.window_steps + 2

    def output_mean_square(self) -> np.ndarray:
        """Mean square of the filtered output over the window, per channel (m^2)."""
        return self._xtx[:, 0, 0] / self.window_steps

    def solve(self) -> np.ndarray:
        """(channels, 3) least-squares coefficients [c0, c1, c2]; NaN for a channel whose
        normal equations are singular (the others are solved all the same)."""
        if _SOLVE_CHANNEL is not None:
            out = np.empty((self.channels, 3))
            for c in range(self.channels):
                if not _SOLVE_CHANNEL(self._xtx, self._xty, c, out[c]):
                    out[c] = np.nan
            return out
        return solve_normal_equations(self._xtx, self._xty)

    def residual_ratio(self, coefficients: np.ndarray) -> np.ndarray:
        """RMS of input - rows @ coefficients over the RMS of the input, per channel."""
        c = coefficients
        cross = c[:, 0] * self._xty[:, 0] + c[:, 1] * self._xty[:, 1] + \
            c[:, 2] * self._xty[:, 2]
        quadratic = np.zeros(self.channels)
        for i in range(3):
            for j in range(3):
                quadratic = quadratic + c[:, i] * self._xtx[:, i, j] * c[:, j]
        sse = self._yty - 2 * cross + quadratic
        return np.sqrt(np.maximum(sse, 0.0) / np.maximum(self._yty, 1e-300))


def solve_normal_equations(xtx: np.ndarray, xty: np.ndarray) -> np.ndarray:
    """x with xtx x = xty per channel ((channels, 3, 3), (channels, 3)), NaN where singular:
    each scaled to a unit diagonal (its columns differ by 1e6), then Gaussian elimination
    with partial pivoting, in the operation order of :func:`_solve_channel` (the same numbers
    on every machine, where LAPACK's differ with its BLAS kernels: these systems are
    ill-conditioned enough that they do)."""
    m = len(xtx)
    rows = np.arange(m)
    singular = np.zeros(m, dtype=bool)
    with np.errstate(all='ignore'):
        scale = np.sqrt(np.einsum('mii->mi', xtx)) + 1e-300
        a = xtx / (scale[:, :, None] * scale[:, None, :])
        b = xty / scale
        for k in range(3):
            p = k + np.argmax(np.abs(a[:, k:, k]), axis=1)
            singular |= a[rows, p, k] == 0.0
            a[rows, k], a[rows, p] = a[rows, p], a[rows, k].copy()
            b[rows, k], b[rows, p] = b[rows, p], b[rows, k].copy()
            a[:, k + 1:, k] = a[:, k + 1:, k] / a[:, k:k + 1, k]
            a[:, k + 1:, k + 1:] -= a[:, k + 1:, k:k + 1] * a[:, k:k + 1, k + 1:]
            b[:, k + 1:] -= a[:, k + 1:, k] * b[:, k:k + 1]
        for j in range(2, -1, -1):
            b[:, j] = b[:, j] / a[:, j, j]
            b[:, :j] -= b[:, j:j + 1] * a[:, :j, j]
        out = b / scale
    out[singular] = np.nan
    return out
