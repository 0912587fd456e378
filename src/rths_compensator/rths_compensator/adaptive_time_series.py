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

import numpy as np
from rths_msgs_py.compiled import kernel
from rths_msgs_py.signals import InterfaceMotion, Measurement

from rths_compensator.base import Compensator
from rths_compensator.windowed_fit import _SOLVE_CHANNEL, WindowedInverseFit


def _refit_ats(xtx: np.ndarray, xty: np.ndarray, window_steps: int, min_ms: np.ndarray,
               lower: np.ndarray, upper: np.ndarray, coefficients: np.ndarray,
               fitted: np.ndarray) -> bool:
    """AdaptiveTimeSeriesCompensator._refit's numpy code, channel by channel; True if it
    updated the coefficients."""
    excited = np.zeros(xtx.shape[0], dtype=np.bool_)
    for c in range(xtx.shape[0]):
        excited[c] = xtx[c, 0, 0] / window_steps >= min_ms[c]
    if not excited.any():
        return False
    for c in range(xtx.shape[0]):
        if excited[c] and _SOLVE_CHANNEL(xtx, xty, c, fitted[c]):
            for i in range(3):
                excited[c] = excited[c] and np.isfinite(fitted[c, i])
        else:
            excited[c] = False
    if not excited.any():
        return False
    for c in range(xtx.shape[0]):
        if excited[c]:
            for i in range(3):
                coefficients[c, i] = min(max(fitted[c, i], lower[c, i]), upper[c, i])
    return True


_REFIT = kernel(_refit_ats) if _SOLVE_CHANNEL is not None else None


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
        self._fitted = np.zeros((len(self.settings), 3))
        self.reset()
        if _REFIT is not None:  # compiled now, not in a loop's first step
            self._refit()
            self.reset()

    def reset(self) -> None:
        self._fit.reset()
        self.coefficients = self._initial.copy()  # (m, 3)
        self._command = np.zeros(len(self.settings))
        self.updates = 0  # steps at which the coefficients were refitted

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        a = self.coefficients
        self._command = (a[:, 0] * desired.position + a[:, 1] * desired.velocity
                         + a[:, 2] * desired.acceleration)
        return self._command.copy()

    def observe(self, measured: Measurement) -> None:
        self._fit.add(self._command, measured.position)
        if self._fit.ready:
            self._refit()

    def _refit(self) -> None:
        if _REFIT is not None:
            fit = self._fit
            self.updates += _REFIT(fit._xtx, fit._xty, fit.window_steps, self._min_ms,
                                   self._lower, self._upper, self.coefficients, self._fitted)
            return
        excited = self._fit.output_mean_square() >= self._min_ms
        if not np.any(excited):
            return
        fitted = self._fit.solve()
        excited &= np.isfinite(fitted).all(axis=1)
        if not np.any(excited):
            return
        fitted = np.clip(fitted, self._lower, self._upper)
        self.coefficients = np.where(excited[:, None], fitted, self.coefficients)
        self.updates += 1

    def diagnostics(self, names: Sequence[str]) -> dict[str, object]:
        return {f'{name}.ats_coefficients': [float(v) for v in c]
                for name, c in zip(names, self.coefficients)}
