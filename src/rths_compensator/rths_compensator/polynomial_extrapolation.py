"""Polynomial extrapolation over a fixed delay estimate (Horiuchi, Inoue, Konno & Namita 1999,
"Real-time hybrid experimental system with actuator delay compensation and its application
to a piping system with energy absorber", Earthquake Engng Struct Dyn 28:1121-1141).

The actuator is taken as a pure delay tau (s). The command is the n-th order Lagrange
polynomial through the last n + 1 desired displacements, spaced h apart, evaluated tau ahead:

    u_k = sum_{j=0..n} c_j x_d(t_k - j h),    c_j = prod_{m=0..n, m != j} (alpha + m) / (m - j),
    alpha = tau / h

which for n = 3 and h = dt is Horiuchi's form: c_0 = (a+1)(a+2)(a+3)/6,
c_1 = -a(a+2)(a+3)/2, c_2 = a(a+1)(a+3)/2, c_3 = -a(a+1)(a+2)/6.

Spacing: Horiuchi's nodes are one integration step apart, with the delay a few steps. At a
loop rate far above 1/tau (4096 Hz and tau ~ 25 ms give alpha ~ 100) the third-order
coefficients reach ~1e5 and amplify every ripple of x_d into the loop. By default
(``spacing_steps`` 0) the nodes are h ~ tau / 2.5 apart (alpha ~ 2.5): on the benchmark rig
(El Centro x0.4, nominal plant) third order went unstable with the nodes 5-20 steps apart
(alpha 5-20) and stable at 40-60 (RMS error ~10 %); first order is stable at any spacing and
best one step apart, where it is inverse compensation. The delay does not adapt; amplitude
errors are not compensated.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from rths_compensator.base import Compensator, register_compensator

AUTO_ALPHA = 2.5  # tau / h of the automatic node spacing


class ExtrapolationState(NamedTuple):
    """Past desired displacements (newest first, (depth, channels), m), the Lagrange weights
    ((order + 1, channels)) and the history rows they apply to."""

    history: np.ndarray
    coefficients: np.ndarray
    rows: np.ndarray


def _extrapolate(state: ExtrapolationState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                 out: np.ndarray) -> None:
    """The history shifted (newest first) with x in front, then out = sum_j c_j
    history[rows_j], channel by channel."""
    history, coefficients, rows = state.history, state.coefficients, state.rows
    for i in range(history.shape[0] - 1, 0, -1):
        for c in range(history.shape[1]):
            history[i, c] = history[i - 1, c]
    for c in range(history.shape[1]):
        history[0, c] = x[c]
        total = 0.0
        for j in range(coefficients.shape[0]):
            total += coefficients[j, c] * history[rows[j, c], c]
        out[c] = total


register_compensator(ExtrapolationState, _extrapolate)


def extrapolation_coefficients(alpha: float, order: int) -> np.ndarray:
    """Lagrange weights c_0..c_n of the values at 0, -1, ..., -n for the value at +alpha."""
    nodes = range(order + 1)
    return np.array([np.prod([(alpha + m) / (m - j) for m in nodes if m != j]) for j in nodes])


class PolynomialExtrapolation(Compensator):
    """One delay estimate (s) per actuator; ``order`` 1 to 3."""

    def __init__(self, delays: Sequence[float], dt: float, order: int = 3,
                 spacing_steps: int = 0) -> None:
        delays = [float(d) for d in delays]
        if not delays or not all(np.isfinite(d) and d >= 0 for d in delays):
            raise ValueError(f'polynomial extrapolation needs one delay >= 0 s per actuator, '
                             f'got {delays}')
        if order not in (1, 2, 3):
            raise ValueError(f'extrapolation order must be 1, 2 or 3, got {order}')
        if spacing_steps < 0:
            raise ValueError(f'extrapolation spacing_steps must be >= 0 (0: automatic), got '
                             f'{spacing_steps}')
        self.delays, self.dt, self.order = delays, dt, order
        self.spacing = [spacing_steps or max(1, round(d / (AUTO_ALPHA * dt))) for d in delays]
        # column i: actuator i's weights and the history rows they apply to
        weights = [extrapolation_coefficients(d / (h * dt), order)
                   for d, h in zip(delays, self.spacing)]
        self.coefficients = np.ascontiguousarray(np.array(weights).T)
        self._rows = np.ascontiguousarray(
            np.array([h * np.arange(order + 1) for h in self.spacing], dtype=np.int64).T)
        self.channels = len(delays)
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        # From rest: past desired displacements are zero.
        self.state = ExtrapolationState(
            np.zeros((max(self.spacing) * self.order + 1, self.channels)), self.coefficients,
            self._rows)
