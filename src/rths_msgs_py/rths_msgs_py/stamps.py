"""Step index <-> header stamp.

Loop messages of step n are stamped with the simulation time t_n = n * dt, in integer
nanoseconds. ``dt`` need not be a whole number of nanoseconds (1/4096 s is not), so the
stamp is rounded and the step recovered by rounding back; the error is below 1 ns, far
below dt.

Timing convention of step n: the command of step n is held by the D/A over
[t_{n-1}, t_n); the measurement of step n is sampled at t_n; the desired motion of step n
is the target for t_n. So x_m[n] and x_d[n] describe the same instant.
"""
from __future__ import annotations

import numpy as np

#: ns a loop message's stamp may differ from its step's and still be that step's: a driver
#: that computes step x dt itself, not copying the command's stamp, may round the other way;
#: any other stamp is another clock's, however near a step it falls
STAMP_TOLERANCE_NS = 1


def step_to_nanoseconds(step: int, dt: float) -> int:
    """Stamp of step ``step`` in integer nanoseconds."""
    return int(round(step * dt * 1e9))


def nanoseconds_to_step(stamp_ns: int, dt: float) -> int:
    """Step index of a stamp, inverse of :func:`step_to_nanoseconds`."""
    return int(round(stamp_ns / (dt * 1e9)))


def steps_to_nanoseconds(steps: np.ndarray, dt: float) -> np.ndarray:
    """:func:`step_to_nanoseconds` of many steps (the same rounding, half to even)."""
    return np.rint(np.asarray(steps, dtype=float) * dt * 1e9).astype(np.int64)


def nanoseconds_to_steps(stamps_ns: np.ndarray, dt: float) -> np.ndarray:
    """:func:`nanoseconds_to_step` of many stamps (the same rounding, half to even)."""
    return np.rint(np.asarray(stamps_ns) / (dt * 1e9)).astype(np.int64)
