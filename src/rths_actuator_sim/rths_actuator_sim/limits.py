"""Safety limits between the compensator and the actuator: nothing beyond them is applied.

Per step, in this order (the order UI-SimCor and OpenFresco control points apply them):
stroke (|u| <= stroke), velocity (|u_n - u_{n-1}| <= v_max dt), and a force interlock: while
the measured force is at or beyond the limit, a command that would push further in that
direction is held at the last applied value. Every clip is counted and reported.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ActuatorLimits:
    """Stroke m, velocity m/s, force N (benchmark actuator: 7 mm, 300 mm/s, 8.9 kN)."""

    stroke: float = 0.007
    velocity: float = 0.3
    force: float = 8900.0

    def __post_init__(self) -> None:
        for name in ('stroke', 'velocity', 'force'):
            if not getattr(self, name) > 0:
                raise ValueError(f'limits.{name} must be positive, got {getattr(self, name)}')


@dataclass
class LimitEvents:
    """How often, and first at which step, each limit acted."""

    counts: dict[str, int] = field(default_factory=lambda: {'stroke': 0, 'velocity': 0,
                                                             'force': 0})
    first_step: dict[str, int] = field(default_factory=dict)

    def record(self, kind: str, step: int) -> None:
        self.counts[kind] += 1
        self.first_step.setdefault(kind, step)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class CommandLimiter:
    """Clips one actuator's displacement command; ``apply`` returns the value to apply."""

    def __init__(self, limits: ActuatorLimits, dt: float) -> None:
        self.limits = limits
        self.max_increment = limits.velocity * dt
        self.last = 0.0
        self.events = LimitEvents()

    def apply(self, step: int, command: float, measured_force: float) -> tuple[float, list[str]]:
        acted: list[str] = []
        u = command
        if abs(u) > self.limits.stroke:
            u = max(-self.limits.stroke, min(self.limits.stroke, u))
            acted.append('stroke')
        du = u - self.last
        if abs(du) > self.max_increment:
            du = self.max_increment if du > 0 else -self.max_increment
            acted.append('velocity')
        if abs(measured_force) >= self.limits.force and du * measured_force > 0:
            du = 0.0
            acted.append('force')
        self.last += du
        for kind in acted:
            self.events.record(kind, step)
        return self.last, acted
