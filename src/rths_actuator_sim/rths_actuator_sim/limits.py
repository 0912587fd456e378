"""Safety limits between the compensator and the actuator: nothing beyond them is applied.

Per step, in this order (the order UI-SimCor and OpenFresco control points apply them):
stroke (|u| <= stroke), velocity (|u_n - u_{n-1}| <= v_max dt), and a force interlock: while
the measured force is at or beyond the limit, a command that would push further in that
direction is held at the last applied value. A NaN command is held at the last applied value
and counted as a stroke event. Every clip is counted and reported.

Commands are arrays, one value per channel (actuator, or run of a batch).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LIMIT_KINDS = ('stroke', 'velocity', 'force')


@dataclass(frozen=True)
class ActuatorLimits:
    """Stroke m, velocity m/s, force N (benchmark actuator: 7 mm, 300 mm/s, 8.9 kN)."""

    stroke: float = 0.007
    velocity: float = 0.3
    force: float = 8900.0

    def __post_init__(self) -> None:
        for name in LIMIT_KINDS:
            if not getattr(self, name) > 0:
                raise ValueError(f'limits.{name} must be positive, got {getattr(self, name)}')


class LimitEvents:
    """How often, and first at which step (-1: never), each limit acted on each channel."""

    def __init__(self, channels: int) -> None:
        self.counts = {kind: np.zeros(channels, dtype=int) for kind in LIMIT_KINDS}
        self.first_step = {kind: np.full(channels, -1) for kind in LIMIT_KINDS}

    def record(self, kind: str, step: int, acted: np.ndarray) -> None:
        self.counts[kind] += acted
        self.first_step[kind][acted & (self.first_step[kind] < 0)] = step

    @property
    def total(self) -> np.ndarray:
        return sum(self.counts.values())


class CommandLimiter:
    """Clips each channel's displacement command; ``apply`` returns the values to apply and
    which limits acted, (channels, 3) in the order of :data:`LIMIT_KINDS`."""

    def __init__(self, limits: ActuatorLimits, dt: float, channels: int = 1) -> None:
        self.limits = limits
        self.max_increment = limits.velocity * dt
        self.last = np.zeros(channels)
        self.events = LimitEvents(channels)

    def apply(self, step: int, command: np.ndarray,
              measured_force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # minimum/maximum rather than np.clip: the same values at a third of the cost per
        # call, and this runs every step of every channel
        lim, inc = self.limits, self.max_increment
        u = np.minimum(np.maximum(command, -lim.stroke), lim.stroke)
        du = u - self.last
        du_clipped = np.minimum(np.maximum(du, -inc), inc)
        force = (np.abs(measured_force) >= lim.force) & (du_clipped * measured_force > 0)
        acted = np.empty((len(u), 3), dtype=bool)
        acted[:, 0], acted[:, 1], acted[:, 2] = u != command, du_clipped != du, force
        if acted.any():
            # a NaN command (a diverged compensator) is beyond every stroke: hold the last
            nan = np.isnan(u)
            acted[nan, 1] = False
            du_clipped[force | nan] = 0.0
            for i, kind in enumerate(LIMIT_KINDS):
                self.events.record(kind, step, acted[:, i])
        self.last = self.last + du_clipped
        return self.last.copy(), acted
