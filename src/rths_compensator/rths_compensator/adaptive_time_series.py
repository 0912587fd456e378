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
noise: the low-pass filtering of u and x_m before the derivatives
(:class:`~rths_compensator.windowed_fit.WindowedInverseFit`). The coefficients stay at
their initial values until the window is full and the RMS of x_m over it exceeds
``min_rms`` (below that the fit would be noise), and are clipped to
[``lower``, ``upper``] (the paper's bounds, which keep the command bounded if the fit goes
wrong).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import flags, kernel

from rths_compensator.base import Compensator, register_compensator
from rths_compensator.windowed_fit import (FitState, WindowedInverseFit, fit_ready,
                                           solve_channel, window_add)


class AtsState(NamedTuple):
    """Coefficients (channels, 3) [a0, a1, a2], the command of the step (m), the fit, the
    excitation floor (m^2 mean square), bounds (channels, 3), the last fit (a buffer),
    ``updates[0]``, the steps at which the coefficients were refitted, and which channels
    refit at the step (a buffer)."""

    coefficients: np.ndarray
    command: np.ndarray
    fit: FitState
    min_ms: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    fitted: np.ndarray
    updates: np.ndarray
    excited: np.ndarray


def _ats_step(state: AtsState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
              out: np.ndarray) -> None:
    """u = a0 x_d + a1 v_d + a2 a_d, channel by channel."""
    theta, command = state.coefficients, state.command
    for c in range(x.shape[0]):
        command[c] = theta[c, 0] * x[c] + theta[c, 1] * v[c] + theta[c, 2] * a[c]
        out[c] = command[c]


@kernel
def _refit_ats(state: AtsState) -> None:
    """The coefficients refitted where the window's output is excited and the fit is
    solvable, clipped to their bounds; ``updates`` counts the steps where any was."""
    xtx, xty, window_steps = state.fit.xtx, state.fit.xty, state.fit.counts[1]
    m = xtx.shape[0]
    excited = state.excited
    for c in range(m):
        excited[c] = xtx[c, 0, 0] / window_steps >= state.min_ms[c]
    if not excited.any():
        return
    for c in range(m):
        if excited[c] and solve_channel(xtx, xty, c, state.fitted[c], state.fit.work):
            for i in range(3):
                excited[c] = excited[c] and np.isfinite(state.fitted[c, i])
        else:
            excited[c] = False
    if not excited.any():
        return
    for c in range(m):
        if excited[c]:
            for i in range(3):
                state.coefficients[c, i] = min(max(state.fitted[c, i], state.lower[c, i]),
                                               state.upper[c, i])
    state.updates[0] += 1


def _ats_measurement(state: AtsState, position: np.ndarray, force: np.ndarray) -> None:
    """The step's command and measured displacement into the fit; a refit once it is full."""
    window_add(state.fit, state.command, position)
    if fit_ready(state.fit):
        _refit_ats(state)


register_compensator(AtsState, _ats_step, measurement=_ats_measurement)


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
        self._fit = WindowedInverseFit(len(self.settings), dt, self.window_steps, first.cutoff)
        self._initial = np.array([s.initial for s in self.settings], dtype=float)
        self._lower = np.array([s.lower for s in self.settings], dtype=float)
        self._upper = np.array([s.upper for s in self.settings], dtype=float)
        self._min_ms = np.array([s.min_rms for s in self.settings], dtype=float) ** 2
        self.channels = len(self.settings)
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        self._fit.reset()
        self.state = AtsState(self._initial.copy(), np.zeros(self.channels), self._fit.state,
                              self._min_ms, self._lower, self._upper,
                              np.zeros((self.channels, 3)), flags(0),
                              np.zeros(self.channels, dtype=bool))

    @property
    def coefficients(self) -> np.ndarray:
        """(channels, 3) [a0 (-), a1 (s), a2 (s^2)] in force."""
        return self.state.coefficients

    @property
    def updates(self) -> int:
        """Steps at which the coefficients were refitted."""
        return int(self.state.updates[0])

    def diagnostics(self, names: Sequence[str]) -> dict[str, object]:
        return {f'{name}.ats_coefficients': [float(v) for v in c]
                for name, c in zip(names, self.coefficients)}
