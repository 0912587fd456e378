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
from rths_numerical.integrators import INTEGRATORS, State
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
    """Steps the NS of an RTHS. ``ground`` has one sample per step 0..n_steps."""

    def __init__(self, structure: Substructure, integrator: str, dt: float,
                 ground: GroundInput, force_delay_steps: int = 0, batch: int | None = None,
                 store_velocity: bool = True) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f'integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}')
        self.structure = structure
        self.dt = dt
        self.ground = ground
        self.n_steps = len(ground.acceleration) - 1
        self._T = structure.selection
        self._p = -(structure.ground_mass @ structure.iota)  # load per unit ground acceleration
        self.integrator = INTEGRATORS[integrator](structure.M, structure.C, structure.K, dt)
        if force_delay_steps < 0:
            raise ValueError(f'force_delay_steps must be >= 0, got {force_delay_steps}')
        self.force_delay_steps = force_delay_steps
        self.batch = batch
        self._shape = (structure.n_dofs,) if batch is None else (batch, structure.n_dofs)
        self._force_shape = self._shape[:-1] + (len(structure.interface_dofs),)
        #: displacement and velocity relative to the ground at every step taken, (steps, *shape)
        self.displacement = np.zeros((self.n_steps + 1, *self._shape))
        self.velocity = np.zeros((self.n_steps + 1, *self._shape)) if store_velocity else None
        self.step = 0
        self.state: State | None = None
        self._forces: deque[np.ndarray] = deque()

    @property
    def name(self) -> str:
        return self.structure.name

    def _load(self, step: int, reaction: np.ndarray) -> np.ndarray:
        """p_step with the measured restoring forces on the DOFs (``force @ T``) subtracted."""
        return self._p * self.ground.acceleration[step] - reaction

    def _record(self, step: int, state: State) -> None:
        self.state = state
        self.displacement[step] = state.x
        if self.velocity is not None:
            self.velocity[step] = state.v

    def _interface(self, step: int, state: State) -> InterfaceMotion:
        x, v, a = state.x @ self._T.T, state.v @ self._T.T, state.a @ self._T.T
        if self.structure.interface_motion == 'absolute':
            g = self.ground
            x, v, a = x + g.displacement[step], v + g.velocity[step], a + g.acceleration[step]
        return InterfaceMotion(step, x, v, a)

    def start(self) -> InterfaceMotion:
        """Rest at step 0 with no restoring force; returns the motion of step 0."""
        zeros = np.zeros(self._shape)
        state = self.integrator.initialize(zeros, zeros,
                                           self._load(0, np.zeros(self._shape)))
        self.step = 0
        self._record(0, state)
        self._forces = deque([np.zeros(self._force_shape)] * self.force_delay_steps)
        return self._interface(0, state)

    @property
    def finished(self) -> bool:
        return self.step >= self.n_steps

    def advance(self, force: np.ndarray) -> InterfaceMotion:
        """Take the measured force of the current step (N, per actuator); return the
        interface motion of the next step."""
        if self.finished:
            raise RuntimeError(f'the numerical substructure has finished its {self.n_steps} steps')
        if self.force_delay_steps:
            self._forces.append(np.asarray(force, dtype=float))
            force = self._forces.popleft()
        n = self.step
        reaction = force @ self._T
        state = self.integrator.step(self._load(n, reaction), self._load(n + 1, reaction))
        self.step = n + 1
        self._record(n + 1, state)
        return self._interface(n + 1, state)
