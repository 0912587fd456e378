"""A batch's steps in one compiled call per stretch of steps: the numerical substructure,
every compensator, the safety stage and the plant bank, stepped together.

:func:`rths_bringup.batch.run_batch` could step its algorithm objects once per step from
Python, each in one kernel call: about thirty calls per step, which on a batch of 161 runs
cost more than the arithmetic. :class:`BatchLoop` runs the objects' own kernels on their own
state arrays (:mod:`rths_msgs_py.compiled`'s stage protocol), in run_batch's order, over a
stretch of steps in one call, so the rows are the object path's bit for bit (a test holds
them to it) and the objects read the same afterwards.

The loop knows no compensator's insides. It holds a tuple of compensator states, any number
of any classes, each over its slice of the channels, and calls the compensator stage
functions (:mod:`rths_compensator.base`: ``compensate``, ``on_limited``,
``on_measurement``) over ``numba.literal_unroll`` of that tuple: numba compiles the loop
once per composition of state types (one for every ``rths compare`` batch, compiled into
numba's cache by ``make setup``), each state's own kernel inlined where it is called. The
alternatives, measured on a whole El Centro batch of benchmark case 1 (161 runs) before
this design: each object's kernel called from Python per step, 2.3-2.6x slower than one
compiled loop (``make bench-sweep``, the objects stepped from Python); numba's first-class
function types need one signature for every kernel, which states of different shapes do
not have; code generated per composition compiles the same way as this loop and adds files
to manage. A composition's first batch compiles it (about half a minute; cached on disk
after).

Every plant runs here (the transport delay, controller sub-steps and the valve law are the
bank's own kernel), and every structure (a batch needs one: no trajectories). With the
kernels turned off (``RTHS_COMPILED=0``) :meth:`BatchLoop.build` returns None and run_batch
steps the objects from Python, each in its own kernels run as Python.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rths_actuator_sim.actuator import ActuatorBank, BankState, bank_step
from rths_compensator.base import Compensator, compensate, on_limited, on_measurement
from rths_msgs_py.compiled import ENABLED, copy_into, flags, kernel, kernel_array
from rths_msgs_py.limits import CommandLimiter, LimiterState, limit
from rths_msgs_py.signals import InterfaceMotion
from rths_numerical.divergence import BEYOND_BOUND, NON_FINITE
from rths_numerical.substructure import NumericalSubstructure, RowsState, advance_rows

try:
    from numba import literal_unroll
except ImportError:  # the loop runs as Python: a tuple unrolls as itself
    def literal_unroll(container: tuple) -> tuple:
        return container


# Each pass over the compensators is a function of its own: the loop's body unrolled over a
# tuple of states reserves stack for them on every pass, which inside the step loop grew
# the stack by every step until a batch of 14 compensators overflowed it (segmentation
# fault after ~0.5 s of 4096 Hz); a call returns what it reserved.
@kernel
def _compensate_all(states: tuple, ranges: np.ndarray, x: np.ndarray, v: np.ndarray,
                    a: np.ndarray, u: np.ndarray) -> None:
    """Each compensator's command of the step, on its channels."""
    i = 0
    for state in literal_unroll(states):
        lo, hi = ranges[i, 0], ranges[i, 1]
        compensate(state, x[lo:hi], v[lo:hi], a[lo:hi], u[lo:hi])
        i += 1


@kernel
def _limited_all(states: tuple, ranges: np.ndarray, changed: np.ndarray) -> None:
    """The compensators whose channels the safety stage changed, told which."""
    i = 0
    for state in literal_unroll(states):
        lo, hi = ranges[i, 0], ranges[i, 1]
        if changed[lo:hi].any():
            on_limited(state, changed[lo:hi])
        i += 1


@kernel
def _measured_all(states: tuple, ranges: np.ndarray, position: np.ndarray,
                  force: np.ndarray) -> None:
    """Each compensator's measurement of the step, on its channels."""
    i = 0
    for state in literal_unroll(states):
        lo, hi = ranges[i, 0], ranges[i, 1]
        on_measurement(state, position[lo:hi], force[lo:hi])
        i += 1


