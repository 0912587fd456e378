"""A batch's steps in one compiled call per stretch of steps: the numerical substructure,
every compensator, the safety stage and the plant bank, stepped together.

:func:`rths_bringup.batch.run_batch` steps its algorithm objects once per step, each in one
kernel call (:mod:`rths_msgs_py.compiled`): about thirty calls from Python per step, which on
a batch of 161 runs cost more than the arithmetic. :class:`BatchLoop` takes the same objects'
state arrays and runs their own kernels, in run_batch's order, over a stretch of steps in
one call, so the rows are the object path's bit for bit (a test holds them to it) and the
objects read the same afterwards (:meth:`BatchLoop.finish`). run_batch checks for
divergence and reports progress between stretches.

The compensators have fixed slots, one per class (:data:`SLOTS`): a batch holds at most one
object of each, and an empty slot steps no channel. Where a piece has no kernel path here (a
trajectory instead of a structure, a plant with delay, sub-steps or the valve law, another
compensator class, or the kernels turned off) :meth:`BatchLoop.build` returns None and
run_batch steps the objects from Python.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from rths_actuator_sim.actuator import _LINEAR_STEP, ActuatorBank
from rths_compensator.adaptive_time_series import _REFIT as _REFIT_ATS
from rths_compensator.adaptive_time_series import AdaptiveTimeSeriesCompensator, AtsSettings
from rths_compensator.adaptive_two_stage import _CORRECTION_STEP
from rths_compensator.adaptive_two_stage import _REFIT as _REFIT_CORRECTION
from rths_compensator.adaptive_two_stage import (AdaptationSettings,
                                                 AdaptiveTwoStageCompensator)
from rths_compensator.base import Compensator
from rths_compensator.feedforward import (_POLYNOMIAL_STEP, AllPoleModel, ModelFeedforward,
                                          PolynomialFeedforward)
from rths_compensator.inverse_compensation import InverseCompensation
from rths_compensator.passthrough import Passthrough
from rths_compensator.polynomial_extrapolation import _EXTRAPOLATE, PolynomialExtrapolation
from rths_compensator.two_stage import _SOS_STEP, IDENTITY_SECTION, SosFilter, \
    TwoStageCompensator
from rths_compensator.windowed_fit import _RESUM_WINDOW, _WINDOW_ADD, WindowedInverseFit
from rths_msgs_py.compiled import kernel, kernel_array
from rths_msgs_py.limits import _CLIP, _LIMITED, CommandLimiter
from rths_msgs_py.signals import InterfaceMotion
from rths_numerical.substructure import _ADVANCE_ROWS, NumericalSubstructure

#: the compensator classes a batch loop steps, in slot order (PolynomialFeedforward also
#: takes ModelFeedforward, its subclass that only builds its coefficients)
SLOTS = (Passthrough, PolynomialFeedforward, TwoStageCompensator, AdaptiveTwoStageCompensator,
         PolynomialExtrapolation, InverseCompensation, AdaptiveTimeSeriesCompensator)
NONE, FEEDFORWARD, TWO_STAGE, ADAPTIVE, EXTRAPOLATION, INVERSE, ATS = range(len(SLOTS))


def _fit_add(fit: tuple, value_in: np.ndarray, value_out: np.ndarray) -> None:
    """WindowedInverseFit.add (its kernel path) on its :func:`_fit_state`."""
    (coefficients, z, pair, filtered, uf, xf, rows, targets, xtx, xty, yty, counts,
     steps) = fit
    m = value_in.shape[0]
    for c in range(m):
        pair[c], pair[m + c] = value_in[c], value_out[c]
    window = counts[1]
    _WINDOW_ADD(coefficients, z, pair, filtered, uf, xf, rows, targets, xtx, xty, yty,
                counts[0] % window, steps[0], steps[1])
    counts[0] += 1
    if counts[0] % window == 0:
        _RESUM_WINDOW(rows, targets, xtx, xty, yty)


_FIT_ADD = kernel(_fit_add) if _WINDOW_ADD is not None else None


def _batch_steps(first: int, last: int, keep: bool, ns: tuple, safety: tuple, bank: tuple,
                 ranges: np.ndarray, feedforward: tuple, two_stage: tuple, correction: tuple,
                 extrapolation: tuple, inverse: tuple, ats: tuple, signals: tuple,
                 divergence: tuple) -> None:
    """run_batch's steps ``first`` to ``last`` - 1 (each step's motion advanced from the
    last step's force first, but step 0's, which ``ns`` holds), in its order, with its
    divergence check; ``ranges`` (slots, 2) each slot's channels."""
    (z, free, free_next, used, ns_ints, phi, ground_term, force_term, output, ground_motion,
     force_output, displacement, ring, motion) = ns
    s_last, s_limits, s_counts, s_first = safety
    (ad, bd, outputs, command_outputs, state, b_last, b_limits, b_counts, b_first, noise,
     noise_ints) = bank
    u, applied, acted, force, b_applied, b_acted, measured, truth, xd, xm, xt, cmd = signals
    (w_x2, w_v2, w_a2, acc2, latest2, shift2, sections, sections_z, first_out) = two_stage
    (w_x3, w_v3, w_a3, acc3, latest3, shift3, second, second_z, asked_filter, asked_z,
     curvature_filter, curvature_z, theta, asked, fit3, since_limited, held_steps, bounds,
     frozen, clipped_for, updates, fitted, residual, froze, froze_log, refit_ints,
     refit_floats) = correction
    theta_ats, command_ats, fit6, min_ms, lower, upper, fitted_ats, ats_updates = ats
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
            step, delay = ns_ints[1], ns_ints[3]
            now = force.reshape(rows, m)
            if delay > 0:  # the force measured delay steps ago, this one kept in its place
                slot = ns_ints[4]
                late = ring[slot].copy()
                ring[slot] = now
                ns_ints[4] = (slot + 1) % delay
                now = late
            gm = ground_motion[step + 1] if ns_ints[2] else ground_motion[0]
            settle = ns_ints[0] != 0  # a variable, not a literal: the kernel's one type
            _ADVANCE_ROWS(free if settle else z, used if settle else now, settle, z, phi,
                          ground_term[step], force_term, output, gm, now, force_output,
                          displacement[step], free_next, motion)
            if settle:  # step's displacement, each run's steps contiguous
                for r in range(rows):
                    for d in range(dofs):
                        floors[r, d, step] = displacement[step, r, d]
            free[:] = free_next
            used[:] = now
            ns_ints[0] = 1
            ns_ints[1] = step + 1
        x = motion[0].reshape(channels)
        v = motion[1].reshape(channels)
        a = motion[2].reshape(channels)
        lo, hi = ranges[NONE, 0], ranges[NONE, 1]
        for c in range(lo, hi):
            u[c] = x[c]
        lo, hi = ranges[FEEDFORWARD, 0], ranges[FEEDFORWARD, 1]
        if hi > lo:
            w_x, w_v, w_a, acc, latest, shift = feedforward
            _POLYNOMIAL_STEP(w_x, w_v, w_a, acc, latest, shift[0] != 0, x[lo:hi], v[lo:hi],
                             a[lo:hi], u[lo:hi])
            latest[:] = a[lo:hi]
            shift[0] = 1
        lo, hi = ranges[TWO_STAGE, 0], ranges[TWO_STAGE, 1]
        if hi > lo:
            _POLYNOMIAL_STEP(w_x2, w_v2, w_a2, acc2, latest2, shift2[0] != 0, x[lo:hi],
                             v[lo:hi], a[lo:hi], first_out)
            latest2[:] = a[lo:hi]
            shift2[0] = 1
            _SOS_STEP(sections, sections_z, first_out, u[lo:hi])
        lo, hi = ranges[ADAPTIVE, 0], ranges[ADAPTIVE, 1]
        if hi > lo:
            _CORRECTION_STEP(w_x3, w_v3, w_a3, acc3, latest3, shift3[0] != 0, second, second_z,
                             asked_filter, asked_z, curvature_filter, curvature_z, theta,
                             x[lo:hi], v[lo:hi], a[lo:hi], asked, u[lo:hi])
            shift3[0] = 1
        lo, hi = ranges[EXTRAPOLATION, 0], ranges[EXTRAPOLATION, 1]
        if hi > lo:
            history, weights, history_rows = extrapolation
            _EXTRAPOLATE(history, weights, history_rows, x[lo:hi], u[lo:hi])
        lo, hi = ranges[INVERSE, 0], ranges[INVERSE, 1]
        if hi > lo:
            alpha, previous = inverse
            for c in range(lo, hi):
                u[c] = alpha[c - lo] * x[c] - (alpha[c - lo] - 1.0) * previous[c - lo]
                previous[c - lo] = x[c]
        lo, hi = ranges[ATS, 0], ranges[ATS, 1]
        for c in range(lo, hi):
            i = c - lo
            command_ats[i] = theta_ats[i, 0] * x[c] + theta_ats[i, 1] * v[c] + \
                theta_ats[i, 2] * a[c]
            u[c] = command_ats[i]
        if halted:  # a stopped row commands rest
            for c in range(channels):
                if stopped[c]:
                    u[c] = 0.0
        # the safety stage, then what the adaptive two-stage holds for it
        if _CLIP(s_last, u, force, s_limits[0], s_limits[1], s_limits[2], applied):
            _LIMITED(s_last, u, force, s_limits[0], s_limits[1], s_limits[2], k, applied,
                     acted, s_counts, s_first)
            lo, hi = ranges[ADAPTIVE, 0], ranges[ADAPTIVE, 1]
            for c in range(lo, hi):
                if acted[c, 0] or acted[c, 1] or acted[c, 2]:
                    since_limited[c - lo] = 0
        if halted:
            for c in range(channels):
                if stopped[c]:
                    applied[c] = 0.0
        s_last[:] = applied
        # the plant bank
        sample = noise[noise_ints[0]]
        noise_ints[0] += 1
        _LINEAR_STEP(ad, bd, outputs, command_outputs, state, sample, b_last, applied, force,
                     b_limits[0], b_limits[1], b_limits[2], k, b_counts, b_first, b_limits[3],
                     b_limits[4], b_applied, b_acted, measured, truth)
        b_last[:] = b_applied
        force[:] = measured[1]
        # the adaptive compensators learn from the measurement
        lo, hi = ranges[ADAPTIVE, 0], ranges[ADAPTIVE, 1]
        if hi > lo:
            _FIT_ADD(fit3, asked, measured[0, lo:hi])
            for i in range(hi - lo):
                since_limited[i] += 1
            counts = fit3[11]
            if counts[0] >= counts[1] + 2:
                _REFIT_CORRECTION(fit3[8], fit3[9], fit3[10], counts[1], refit_floats[0],
                                  since_limited, refit_ints[0], bounds[0], bounds[1],
                                  refit_floats[1], frozen, held_steps, clipped_for, theta,
                                  updates, fitted, residual, froze)
                for i in range(hi - lo):
                    if froze[i] != 0:  # why, for the object's reasons
                        froze_log[i, 0] = froze[i]
                        froze_log[i, 1] = residual[i]
                        froze_log[i, 2:] = fitted[i]
        lo, hi = ranges[ATS, 0], ranges[ATS, 1]
        if hi > lo:
            _FIT_ADD(fit6, command_ats, measured[0, lo:hi])
            counts = fit6[11]
            if counts[0] >= counts[1] + 2:
                if _REFIT_ATS(fit6[8], fit6[9], counts[1], min_ms, lower, upper, theta_ats,
                              fitted_ats):
                    ats_updates[0] += 1
        for c in range(channels):  # (channels, steps): each run's signals contiguous
            xd[c, k] = x[c]
            xm[c, k] = measured[0, c]
            xt[c, k] = truth[0, c]
            if keep:
                cmd[c, k] = applied[c]
        # divergence: a run's first step of the stretch with an error beyond its bound (or
        # not finite) stops it at the stretch's end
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
                    reason[r] = 1 if first_bad[r] else 2
                    first_hit[r] = -1
                    stopped_rows[r] = halted = True
                    for j in range(m):
                        stopped[r * m + j] = True


