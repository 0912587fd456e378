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

import numpy as np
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
        self.prepare_next()
        (free, y), self._next = self._next, None
        self.step += 1
        self._unsettled = (free, force)
        return self._motion(self.step, y - force @ self._force_output)
