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
from typing import NamedTuple

import numpy as np

from rths_msgs_py.compiled import ENABLED, kernel, kernel_array

LIMIT_KINDS = ('stroke', 'velocity', 'force')


class LimiterState(NamedTuple):
    """The values applied last (m, per channel), ``bounds`` [the largest increment of a step
    (m), the stroke (m), the force (N)], and per limit (LIMIT_KINDS' order) and channel how
    often it acted and first at which step (-1: never)."""

    last: np.ndarray
    bounds: np.ndarray
    counts: np.ndarray
    first_step: np.ndarray


@kernel
def _clip(last: np.ndarray, command: np.ndarray, force: np.ndarray, increment: float,
          stroke: float, force_limit: float, out: np.ndarray) -> int:
    """``out`` = each channel's command within its interval; returns how many channels it
    changed (a NaN command counts)."""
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


@kernel
def _limited(last: np.ndarray, command: np.ndarray, force: np.ndarray, increment: float,
             stroke: float, force_limit: float, step: int, u: np.ndarray, acted: np.ndarray,
             counts: np.ndarray, first_step: np.ndarray) -> None:
    """Which limit acted on each channel (``acted`` (channels, 3)), counted in ``counts``
    and ``first_step`` ((3, channels), LIMIT_KINDS' order); a NaN command holds the last
    value (``u``, the clipped command, updated)."""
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


def _limit(state: LimiterState, step: int, command: np.ndarray, force: np.ndarray,
           out: np.ndarray, acted: np.ndarray) -> int:
    """The commands of ``step`` clipped into ``out`` (and kept as the last applied), with
    the force (N) measured before; where any channel changed (the count returned), which
    limit acted on each (``acted``, written only then) is counted."""
    increment, stroke, force_limit = state.bounds[0], state.bounds[1], state.bounds[2]
    changed = _clip(state.last, command, force, increment, stroke, force_limit, out)
    if changed:
        _limited(state.last, command, force, increment, stroke, force_limit, step, out, acted,
                 state.counts, state.first_step)
    for c in range(out.shape[0]):
        state.last[c] = out[c]
    return changed


#: a limiter stepped by a kernel (the safety stage's, the simulated plant's)
limit = kernel(_limit)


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

    @property
    def total(self) -> np.ndarray:
        return sum(self.counts.values())


class CommandLimiter:
    """Clips each channel's displacement command; ``apply`` returns the values to apply and
    which limits acted, (channels, 3) in the order of :data:`LIMIT_KINDS` (read-only).

    The three limits of one step together bound the command to one interval around the last
    applied value, [max(-stroke, last - v_max dt), min(stroke, last + v_max dt)], closed on
    the side the force interlock holds; applying a command is one clip (and sorting out
    which limit acted, when one did). ``state`` holds the arrays (:func:`limit` steps it).
    """

    def __init__(self, limits: ActuatorLimits, dt: float, channels: int = 1) -> None:
        self.limits = limits
        self.max_increment = limits.velocity * dt
        self.events = LimitEvents(channels)
        self.state = LimiterState(np.zeros(channels), np.array(
            [self.max_increment, limits.stroke, limits.force], dtype=float),
            self.events.count_table, self.events.first_step_table)
        self._force: np.ndarray | None = None
        self._none_acted = np.zeros((channels, 3), dtype=bool)
        self._none_acted.flags.writeable = False
        if ENABLED:  # compiled now, not in a loop's first step (on copies of the state)
            limit(LimiterState(np.zeros(channels), self.state.bounds,
                               np.zeros_like(self.events.count_table),
                               np.zeros_like(self.events.first_step_table)),
                  0, np.full(channels, np.nan), np.zeros(channels), np.empty(channels),
                  np.zeros((channels, 3), dtype=bool))

    @property
    def last(self) -> np.ndarray:
        """The values applied last, m."""
        return self.state.last

    def prepare(self, measured_force: np.ndarray) -> None:
        """The force (N) that the next command's interlock reads."""
        force = kernel_array(measured_force)
        if force.shape != self.state.last.shape:
            force = kernel_array(np.broadcast_to(force, self.state.last.shape))
        self._force = force

    def apply(self, step: int, command: np.ndarray,
              measured_force: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Clip ``command`` (m); ``measured_force`` (N) unless :meth:`prepare` was called."""
        if measured_force is not None:
            self.prepare(measured_force)
        elif self._force is None:
            raise ValueError('CommandLimiter.apply needs the measured force, or prepare() '
                             'with it first: the force interlock depends on it')
        force, self._force = self._force, None
        u = np.empty(len(self.state.last))
        acted = np.zeros((len(u), 3), dtype=bool)
        if not limit(self.state, int(step), kernel_array(command), force, u, acted):
            return u, self._none_acted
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