_BATCH_STEPS = kernel(_batch_steps) if all(
    k is not None for k in (_LINEAR_STEP, _CORRECTION_STEP, _REFIT_CORRECTION, _REFIT_ATS,
                            _FIT_ADD, _ADVANCE_ROWS, _EXTRAPOLATE, _CLIP)) else None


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


def _flags(*values: int) -> np.ndarray:
    return np.array(values, dtype=np.int64)


#: what puts a slot's kernel state back into its object (BatchLoop.finish)
Readback = Callable[[], None]


def _fit_state(fit: WindowedInverseFit) -> tuple[tuple, Readback]:
    coefficients, z = fit._filter.kernel_state
    counts = _flags(fit._count, fit.window_steps)

    def readback() -> None:
        fit._count = int(counts[0])
    return (coefficients, z, fit._pair.reshape(-1), fit._filtered, fit._uf, fit._xf,
            fit._rows, fit._targets, fit._xtx, fit._xty, fit._yty, counts,
            np.array([2 * fit.dt, fit.dt ** 2])), readback


def _polynomial_state(comp: PolynomialFeedforward) -> tuple[tuple, Readback]:
    w_x, w_v, w_a, acc = comp.kernel_state
    latest = np.zeros_like(w_x) if comp._latest is None else kernel_array(comp._latest).copy()
    has_latest = _flags(comp._latest is not None)

    def readback() -> None:
        comp._latest = latest.copy() if has_latest[0] else None
    return (w_x, w_v, w_a, acc, latest, has_latest), readback