def _batch_steps(first: int, last: int, keep: bool, ns: RowsState, motion: np.ndarray,
                 compensators: tuple, ranges: np.ndarray, safety: LimiterState,
                 bank: BankState, noise: np.ndarray, noise_index: np.ndarray,
                 signals: tuple, divergence: tuple) -> None:
    """run_batch's steps ``first`` to ``last`` - 1 (each step's motion advanced from the
    last step's force first, but step 0's, which ``motion`` (3, rows, actuators) holds), in
    its order, with its divergence check; ``ranges`` (compensators, 2) each compensator's
    channels."""
    u, applied, acted, changed, force, b_applied, b_acted, measured, truth, xd, xm, xt, \
        cmd = signals
    (bound, stopped_rows, stopped, unstable_step, reason, first_hit, first_bad, floors,
     check_ints) = divergence
    every, steps = check_ints[0], check_ints[1]
    rows, m = motion.shape[1], motion.shape[2]
    channels, dofs = rows * m, floors.shape[1]
    halted = stopped_rows.any()
    for k in range(first, last):
        if k > 0:  # the numerical substructure: the motion of step k from the force of k - 1
            if halted:
                for c in range(channels):
                    if stopped[c]:
                        force[c] = 0.0
            settles, step = ns.ints[0] != 0, ns.ints[1]
            advance_rows(ns, force.reshape(rows, m), motion)
            if settles:  # step's displacement, each run's steps contiguous
                for r in range(rows):
                    for d in range(dofs):
                        floors[r, d, step] = ns.displacement[step, r, d]
        x = motion[0].reshape(channels)
        v = motion[1].reshape(channels)
        a = motion[2].reshape(channels)
        _compensate_all(compensators, ranges, x, v, a, u)
        if halted:  # a stopped row commands rest
            for c in range(channels):
                if stopped[c]:
                    u[c] = 0.0
        # the safety stage, and the compensators told where it clipped
        if limit(safety, k, u, force, applied, acted):
            for c in range(channels):
                changed[c] = acted[c, 0] or acted[c, 1] or acted[c, 2]
            _limited_all(compensators, ranges, changed)
        if halted:
            for c in range(channels):
                if stopped[c]:
                    applied[c] = 0.0
                    safety.last[c] = 0.0
        # the plant bank
        sample = noise[noise_index[0]]
        noise_index[0] += 1
        bank_step(bank, sample, applied, force, k, b_applied, b_acted, measured, truth)
        copy_into(force, measured[1])
        # the adaptive compensators learn from the measurement
        _measured_all(compensators, ranges, measured[0], measured[1])
        for c in range(channels):  # (channels, steps): each run's signals contiguous
            xd[c, k] = x[c]
            xm[c, k] = measured[0, c]
            xt[c, k] = truth[0, c]
            if keep:
                cmd[c, k] = applied[c]
        # divergence (rths_numerical.divergence's rule, compiled): a run's first step of
        # the stretch with an error beyond its bound (or not finite) stops it at its end
        for r in range(rows):
            if stopped_rows[r] or first_hit[r] >= 0:
                continue
            bad = far = False
            for j in range(m):
                error = abs(measured[0, r * m + j] - x[r * m + j])
                if not np.isfinite(error):
                    bad = True
                elif error > bound[r, j]:
                    far = True
            if bad or far:
                first_hit[r], first_bad[r] = k, bad
        if (k + 1) % every == 0 or k == steps - 1:
            for r in range(rows):
                if first_hit[r] >= 0:
                    unstable_step[r] = first_hit[r]
                    reason[r] = NON_FINITE if first_bad[r] else BEYOND_BOUND
                    first_hit[r] = -1
                    stopped_rows[r] = halted = True
                    for j in range(m):
                        stopped[r * m + j] = True


#: the loop's kernel (compiled once per composition of state types)
batch_steps = kernel(_batch_steps)


