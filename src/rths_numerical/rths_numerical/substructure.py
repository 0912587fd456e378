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

from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import ENABLED, flags, kernel, kernel_array
from rths_msgs_py.signals import InterfaceMotion

from rths_numerical.ground_motion import integrate_ground_motion
from rths_numerical.integrators import INTEGRATORS, State, step_map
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


def _advance_rows(free: np.ndarray, used: np.ndarray, settle: bool, z: np.ndarray,
                  phi: np.ndarray, ground_term: np.ndarray, force_term: np.ndarray,
                  output: np.ndarray, ground_motion: np.ndarray, force: np.ndarray,
                  force_output: np.ndarray, displacement: np.ndarray, free_next: np.ndarray,
                  motion: np.ndarray) -> None:
    """NumericalSubstructure's settle, prepare_next and advance of a batch in one (each
    row's products summed in index order: the numpy code's to rounding): if ``settle``,
    z = free - used @ force_term and its displacement kept; then free_next = z @ phi +
    ground_term and y = free_next @ output + ground_motion - force @ force_output, written
    as ``motion`` (3, rows, actuators): position, velocity, acceleration, each contiguous.
    The loops run over rows innermost, on transposed copies, so that they vectorize."""
    rows, states = z.shape
    dofs, m = displacement.shape[1], force.shape[1]
    zt, ft, total = np.empty((states, rows)), np.empty((states, rows)), np.empty(rows)
    for i in range(states):
        if settle:
            total[:] = 0.0
            for j in range(m):
                for r in range(rows):
                    total[r] += used[r, j] * force_term[j, i]
            for r in range(rows):
                zt[i, r] = free[r, i] - total[r]
                z[r, i] = zt[i, r]
        else:
            for r in range(rows):
                zt[i, r] = z[r, i]
    if settle:
        for r in range(rows):
            for i in range(dofs):
                displacement[r, i] = z[r, i]
    for i in range(states):
        total[:] = 0.0
        for j in range(states):
            weight = phi[j, i]
            for r in range(rows):
                total[r] += zt[j, r] * weight
        for r in range(rows):
            ft[i, r] = total[r] + ground_term[i]
            free_next[r, i] = ft[i, r]
    correction = np.empty(rows)
    for i in range(3 * m):
        total[:] = 0.0
        for j in range(states):
            weight = output[j, i]
            for r in range(rows):
                total[r] += ft[j, r] * weight
        correction[:] = 0.0
        for j in range(m):
            for r in range(rows):
                correction[r] += force[r, j] * force_output[j, i]
        for r in range(rows):
            motion[i // m, r, i % m] = (total[r] + ground_motion[i]) - correction[r]


_ADVANCE_ROWS = kernel(_advance_rows)


class RowsState(NamedTuple):
    """A batch substructure's arrays as :func:`advance_rows` steps them: the state of the
    current step z (rows, 3 DOFs), the free part of the last step and the force it was taken
    with (until settled), the next free part (a buffer), ``ints`` [settled once, the current
    step, ground motion added (absolute interface motion), force delay steps, the delay
    ring's oldest slot], the step map's matrices, the ground motion per step (or zeros),
    the displacement of every step (steps, rows, DOFs) and the delayed forces' ring."""

    z: np.ndarray
    free: np.ndarray
    free_next: np.ndarray
    used: np.ndarray
    ints: np.ndarray
    phi: np.ndarray
    ground_term: np.ndarray
    force_term: np.ndarray
    output: np.ndarray
    ground_motion: np.ndarray
    force_output: np.ndarray
    displacement: np.ndarray
    ring: np.ndarray


def _advance_state(state: RowsState, force: np.ndarray, motion: np.ndarray) -> None:
    """NumericalSubstructure.advance of every row (``force`` (rows, actuators) measured at
    the current step; the force delay from the ring): the last step settled, the motion of
    the next written to ``motion`` (3, rows, actuators)."""
    s, ints = state, state.ints
    step, delay = ints[1], ints[3]
    now = force
    if delay > 0:  # the force measured delay steps ago, this one kept in its place
        slot = ints[4]
        late = s.ring[slot].copy()
        s.ring[slot] = force
        ints[4] = (slot + 1) % delay
        now = late
    gm = s.ground_motion[step + 1] if ints[2] else s.ground_motion[0]
    settle = ints[0] != 0  # a variable, not a literal: the kernel's one type
    _ADVANCE_ROWS(s.free if settle else s.z, s.used if settle else now, settle, s.z, s.phi,
                  s.ground_term[step], s.force_term, s.output, gm, now, s.force_output,
                  s.displacement[step], s.free_next, motion)
    s.free[:] = s.free_next
    s.used[:] = now
    ints[0] = 1
    ints[1] = step + 1


#: a batch substructure advanced by a kernel (a batch's loop)
advance_rows = kernel(_advance_state)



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
        self._phi = steps.state.T
        ag = ground.acceleration
        self._ground_term = (np.outer(ag[:-1], self._p @ steps.now.T)
                             + np.outer(ag[1:], self._p @ steps.next.T))
        self._force_term = T @ (steps.now + steps.next).T
        # interface motion y = z @ output = [T x, T v, T a] (+ the ground's, if absolute)
        self._output = np.zeros((3 * n, 3 * m))
        for i in range(3):
            self._output[i * n:(i + 1) * n, i * m:(i + 1) * m] = T.T
        self._force_output = self._force_term @ self._output
        self._ground_motion = None
        if structure.interface_motion == 'absolute':
            self._ground_motion = np.repeat(
                np.stack([ground.displacement, ground.velocity, ag], axis=1), m, axis=1)
        self._shape = (n,) if batch is None else (batch, n)
        self._force_shape = self._shape[:-1] + (m,)
        self._displacement = np.zeros((self.n_steps + 1, *self._shape))
        self._velocity = np.zeros((self.n_steps + 1, *self._shape)) if store_velocity else None
        self.step = 0
        self._z: np.ndarray | None = None      # state of the current step, once settled
        self._unsettled: tuple[np.ndarray, np.ndarray] | None = None  # (free part, force)
        self._next: tuple[np.ndarray, np.ndarray] | None = None  # free parts of z, y at n+1
        self._forces: deque[np.ndarray] = deque()
        # a batch without stored velocities advances in one kernel call (the numbers to
        # rounding: a single run, the nodes' included, keeps the numpy code)
        self._compiled = ENABLED and batch is not None and not store_velocity
        self._phi_rows = kernel_array(self._phi)  # C order, as every kernel takes
        self._no_ground_motion = np.zeros(3 * m)
        if self._compiled:  # compiled now, not in a loop's first step
            states, one = np.zeros((1, 3 * n)), np.zeros((1, m))
            _ADVANCE_ROWS(states, one, True, states.copy(), self._phi_rows, np.zeros(3 * n),
                          self._force_term, self._output, self._no_ground_motion, one,
                          self._force_output, np.zeros((1, n)), states.copy(),
                          np.zeros((3, 1, m)))

    @property
    def name(self) -> str:
        return self.structure.name

    @property
    def displacement(self) -> np.ndarray:
        """Displacement relative to the ground at every step taken, (steps, *shape), m."""
        self._settle()
        return self._displacement

    @property
    def velocity(self) -> np.ndarray | None:
        """Velocity relative to the ground at every step taken (None if not stored), m/s."""
        self._settle()
        return self._velocity

    @property
    def state(self) -> State | None:
        """Displacement, velocity and acceleration relative to the ground at the current step."""
        self._settle()
        if self._z is None:
            return None
        n = self._n
        return State(self._z[..., :n], self._z[..., n:2 * n], self._z[..., 2 * n:])

    def _keep(self, step: int, z: np.ndarray) -> None:
        self._z = z
        n = self._n
        self._displacement[step] = z[..., :n]
        if self._velocity is not None:
            self._velocity[step] = z[..., n:2 * n]

    def _settle(self) -> None:
        """Complete the state of the step last taken from the force it was taken with."""
        if self._unsettled is not None:
            free, force = self._unsettled
            self._unsettled = None
            self._keep(self.step, free - force @ self._force_term)

    def _interface(self, step: int, z: np.ndarray) -> np.ndarray:
        """[x, v, a] at the interface DOFs of state ``z`` at ``step`` (absolute: + ground)."""
        y = z @ self._output
        if self._ground_motion is not None:
            y = y + self._ground_motion[step]
        return y

    def _motion(self, step: int, y: np.ndarray) -> InterfaceMotion:
        m = self._m
        return InterfaceMotion(step, y[..., :m], y[..., m:2 * m], y[..., 2 * m:])

    def start(self) -> InterfaceMotion:
        """Rest at step 0 with no restoring force; returns the motion of step 0."""
        zeros = np.zeros(self._shape)
        s = self.integrator.initialize(zeros, zeros, self._p * self.ground.acceleration[0]
                                       + zeros)
        self.step = 0
        self._forces = deque([np.zeros(self._force_shape)] * self.force_delay_steps)
        self._unsettled = self._next = None
        z = np.concatenate([s.x, s.v, s.a], axis=-1)
        self._keep(0, z)
        return self._motion(0, self._interface(0, z))

    @property
    def finished(self) -> bool:
        return self.step >= self.n_steps

    def prepare_next(self) -> None:
        """Everything of the next step that does not need its force; idempotent."""
        self._settle()
        if self._next is None and self._z is not None and not self.finished:
            free = self._z @ self._phi + self._ground_term[self.step]
            self._next = (free, self._interface(self.step + 1, free))

    def advance(self, force: np.ndarray) -> InterfaceMotion:
        """Take the measured force of the current step (N, per actuator); return the
        interface motion of the next step."""
        if self.finished:
            raise RuntimeError(f'the numerical substructure has finished its {self.n_steps} steps')
        if self.force_delay_steps:
            self._forces.append(np.asarray(force, dtype=float))
            force = self._forces.popleft()
        if self._compiled and self._next is None:
            return self._advance_compiled(kernel_array(force))
        self.prepare_next()
        (free, y), self._next = self._next, None
        self.step += 1
        self._unsettled = (free, force)
        return self._motion(self.step, y - force @ self._force_output)

    def rows_state(self) -> RowsState | None:
        """This batch's arrays as :func:`advance_rows` steps them, from :meth:`start` (None
        but for a batch without stored velocities, at step 0, kernels on). A kernel that
        advances them in place then says so with :meth:`rows_advanced`."""
        if not self._compiled or self.step != 0 or self._z is None:
            return None
        rows, m, delay = self.batch, self._m, self.force_delay_steps
        ground = self._ground_motion
        z = kernel_array(self._z).copy()
        return RowsState(z, np.zeros_like(z), np.zeros_like(z), np.zeros((rows, m)),
                         flags(0, 0, ground is not None, delay, 0), self._phi_rows,
                         kernel_array(self._ground_term), kernel_array(self._force_term),
                         kernel_array(self._output),
                         kernel_array(ground if ground is not None else
                                      self._no_ground_motion[None]),
                         kernel_array(self._force_output), self._displacement,
                         np.zeros((max(delay, 1), rows, m)))

    def rows_advanced(self, state: RowsState) -> None:
        """:meth:`rows_state`, advanced by a kernel: this object reads as if it had advanced
        itself."""
        ints = state.ints
        self._z, self.step, self._next = state.z.copy(), int(ints[1]), None
        self._unsettled = (state.free.copy(), state.used.copy()) if ints[0] else None
        delay, oldest = int(ints[3]), int(ints[4])
        self._forces = deque(state.ring[(oldest + i) % delay].copy() for i in range(delay))

    def _advance_compiled(self, force: np.ndarray) -> InterfaceMotion:
        settle = self._unsettled is not None
        free, used = self._unsettled if settle else (self._z, force)
        z = np.empty_like(self._z) if settle else self._z
        free_next, motion = np.empty_like(self._z), np.empty((3, len(z), self._m))
        ground_motion = self._no_ground_motion if self._ground_motion is None else \
            self._ground_motion[self.step + 1]
        _ADVANCE_ROWS(free, used, settle, z, self._phi_rows, self._ground_term[self.step],
                      self._force_term, self._output, ground_motion, force,
                      self._force_output, self._displacement[self.step], free_next, motion)
        self._z = z
        self.step += 1
        self._unsettled = (free_next, force)
        return InterfaceMotion(self.step, motion[0], motion[1], motion[2])