def _slot_state(slot: int, comp: Compensator) -> tuple[tuple, Readback]:
    """The kernel's tuple of one slot's compensator (its own arrays, updated in place), and
    what puts back what the kernel kept in arrays of its own."""
    if slot == FEEDFORWARD:
        return _polynomial_state(comp)
    if slot == TWO_STAGE:
        first, readback = _polynomial_state(comp.feedforward)
        return (*first, *comp.second_stage.kernel_state,
                np.empty(comp.second_stage._signals)), readback
    if slot == ADAPTIVE:
        m = comp.channels
        basis_shift, asked = _flags(comp._basis_shift), kernel_array(comp._asked).copy()
        fit, fit_readback = _fit_state(comp._fit)
        freezes = np.zeros((m, 5))   # per channel: reason code (0 none) and its figures

        def adaptive_readback() -> None:
            comp._basis_shift, comp._asked = bool(basis_shift[0]), asked.copy()
            fit_readback()
            for i in np.flatnonzero(freezes[:, 0]):
                comp.frozen_reason[i] = comp._freeze_reason(int(freezes[i, 0]), freezes[i, 1],
                                                            freezes[i, 2:])
        return (*comp._basis.kernel_state, comp._basis_latest, basis_shift,
                *comp._second.kernel_state, *comp._asked_filter.kernel_state,
                *comp._curvature_filter.kernel_state, comp.coefficients, asked, fit,
                comp._since_limited, comp.held_steps, np.stack([comp._lower, comp._upper]),
                comp.frozen, comp._clipped_for, comp.updates, comp._fitted, comp._residual,
                comp._froze, freezes, _flags(comp.hold_steps),
                np.array([float(comp.settings.min_rms) ** 2,
                          float(comp.settings.max_residual)])), adaptive_readback
    if slot == EXTRAPOLATION:
        return (comp._history, comp.coefficients, comp._rows), lambda: None
    if slot == INVERSE:
        previous = kernel_array(comp._previous).copy()

        def inverse_readback() -> None:
            comp._previous = previous.copy()
        return (kernel_array(comp.alpha), previous), inverse_readback
    if slot == ATS:
        command, updates = kernel_array(comp._command).copy(), _flags(comp.updates)
        fit, fit_readback = _fit_state(comp._fit)

        def ats_readback() -> None:
            comp._command, comp.updates = command.copy(), int(updates[0])
            fit_readback()
        return (comp.coefficients, command, fit, comp._min_ms, comp._lower, comp._upper,
                comp._fitted, updates), ats_readback
    raise ValueError(slot)