@dataclass
class Divergence:
    """run_batch's divergence check, which the loop runs and updates in place: per row the
    bound on the tracking error (m, (rows, actuators)), whether it stopped and at which step
    (-1: never), per channel whether its row stopped; checked every ``every`` steps."""

    bound: np.ndarray
    stopped: np.ndarray
    stopped_channels: np.ndarray
    unstable_step: np.ndarray
    every: int


class BatchLoop:
    """run_batch's step loop over its objects, compiled (see the module docstring)."""

    #: the loop is used (kernels on; off, run_batch steps the objects from Python)
    enabled: bool = ENABLED

    def __init__(self, ns: NumericalSubstructure, rows_state: RowsState,
                 comps: Sequence[Compensator], channels: Sequence[slice],
                 safety: CommandLimiter, bank: ActuatorBank, motion: InterfaceMotion,
                 signals: tuple[np.ndarray, ...], keep: bool, divergence: Divergence) -> None:
        self.ns, self.safety, self.bank, self.keep = ns, safety, bank, keep
        self._rows = rows_state
        rows, m = motion.position.shape
        n_channels = rows * m
        self._motion = np.ascontiguousarray(np.stack(
            [motion.position, motion.velocity, motion.acceleration]))
        self._compensators = tuple(comp.state for comp in comps)
        self._ranges = np.array([(sl.start, sl.stop) for sl in channels], dtype=np.int64)
        self._bank = bank.bank_state
        self._noise_index = flags(0)
        self._force = np.zeros(n_channels)
        self.steps = 0
        n = ns.n_steps + 1
        displacement = rows_state.displacement
        #: (rows, DOFs, steps) the structure's displacement, each run's steps contiguous
        self.floors = np.empty((rows, displacement.shape[2], n))
        self.floors[:, :, 0] = displacement[0]
        d = divergence
        self.reason = np.zeros(rows, dtype=np.int64)   # divergence's codes, 0: none
        self._divergence = (kernel_array(d.bound), d.stopped, d.stopped_channels,
                            d.unstable_step, self.reason, np.full(rows, -1, dtype=np.int64),
                            np.zeros(rows, dtype=bool), self.floors, flags(d.every, n))
        self._signals = (np.zeros(n_channels), np.zeros(n_channels),
                         np.zeros((n_channels, 3), dtype=bool), np.zeros(n_channels, dtype=bool),
                         self._force, np.zeros(n_channels), np.zeros((n_channels, 3), dtype=bool),
                         np.zeros((2, n_channels)), np.zeros((2, n_channels)), *signals)

    @classmethod
    def build(cls, ns: object, comps: Sequence[Compensator], channels: Sequence[slice],
              safety: CommandLimiter, bank: ActuatorBank, motion: InterfaceMotion,
              signals: tuple[np.ndarray, ...], keep: bool,
              divergence: Divergence) -> BatchLoop | None:
        """The loop over these objects, fresh from their construction and ``ns.start()``
        (``signals``: xd, xm, xt and the commands, (channels, steps); the commands
        (channels, 1) if not ``keep``), or None where a piece has no kernel path here."""
        if not cls.enabled or not isinstance(ns, NumericalSubstructure) or \
                bank.step_count != 0 or not comps:
            return None
        rows_state = ns.kernel_state
        if rows_state is None or ns.step != 0:
            return None
        return cls(ns, rows_state, comps, channels, safety, bank, motion, signals, keep,
                   divergence)

    def run(self, first: int, last: int) -> None:
        """Steps ``first`` to ``last`` - 1."""
        bank, k = self.bank, first
        while k < last:  # within one block of the plant's noise
            block, index = bank.noise_block()
            end = min(last, k + len(block) - index)
            self._noise_index[0] = index
            batch_steps(k, end, self.keep, self._rows, self._motion, self._compensators,
                         self._ranges, self.safety.state, self._bank, block,
                         self._noise_index, self._signals, self._divergence)
            self.steps += end - k
            bank.steps_taken(end - k, self._force, int(self._noise_index[0]))
            k = end

    def finish(self) -> None:
        """The floors' last step (every object's arrays are its own, stepped in place: each
        reads as if it had stepped itself)."""
        step = self.ns.step
        self.floors[:, :, step] = self.ns.displacement[step]
