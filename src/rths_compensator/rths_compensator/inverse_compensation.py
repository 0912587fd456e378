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

import numpy as np
from rths_msgs_py.signals import InterfaceMotion

from rths_compensator.base import Compensator


class InverseCompensation(Compensator):
    """One delay estimate tau (s) per actuator."""

    def __init__(self, delays: Sequence[float], dt: float) -> None:
        delays = [float(d) for d in delays]
        if not delays or not all(np.isfinite(d) and d >= 0 for d in delays):
            raise ValueError(f'inverse compensation needs one delay >= 0 s per actuator, got '
                             f'{delays}')
        self.alpha = 1.0 + np.array(delays) / dt
        self.reset()

    def reset(self) -> None:
        self._previous = np.zeros(len(self.alpha))

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        x = np.asarray(desired.position, dtype=float)
        u = self.alpha * x - (self.alpha - 1.0) * self._previous
        self._previous = x.copy()
        return u