@lru_cache(maxsize=1)
def _empty_slots() -> list[tuple]:
    """Each slot's tuple of a one-channel object: what an empty slot passes (its arrays'
    types are the kernel's; it steps none of them)."""
    dt, model = 1e-3, AllPoleModel(1.0, (1.0,))
    identity = SosFilter(IDENTITY_SECTION)
    two_stage = TwoStageCompensator(ModelFeedforward([model], dt), [identity])
    objects = [Passthrough(), ModelFeedforward([model], dt), two_stage,
               AdaptiveTwoStageCompensator(TwoStageCompensator(
                   ModelFeedforward([model], dt), [identity]), AdaptationSettings(), dt),
               PolynomialExtrapolation([0.0], dt), InverseCompensation([0.0], dt),
               AdaptiveTimeSeriesCompensator([AtsSettings((1.0, 0.0, 0.0), (0.5, 0.0, 0.0),
                                                          (2.0, 0.0, 0.0))], dt)]
    return [() if i == NONE else _slot_state(i, comp)[0] for i, comp in enumerate(objects)]


def _slot_of(comp: Compensator) -> int | None:
    for i, cls in enumerate(SLOTS):
        if type(comp) is cls or (cls is PolynomialFeedforward and type(comp) is ModelFeedforward):
            return i
    return None


