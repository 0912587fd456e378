"""Adaptive time series (ATS) compensation (Chae, Kazemibidokhti & Ricles 2013, "Adaptive time
series compensator for delay compensation of servo-hydraulic actuator systems for real-time
hybrid simulation", Earthquake Engng Struct Dyn 42:1697-1715).

The command is a linear combination of the desired displacement, velocity and acceleration,

    u_k = a0 x_d,k + a1 v_d,k + a2 a_d,k,

whose coefficients are those of the actuator's inverse model u = a0 x_m + a1 x_m' + a2 x_m''
(a0 ~ the inverse amplitude factor, a1 / a0 ~ the delay), fitted by least squares to the
last ``window`` seconds of commands and measured displacements,
A = (X_m^T X_m)^-1 X_m^T U, and updated every step while the test runs.

Choices the paper leaves to the implementer, made here so the fit is unbiased by sensor
noise: both u and x_m pass through the same causal 2nd-order Butterworth low-pass
(``cutoff``), which preserves the linear relation between them, before x_m' and x_m'' are
taken by central differences (so row j is complete one step after x_m,j is measured). The
coefficients stay at their initial values until the window is full and the RMS of x_m over
it exceeds ``min_rms`` (below that the fit would be noise), and are clipped to
[``lower``, ``upper``] (the paper's bounds, which keep the command bounded if the fit goes
wrong). The window sums are kept incrementally and re-summed exactly once per window.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
from rths_msgs_py.signals import InterfaceMotion, Measurement

from rths_compensator.base import Compensator
from rths_compensator.two_stage import SosFilter


@dataclass(frozen=True)
class AtsSettings:
    """One actuator's ATS: coefficients [a0 (-), a1 (s), a2 (s^2)] and adaptation settings."""

    initial: tuple[float, float, float]
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    window: float = 1.0      # s of data in each fit
    cutoff: float = 20.0     # Hz, low-pass on u and x_m before differentiation
    min_rms: float = 1.0e-4  # m, RMS of x_m over the window below which nothing adapts

    def __post_init__(self) -> None:
        for label in ('initial', 'lower', 'upper'):
            values = getattr(self, label)
            if len(values) != 3 or not np.all(np.isfinite(values)):
                raise ValueError(f'ats {label} must be 3 finite coefficients [a0, a1, a2], got '
                                 f'{list(values)}')
        if not np.all(np.less_equal(self.lower, self.initial)) or \
                not np.all(np.less_equal(self.initial, self.upper)):
            raise ValueError(f'ats coefficients must satisfy lower <= initial <= upper, got '
                             f'{list(self.lower)} / {list(self.initial)} / {list(self.upper)}')
        for label in ('window', 'cutoff'):
            if not getattr(self, label) > 0:
                raise ValueError(f'ats {label} must be positive, got {getattr(self, label)}')
        if self.min_rms < 0:
            raise ValueError(f'ats min_rms must be >= 0 m, got {self.min_rms}')


class AdaptiveTimeSeriesCompensator(Compensator):
    """One :class:`AtsSettings` per actuator (window and cutoff shared: the first one's)."""

    uses_measurement = True

    def __init__(self, settings: Sequence[AtsSettings], dt: float) -> None:
        if not settings:
            raise ValueError('ats needs settings for every actuator')
        self.settings = list(settings)
        self.dt = dt
        first = self.settings[0]
        if first.cutoff >= 0.5 / dt:
            raise ValueError(f'ats cutoff {first.cutoff} Hz must be below the Nyquist '
                             f'frequency {0.5 / dt:g} Hz')
        self.window_steps = max(8, int(round(first.window / dt)))
        m = len(self.settings)
        sos = scipy.signal.butter(2, first.cutoff, fs=1.0 / dt, output='sos')
        self._filter = SosFilter(sos, (2, m))  # row 0: commands, row 1: measurements
        self._initial = np.array([s.initial for s in self.settings])
        self._lower = np.array([s.lower for s in self.settings])
        self._upper = np.array([s.upper for s in self.settings])
        self._min_ms = np.array([s.min_rms for s in self.settings]) ** 2
        self.reset()

    def reset(self) -> None:
        m, n = len(self.settings), self.window_steps
        self._filter.reset()
        self._pair = np.zeros((2, m))
        self.coefficients = self._initial.copy()  # (m, 3)
        self._command = np.zeros(m)
        self._uf = np.zeros((3, m))  # filtered commands, newest first
        self._xf = np.zeros((3, m))  # filtered measurements, newest first
        self._rows = np.zeros((n, m, 3))
        self._targets = np.zeros((n, m))
        self._count = 0
        self._xtx = np.zeros((m, 3, 3))
        self._xty = np.zeros((m, 3))
        self.updates = 0  # steps at which the coefficients were refitted

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        a = self.coefficients
        self._command = (a[:, 0] * desired.position + a[:, 1] * desired.velocity
                         + a[:, 2] * desired.acceleration)
        return self._command.copy()

    def observe(self, measured: Measurement) -> None:
        self._uf[1:] = self._uf[:-1]  # newest first
        self._xf[1:] = self._xf[:-1]
        self._pair[0], self._pair[1] = self._command, measured.position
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
        self._rows[slot], self._targets[slot] = row, target
        self._count += 1
        if self._count % self.window_steps == 0:  # drop the roundoff of the running sums
            self._xtx = np.einsum('nmi,nmj->mij', self._rows, self._rows)
            self._xty = np.einsum('nmi,nm->mi', self._rows, self._targets)
        if self._count >= self.window_steps + 2:  # the first rows predate two measurements
            self._refit()

    def _refit(self) -> None:
        excited = self._xtx[:, 0, 0] / self.window_steps >= self._min_ms
        if not np.any(excited):
            return
        scale = np.sqrt(np.einsum('mii->mi', self._xtx)) + 1e-300  # columns differ by 1e6
        normal = self._xtx / (scale[:, :, None] * scale[:, None, :])
        try:
            fitted = np.linalg.solve(normal, (self._xty / scale)[:, :, None])[:, :, 0] / scale
        except np.linalg.LinAlgError:
            return
        fitted = np.clip(fitted, self._lower, self._upper)
        self.coefficients = np.where(excited[:, None], fitted, self.coefficients)
        self.updates += 1
