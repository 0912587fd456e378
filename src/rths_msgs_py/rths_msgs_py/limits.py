"""Safety limits between the compensator and the actuator: nothing beyond them is applied.

Two stages use them: the compensator node's safety stage, which clips every command before it
leaves for any actuator (the simulated one or a lab's), and the simulated actuator, whose
limits are part of the rig it simulates (with the same limits it finds nothing left to clip).

Per step, in this order (the order UI-SimCor and OpenFresco control points apply them):
stroke (|u| <= stroke), velocity (|u_n - u_{n-1}| <= v_max dt), and a force interlock: while
the measured force is at or beyond the limit, a command that would push further in that
direction is held at the last applied value. A NaN command is held at the last applied value
and counted as a stroke event. Every clip is counted and reported.

Commands are arrays, one value per channel (actuator, or run of a batch).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rths_msgs_py.compiled import kernel, kernel_array

LIMIT_KINDS = ('stroke', 'velocity', 'force')


def _clip(last: np.ndarray, command: np.ndarray, force: np.ndarray, increment: float,
          stroke: float, force_limit: float, out: np.ndarray) -> int:
    """CommandLimiter.prepare and apply's clip, channel by channel: ``out`` = the command
    within its interval; returns how many channels it changed (a NaN command counts)."""
    changed = 0
    for c in range(command.shape[0]):
        lower, upper = max(last[c] - increment, -stroke), min(last[c] + increment, stroke)
        if abs(force[c]) >= force_limit:
            if force[c] > 0:
                upper = last[c]
            elif force[c] < 0:
                lower = last[c]
        u = command[c]
        if u == u:  # NaN stays NaN, as through np.maximum and np.minimum
            u = min(max(u, lower), upper)
        out[c] = u
        if u != command[c]:
            changed += 1
    return changed


def _limited(last: np.ndarray, command: np.ndarray, force: np.ndarray, increment: float,
             stroke: float, force_limit: float, step: int, u: np.ndarray, acted: np.ndarray,
             counts: np.ndarray, first_step: np.ndarray) -> None:
    """CommandLimiter._limited channel by channel: which limit acted (``acted`` (channels,
    3)), counted in ``counts`` and ``first_step`` ((3, channels), LIMIT_KINDS' order); a NaN
    command holds the last value (``u``, the clipped command, updated)."""
    for c in range(command.shape[0]):
        nan = command[c] != command[c]
        in_stroke = command[c] if nan else min(max(command[c], -stroke), stroke)
        du = in_stroke - last[c]
        velocity = abs(du) > increment and not nan
        if not nan:
            du = min(max(du, -increment), increment)
        acted[c, 0] = in_stroke != command[c] or nan
        acted[c, 1] = velocity
        acted[c, 2] = abs(force[c]) >= force_limit and du * force[c] > 0
        if nan:
            u[c] = last[c]
        for k in range(3):
            if acted[c, k]:
                counts[k, c] += 1
                if first_step[k, c] < 0:
                    first_step[k, c] = step


_CLIP, _LIMITED = kernel(_clip), kernel(_limited)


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

    @classmethod
    def from_parameters(cls, p) -> ActuatorLimits:
        """From flat parameters ``limits.stroke``, ``limits.velocity``, ``limits.force``
        (each defaulting to the benchmark actuator's)."""
        return cls(*(float(p.get(f'limits.{kind}', getattr(cls, kind))) for kind in LIMIT_KINDS))


class LimitEvents:
    """How often, and first at which step (-1: never), each limit acted on each channel."""

    def __init__(self, channels: int) -> None:
        # (kinds, channels) arrays, viewed per kind
        self.count_table = np.zeros((len(LIMIT_KINDS), channels), dtype=np.int64)
        self.first_step_table = np.full((len(LIMIT_KINDS), channels), -1, dtype=np.int64)
        self.counts = dict(zip(LIMIT_KINDS, self.count_table))
        self.first_step = dict(zip(LIMIT_KINDS, self.first_step_table))

    def record(self, kind: str, step: int, acted: np.ndarray) -> None:
        self.counts[kind] += acted
        self.first_step[kind][acted & (self.first_step[kind] < 0)] = step

    @property
    def total(self) -> np.ndarray:
        return sum(self.counts.values())


class CommandLimiter:
    """Clips each channel's displacement command; ``apply`` returns the values to apply and
    which limits acted, (channels, 3) in the order of :data:`LIMIT_KINDS` (read-only).

    The three limits of one step together bound the command to one interval around the last
    applied value, [max(-stroke, last - v_max dt), min(stroke, last + v_max dt)], closed on
    the side the force interlock holds. :meth:`prepare` finds it once the force is measured,
    so applying a command is one clip (and sorting out which limit acted, when one did).
    """

    def __init__(self, limits: ActuatorLimits, dt: float, channels: int = 1) -> None:
        self.limits = limits
        self.max_increment = limits.velocity * dt
        self.last = np.zeros(channels)
        self.events = LimitEvents(channels)
        self._bounds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._none_acted = np.zeros((channels, 3), dtype=bool)
        self._none_acted.flags.writeable = False
        if _CLIP is not None:  # compiled now, not in a loop's first step
            _CLIP(self.last, self.last, self.last, 1.0, 1.0, 1.0, np.empty(channels))
            _LIMITED(self.last, self.last, self.last, 1.0, 1.0, 1.0, 0, np.empty(channels),
                     np.zeros((channels, 3), dtype=bool),
                     np.zeros((3, channels), dtype=np.int64),
                     np.full((3, channels), -1, dtype=np.int64))

    def prepare(self, measured_force: np.ndarray) -> None:
        """The interval of the next command, from the last applied one and the force (N)."""
        if _CLIP is not None:  # the kernel finds it as it clips
            force = kernel_array(measured_force)
            if force.shape != self.last.shape:
                force = kernel_array(np.broadcast_to(force, self.last.shape))
            self._bounds = (None, None, force)
            return
        lim, inc = self.limits, self.max_increment
        lower = np.maximum(self.last - inc, -lim.stroke)
        upper = np.minimum(self.last + inc, lim.stroke)
        near = np.abs(measured_force) >= lim.force
        if np.count_nonzero(near):
            upper = np.where(near & (measured_force > 0), self.last, upper)
            lower = np.where(near & (measured_force < 0), self.last, lower)
        self._bounds = (lower, upper, measured_force)

    def apply(self, step: int, command: np.ndarray,
              measured_force: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Clip ``command`` (m); ``measured_force`` (N) unless :meth:`prepare` was called."""
        if measured_force is not None:
            self.prepare(measured_force)
        elif self._bounds is None:
            raise ValueError('CommandLimiter.apply needs the measured force, or prepare() '
                             'with it first: the force interlock depends on it')
        (lower, upper, force), self._bounds = self._bounds, None
        if _CLIP is not None:
            command = kernel_array(command)
            u = np.empty_like(command)
            if not _CLIP(self.last, command, force, self.max_increment, self.limits.stroke,
                         self.limits.force, u):
                self.last = u
                return u, self._none_acted
            acted = np.zeros((len(u), 3), dtype=bool)
            _LIMITED(self.last, command, force, self.max_increment, self.limits.stroke,
                     self.limits.force, step, u, acted, self.events.count_table,
                     self.events.first_step_table)
            self.last = u
            return u, acted
        # minimum/maximum rather than np.clip, count_nonzero rather than any: the same
        # answers at a third of the cost, every step of every channel
        u = np.minimum(np.maximum(command, lower), upper)
        if not np.count_nonzero(u != command):  # NaN != NaN: a NaN command is caught here
            self.last = u
            return u, self._none_acted
        return self._limited(step, command, u, force)

    def _limited(self, step: int, command: np.ndarray, u: np.ndarray,
                 force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which limit acted, in the order they apply; a NaN command holds the last value."""
        lim, inc = self.limits, self.max_increment
        nan = np.isnan(command)
        in_stroke = np.minimum(np.maximum(command, -lim.stroke), lim.stroke)
        du = in_stroke - self.last
        velocity = (np.abs(du) > inc) & ~nan
        du = np.minimum(np.maximum(du, -inc), inc)
        held = (np.abs(force) >= lim.force) & (du * force > 0)
        acted = np.stack([(in_stroke != command) | nan, velocity, held], axis=1)
        u = np.where(nan, self.last, u)
        for i, kind in enumerate(LIMIT_KINDS):
            self.events.record(kind, step, acted[:, i])
        self.last = u
        return u, acted


def limit_values(events: LimitEvents, names: Sequence[str]) -> dict[str, int]:
    """``<name>.<kind>_limited_steps`` (and ``_first_step`` once it acted) per channel: what
    a stage that clips reports on diagnostics."""
    values = {}
    for i, name in enumerate(names):
        for kind, counts in events.counts.items():
            values[f'{name}.{kind}_limited_steps'] = int(counts[i])
            if events.first_step[kind][i] >= 0:
                values[f'{name}.{kind}_first_step'] = int(events.first_step[kind][i])
    return values
