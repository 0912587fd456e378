"""Inverse compensation (Chen & Ricles 2009, "Analysis of actuator delay compensation
methods for real-time testing", Engineering Structures 31:2643-2655).

The actuator is modelled as a discrete first-order lag that covers the rest of the way to
the command by 1/alpha each step,

    x_m[k] = x_m[k-1] + (u[k] - x_m[k-1]) / alpha,    G_a(z) = z / (alpha z - (alpha - 1)),

whose low-frequency lag is (alpha - 1) dt, so alpha = 1 + tau / dt for a delay estimate tau
(alpha = 1: no lag). The compensator is the exact inverse,

    G_c(z) = (alpha z - (alpha - 1)) / z:    u[k] = alpha x_d[k] - (alpha - 1) x_d[k-1].

It is first-order: on the same tau it equals first-order polynomial extrapolation one step
apart. Amplitude errors are not compensated; alpha does not adapt.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from rths_compensator.base import Compensator, register_compensator


class InverseState(NamedTuple):
    """alpha per channel, and the desired displacement of the step before (m)."""

    alpha: np.ndarray
    previous: np.ndarray


def _inverse_step(state: InverseState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                  out: np.ndarray) -> None:
    """u[k] = alpha x_d[k] - (alpha - 1) x_d[k-1], channel by channel."""
    alpha, previous = state.alpha, state.previous
    for c in range(x.shape[0]):
        out[c] = alpha[c] * x[c] - (alpha[c] - 1.0) * previous[c]
        previous[c] = x[c]


register_compensator(InverseState, _inverse_step)


class InverseCompensation(Compensator):
    """One delay estimate tau (s) per actuator."""

    def __init__(self, delays: Sequence[float], dt: float) -> None:
        delays = [float(d) for d in delays]
        if not delays or not all(np.isfinite(d) and d >= 0 for d in delays):
            raise ValueError(f'inverse compensation needs one delay >= 0 s per actuator, got '
                             f'{delays}')
        self.alpha = 1.0 + np.array(delays) / dt
        self.channels = len(delays)
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        self.state = InverseState(self.alpha, np.zeros(self.channels))