class BatchLoop:
    """run_batch's step loop over its objects, compiled (see the module docstring)."""

    def __init__(self, ns: NumericalSubstructure, slots: dict[int, tuple[Compensator, slice]],
                 safety: CommandLimiter, bank: ActuatorBank, motion: InterfaceMotion,
                 signals: tuple[np.ndarray, ...], keep: bool, divergence: Divergence) -> None:
        self.ns, self.safety, self.bank, self.keep = ns, safety, bank, keep
        self.divergence = divergence
        rows, dofs_m = motion.position.shape
        channels = rows * dofs_m
        self._motion = np.ascontiguousarray(np.stack(
            [motion.position, motion.velocity, motion.acceleration]))
        delay = ns.force_delay_steps
        ground = ns._ground_motion
        self._ns_ints = _flags(0, ns.step, ground is not None, delay, 0)
        self._z = kernel_array(ns._z).copy()
        self._ns = (self._z, np.zeros_like(self._z), np.zeros_like(self._z),
                    np.zeros((rows, dofs_m)), self._ns_ints, ns._phi_rows,
                    kernel_array(ns._ground_term), kernel_array(ns._force_term),
                    kernel_array(ns._output),
                    kernel_array(ground if ground is not None else ns._no_ground_motion[None]),
                    kernel_array(ns._force_output), ns._displacement,
                    np.zeros((max(delay, 1), rows, dofs_m)), self._motion)
        limits = safety.limits
        self._safety = (safety.last, np.array([safety.max_increment, limits.stroke,
                                               limits.force], dtype=float),
                        safety.events.count_table, safety.events.first_step_table)
        b_limiter, converter = bank.limiter, bank.converter
        self._noise_ints = _flags(0)
        self._bank_limits = np.array([b_limiter.max_increment, b_limiter.limits.stroke,
                                      b_limiter.limits.force, converter.step,
                                      converter.full_scale], dtype=float)
        self._b_last = kernel_array(b_limiter.last).copy()
        self._force = np.zeros(channels)
        self._ranges = np.zeros((len(SLOTS), 2), dtype=np.int64)
        states, self._readbacks = list(_empty_slots()), []
        for slot, (comp, channel_slice) in slots.items():
            self._ranges[slot] = channel_slice.start, channel_slice.stop
            if slot:
                states[slot], readback = _slot_state(slot, comp)
                self._readbacks.append(readback)
        self._states = states
        self._applied = np.zeros(channels)
        self.steps = 0
        n = ns.n_steps + 1
        #: (rows, DOFs, steps) the structure's displacement, each run's steps contiguous
        self.floors = np.empty((rows, ns._n, n))
        self.floors[:, :, 0] = ns._displacement[0]
        d = divergence
        self.reason = np.zeros(rows, dtype=np.int64)   # 1 non-finite, 2 beyond the bound
        self._divergence = (kernel_array(d.bound), d.stopped, d.stopped_channels,
                            d.unstable_step, self.reason, np.full(rows, -1, dtype=np.int64),
                            np.zeros(rows, dtype=bool), self.floors, _flags(d.every, n))
        self._signals = (np.zeros(channels), self._applied, np.zeros((channels, 3), dtype=bool),
                         self._force, np.zeros(channels), np.zeros((channels, 3), dtype=bool),
                         np.zeros((2, channels)), np.zeros((2, channels)), *signals)

    @classmethod
    def build(cls, ns: object, comps: Sequence[Compensator], channels: Sequence[slice],
              safety: CommandLimiter, bank: ActuatorBank, motion: InterfaceMotion,
              signals: tuple[np.ndarray, ...], keep: bool,
              divergence: Divergence) -> BatchLoop | None:
        """The loop over these objects, fresh from their construction and ``ns.start()``
        (``signals``: xd, xm, xt and the commands, (channels, steps); the commands
        (channels, 1) if not ``keep``), or None where a piece has no kernel path here."""
        if _BATCH_STEPS is None or type(ns) is not NumericalSubstructure or \
                not ns._compiled or ns.step != 0 or not bank._one_call or \
                bank.step_count != 0:
            return None
        slots = {}
        for comp, channel_slice in zip(comps, channels):
            slot = _slot_of(comp)
            if slot is None or slot in slots:
                return None
            slots[slot] = (comp, channel_slice)
        return cls(ns, slots, safety, bank, motion, signals, keep, divergence)

    def run(self, first: int, last: int) -> None:
        """Steps ``first`` to ``last`` - 1."""
        bank, k = self.bank, first
        while k < last:  # within one block of the plant's noise
            block, index = bank.noise_block()
            end = min(last, k + len(block) - index)
            self._noise_ints[0] = index
            _BATCH_STEPS(k, end, self.keep, self._ns, self._safety, self._bank_state(block),
                         self._ranges, *self._states[1:], self._signals, self._divergence)
            bank._noise_index = int(self._noise_ints[0])
            self.steps += end - k
            k = end

    def _bank_state(self, block: np.ndarray) -> tuple:
        bank = self.bank
        return (bank.Ad, bank._bd_rows, bank._outputs, bank._command_outputs, bank._state,
                self._b_last, self._bank_limits, bank.limiter.events.count_table,
                bank.limiter.events.first_step_table, block, self._noise_ints)

    def finish(self) -> None:
        """The objects' state where the kernel kept its own: what they would hold had they
        stepped themselves."""
        ns, ints = self.ns, self._ns_ints
        z, free, _, used, *_, ring, _ = self._ns
        ns._z, ns.step, ns._next = z.copy(), int(ints[1]), None
        ns._unsettled = (free.copy(), used.copy()) if ints[0] else None
        delay, oldest = int(ints[3]), int(ints[4])
        ns._forces = deque(ring[(oldest + i) % delay].copy() for i in range(delay))
        self.floors[:, :, ns.step] = ns.displacement[ns.step]
        bank = self.bank
        bank.limiter.last = self._b_last.copy()
        bank._last_force = self._force.copy()
        bank.step_count += self.steps
        self.safety.last = self._applied.copy()
        for readback in self._readbacks:
            readback()
