"""The numerical substructure stepped once per RTHS step: integrator + structure + ground motion.

Loop of step n (see rths_msgs_py.stamps for the timing): the measured force r_n arrives,
the integrator computes x_{n+1}, v_{n+1} explicitly (CR), and the interface motion of step
n+1 is published before r_{n+1} exists. Its acceleration is the prediction
M a_{n+1} = p_{n+1} - C v_{n+1} - K x_{n+1} - T^T r_n, corrected once r_{n+1} is measured.

``force_delay_steps`` delays the measured force further, by whole steps: the RTHS benchmark
(Silva et al. 2020) feeds the force back one sample late (1).

``batch`` runs B independent copies at once (forces (B, actuators), states (B, DOFs)), with
the same arithmetic row by row: the offline batch runner's sweeps.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import ENABLED, copy_into, flags, kernel, kernel_array
from rths_msgs_py.hysteresis import hysteretic_step
from rths_msgs_py.signals import InterfaceMotion

from rths_numerical.ground_motion import integrate_ground_motion
from rths_numerical.integrators import EXPLICIT_INTEGRATORS, INTEGRATORS, State, step_map
from rths_numerical.structure import Substructure


@dataclass(frozen=True)
class GroundInput:
    """Ground acceleration, velocity and displacement at every step (m/s^2, m/s, m)."""

    acceleration: np.ndarray
    velocity: np.ndarray
    displacement: np.ndarray

    @classmethod
    def from_acceleration(cls, ag: np.ndarray, dt: float) -> GroundInput:
        vg, xg = integrate_ground_motion(ag, dt)
        return cls(ag, vg, xg)


class RowsState(NamedTuple):
    """A substructure's arrays as its kernels step them, one row per run (a single run is one
    row): the state z of the current step (rows, 3 DOFs), the free part of the step last
    taken and the force it was taken with (until settled), the next step's free part and its
    interface motion (rows, 3 actuators), ``ints`` [unsettled, the current step, ground
    motion added (absolute interface motion), force delay steps, the delay ring's oldest
    slot, next step prepared, velocities kept], the step map's matrices, the ground motion
    per step (or zeros), the displacement and the velocity of every step (steps, rows, DOFs;
    the velocity (1, rows, DOFs) if not kept), the delayed forces' ring, and buffers: the
    force of the step (rows, actuators) and ``work`` (2 states + 2, rows); then the yielding
    stories' (none: zero rows): drift directions (stories, DOFs), load term (stories,
    states), laws' kinds and parameters (stories,), (stories, 5), (1 - alpha) k (stories,),
    and per row the drift and zeta of the step last prepared (rows, stories, 2)."""

    z: np.ndarray
    free: np.ndarray
    used: np.ndarray
    free_next: np.ndarray
    y_next: np.ndarray
    ints: np.ndarray
    phi: np.ndarray
    ground_term: np.ndarray
    force_term: np.ndarray
    output: np.ndarray
    ground_motion: np.ndarray
    force_output: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    ring: np.ndarray
    late: np.ndarray
    work: np.ndarray
    story_directions: np.ndarray
    story_term: np.ndarray
    story_kinds: np.ndarray
    story_laws: np.ndarray
    story_scale: np.ndarray
    story_state: np.ndarray


@kernel
def _times_plus(xt: np.ndarray, matrix: np.ndarray, offset: np.ndarray, total: np.ndarray,
                out: np.ndarray) -> None:
    """out = x @ matrix + offset (rows, columns) from the transposed x (inner, rows), rows
    innermost (so that it vectorizes), each sum in index order; ``total`` (rows,) a buffer."""
    rows = total.shape[0]
    for i in range(matrix.shape[1]):
        total[:] = 0.0
        for j in range(matrix.shape[0]):
            weight = matrix[j, i]
            for r in range(rows):
                total[r] += xt[j, r] * weight
        for r in range(rows):
            out[r, i] = total[r] + offset[i]


def _settle_rows(s: RowsState) -> None:
    """The state of the step last taken, z = free - used @ force_term, and its displacement
    (and velocity) kept; nothing if it is settled."""
    ints = s.ints
    if ints[0] == 0:
        return
    z, free, used, force_term = s.z, s.free, s.used, s.force_term
    rows, states = z.shape
    dofs, total = s.displacement.shape[2], s.work[2 * states]
    for i in range(states):
        total[:] = 0.0
        for j in range(used.shape[1]):
            for r in range(rows):
                total[r] += used[r, j] * force_term[j, i]
        for r in range(rows):
            z[r, i] = free[r, i] - total[r]
    step = ints[1]
    for r in range(rows):
        for i in range(dofs):
            s.displacement[step, r, i] = z[r, i]
            if ints[6]:
                s.velocity[step, r, i] = z[r, dofs + i]
    ints[0] = 0


def _story_loads(s: RowsState) -> None:
    """Each yielding story's force beyond K's linear one at the settled step, g = (1 -
    alpha) k (x_y zeta - drift), its law stepped over the drift since the last step, and
    its load -g @ story_term added to free_next (CR is explicit in displacement: x of the
    step is known before its force is; the acceleration published with the next step's
    motion holds this step's g, as it holds this step's measured force)."""
    z, state, free_next = s.z, s.story_state, s.free_next
    rows, states = z.shape
    for k in range(s.story_kinds.shape[0]):
        law, scale = s.story_laws[k], s.story_scale[k]
        for r in range(rows):
            drift = 0.0
            for i in range(s.story_directions.shape[1]):
                drift += s.story_directions[k, i] * z[r, i]
            zeta = hysteretic_step(s.story_kinds[k], state[r, k, 1], drift - state[r, k, 0],
                                   law)
            state[r, k, 0], state[r, k, 1] = drift, zeta
            g = scale * (law[4] * zeta - drift)
            for i in range(states):
                free_next[r, i] -= g * s.story_term[k, i]


def _prepare_rows(s: RowsState) -> None:
    """Everything of the next step that does not need its force (idempotent): the last step
    settled, free_next = z @ phi + ground_term[step] (and the yielding stories' loads) and
    y_next = free_next @ output (+ the ground's), rows innermost on transposed copies in
    ``work``, each sum in index order."""
    ints = s.ints
    if ints[5]:
        return
    settle_rows(s)
    z, phi, free_next = s.z, s.phi, s.free_next
    rows, states = z.shape
    step, work = ints[1], s.work
    zt, ft, total = work[:states], work[states:2 * states], work[2 * states]
    for i in range(states):
        for r in range(rows):
            zt[i, r] = z[r, i]
    _times_plus(zt, phi, s.ground_term[step], total, free_next)
    story_loads(s)
    for i in range(states):
        for r in range(rows):
            ft[i, r] = free_next[r, i]
    gm = s.ground_motion[step + 1] if ints[2] else s.ground_motion[0]
    _times_plus(ft, s.output, gm, total, s.y_next)
    ints[5] = 1


settle_rows = kernel(_settle_rows)
story_loads = kernel(_story_loads)
prepare_rows = kernel(_prepare_rows)


def _advance_state(s: RowsState, force: np.ndarray, motion: np.ndarray) -> None:
    """The measured force of the current step (rows, actuators; the force delay from the
    ring) applied: the motion of the next step written to ``motion`` (3, rows, actuators),
    y_next - force @ force_output, prepared first if it was not; the step taken, its state
    left to settle from the force."""
    ints = s.ints
    now, delay = force, ints[3]
    if delay > 0:  # the force measured delay steps ago, this one kept in its place
        slot = ints[4]
        copy_into(s.late, s.ring[slot])
        copy_into(s.ring[slot], force)
        ints[4] = (slot + 1) % delay
        now = s.late
    prepare_rows(s)
    rows, m = now.shape
    force_output, correction = s.force_output, s.work[2 * s.z.shape[1] + 1]
    for i in range(3 * m):
        correction[:] = 0.0
        for j in range(m):
            for r in range(rows):
                correction[r] += now[r, j] * force_output[j, i]
        for r in range(rows):
            motion[i // m, r, i % m] = s.y_next[r, i] - correction[r]
    copy_into(s.free, s.free_next)
    copy_into(s.used, now)
    ints[0], ints[5] = 1, 0
    ints[1] += 1


def _start_rows(s: RowsState, motion: np.ndarray) -> None:
    """Step 0 from its state z: its displacement (and velocity) kept, its interface motion
    into ``motion`` (3, rows, actuators)."""
    z, ints = s.z, s.ints
    rows, states = z.shape
    dofs, zt = s.displacement.shape[2], s.work[:states]
    for r in range(rows):
        for i in range(dofs):
            s.displacement[0, r, i] = z[r, i]
            if ints[6]:
                s.velocity[0, r, i] = z[r, dofs + i]
    for i in range(states):
        for r in range(rows):
            zt[i, r] = z[r, i]
    y = s.y_next
    _times_plus(zt, s.output, s.ground_motion[0], s.work[2 * states], y)
    m = motion.shape[2]
    for i in range(3 * m):
        for r in range(rows):
            motion[i // m, r, i % m] = y[r, i]


#: the substructure's kernels: a step in two parts (the node prepares the next after
#: publishing) or in one (advance_rows prepares first if it was not), its state settled
#: when it is read; the same for a single run (one row) and a batch
advance_rows = kernel(_advance_state)
start_rows = kernel(_start_rows)


class NumericalSubstructure:
    """Steps the NS of an RTHS. ``ground`` has one sample per step 0..n_steps.

    The step is linear in the state z = [x, v, a], the ground acceleration and the measured
    force, so it is applied as one state-space update compiled from the integrator
    (:func:`~rths_numerical.integrators.step_map`), the integrator's arithmetic up to
    rounding. It is split in two: the part that needs the measured force (two products:
    :meth:`advance`) and the rest (:meth:`prepare_next`), which a node runs after
    publishing, off the loop's critical path. ``advance`` prepares first if that was not
    done, so either way the numbers are the same.
    """

    def __init__(self, structure: Substructure, integrator: str, dt: float,
                 ground: GroundInput, force_delay_steps: int = 0, batch: int | None = None,
                 store_velocity: bool = True) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f'integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}')
        if force_delay_steps < 0:
            raise ValueError(f'force_delay_steps must be >= 0, got {force_delay_steps}')
        if structure.yielding and integrator not in EXPLICIT_INTEGRATORS:
            raise ValueError(f'structure {structure.name!r} has yielding stories: integrator '
                             f'{integrator!r} would need iterations on their restoring force '
                             f'within a step; use one explicit in displacement: '
                             f'{", ".join(EXPLICIT_INTEGRATORS)}')
        self.structure = structure
        self.dt = dt
        self.ground = ground
        self.n_steps = len(ground.acceleration) - 1
        self.force_delay_steps = force_delay_steps
        self.batch = batch
        n, T = structure.n_dofs, structure.selection
        m = len(structure.interface_dofs)
        self._n, self._m = n, m
        self._p = -(structure.ground_mass @ structure.iota)  # load per unit ground acceleration
        self.integrator = INTEGRATORS[integrator](structure.M, structure.C, structure.K, dt)
        # z_{n+1} = z_n @ phi + ground_term[n] - r_n @ force_term, with the loads
        # p a_g - T^T r of step n (now) and n+1 (next), both with the force measured at n
        steps = step_map(self.integrator)
        phi = steps.state.T
        ag = ground.acceleration
        ground_term = (np.outer(ag[:-1], self._p @ steps.now.T)
                       + np.outer(ag[1:], self._p @ steps.next.T))
        force_term = T @ (steps.now + steps.next).T
        # interface motion y = z @ output = [T x, T v, T a] (+ the ground's, if absolute)
        output = np.zeros((3 * n, 3 * m))
        for i in range(3):
            output[i * n:(i + 1) * n, i * m:(i + 1) * m] = T.T
        self._absolute = structure.interface_motion == 'absolute'
        ground_motion = np.repeat(np.stack([ground.displacement, ground.velocity, ag], axis=1),
                                  m, axis=1) if self._absolute else np.zeros((1, 3 * m))
        #: phi, ground term, force term, output, ground motion, force output: C order, as
        #: every kernel takes them
        self._matrices = tuple(kernel_array(a) for a in (
            phi, ground_term, force_term, output, ground_motion, force_term @ output))
        # the yielding stories' loads -D^T g enter as the measured force's -T^T r does
        stories = structure.yielding
        directions = np.array([y.direction(n) for y in stories]).reshape(len(stories), n)
        self._stories = tuple(kernel_array(a) for a in (
            directions, directions @ (steps.now + steps.next).T,
            np.array([y.law.kind for y in stories], dtype=np.int64),
            np.array([y.law.parameters() for y in stories]).reshape(len(stories), 5),
            np.array([(1.0 - y.law.post_yield_ratio) * y.law.stiffness for y in stories])))
        self._shape = (n,) if batch is None else (batch, n)
        self._force_shape = self._shape[:-1] + (m,)
        self._rows = 1 if batch is None else batch
        self._displacement = np.zeros((self.n_steps + 1, self._rows, n))
        self._velocity = np.zeros((self.n_steps + 1 if store_velocity else 1, self._rows, n))
        self._store_velocity = store_velocity
        #: the arrays the kernels step (None before :meth:`start`); a batch's loop steps
        #: them in place
        self.kernel_state: RowsState | None = None
        if ENABLED and self.n_steps > 0:  # compiled now, not in a loop's first step
            self.start()
            self.prepare_next()
            self.advance(np.zeros(self._force_shape))
            self.displacement
            self.kernel_state = None
            self._displacement[:2] = 0.0
            self._velocity[:2] = 0.0

    @property
    def name(self) -> str:
        return self.structure.name

    @property
    def displacement(self) -> np.ndarray:
        """Displacement relative to the ground at every step taken, (steps, *shape), m."""
        self._settle()
        return self._displacement.reshape(self.n_steps + 1, *self._shape)

    @property
    def velocity(self) -> np.ndarray | None:
        """Velocity relative to the ground at every step taken (None if not stored), m/s."""
        if not self._store_velocity:
            return None
        self._settle()
        return self._velocity.reshape(self.n_steps + 1, *self._shape)

    @property
    def step(self) -> int:
        """The current step (0 at :meth:`start`)."""
        return 0 if self.kernel_state is None else int(self.kernel_state.ints[1])

    @property
    def state(self) -> State | None:
        """Displacement, velocity and acceleration relative to the ground at the current step."""
        if self.kernel_state is None:
            return None
        self._settle()
        n, z = self._n, self.kernel_state.z.reshape(*self._shape[:-1], 3 * self._n).copy()
        return State(z[..., :n], z[..., n:2 * n], z[..., 2 * n:])

    def _settle(self) -> None:
        if self.kernel_state is not None:
            settle_rows(self.kernel_state)

    def _motion(self, step: int, motion: np.ndarray) -> InterfaceMotion:
        """``motion`` (3, rows, actuators) as this substructure's shape."""
        shape = self._force_shape
        return InterfaceMotion(step, motion[0].reshape(shape), motion[1].reshape(shape),
                               motion[2].reshape(shape))

    def start(self) -> InterfaceMotion:
        """Rest at step 0 with no restoring force; returns the motion of step 0."""
        zeros = np.zeros(self._shape)
        s = self.integrator.initialize(zeros, zeros, self._p * self.ground.acceleration[0]
                                       + zeros)
        z = kernel_array(np.concatenate([s.x, s.v, s.a], axis=-1).reshape(self._rows, -1))
        rows, m, delay = self._rows, self._m, self.force_delay_steps
        states = z.shape[1]
        self.kernel_state = RowsState(
            z, np.zeros_like(z), np.zeros((rows, m)), np.zeros_like(z),
            np.zeros((rows, 3 * m)),
            flags(0, 0, self._absolute, delay, 0, 0, self._store_velocity),
            *self._matrices, self._displacement,
            self._velocity, np.zeros((max(delay, 1), rows, m)), np.zeros((rows, m)),
            np.zeros((2 * states + 2, rows)), *self._stories,
            np.zeros((rows, len(self.structure.yielding), 2)))
        motion = np.empty((3, rows, m))
        start_rows(self.kernel_state, motion)
        return self._motion(0, motion)

    @property
    def finished(self) -> bool:
        return self.step >= self.n_steps

    def prepare_next(self) -> None:
        """Everything of the next step that does not need its force; idempotent."""
        if self.kernel_state is not None and not self.finished:
            prepare_rows(self.kernel_state)

    def advance(self, force: np.ndarray) -> InterfaceMotion:
        """Take the measured force of the current step (N, per actuator); return the
        interface motion of the next step."""
        if self.kernel_state is None:
            raise RuntimeError('the numerical substructure has not started: start() first')
        if self.finished:
            raise RuntimeError(f'the numerical substructure has finished its {self.n_steps} steps')
        motion = np.empty((3, self._rows, self._m))
        advance_rows(self.kernel_state,
                     kernel_array(np.reshape(force, (self._rows, self._m))), motion)
        return self._motion(self.step, motion)
