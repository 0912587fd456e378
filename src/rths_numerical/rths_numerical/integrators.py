"""Time integrators for M a + C v + K x = p(t), linear, constant matrices.

Both integrators take per step the load *now* (p_n with the latest measured restoring force
subtracted) and the load *next* (p_{n+1} with the same force), so one interface serves an
all-numerical analysis (both loads exact) and an RTHS, where the force of step n+1 is only
measured after x_{n+1} has been commanded.

States and loads are arrays (..., n): one structure, or a batch of independent runs of it
(rows), stepped together by the same arithmetic.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg


@dataclass
class State:
    """Displacement x (m), velocity v (m/s), acceleration a (m/s^2) of all DOFs."""

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray


class _Integrator:
    def __init__(self, M: np.ndarray, C: np.ndarray, K: np.ndarray, dt: float) -> None:
        self.M = np.atleast_2d(np.asarray(M, dtype=float))
        self.C = np.atleast_2d(np.asarray(C, dtype=float))
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        if not dt > 0:
            raise ValueError(f'dt must be positive, got {dt}')
        self.dt = float(dt)
        # M^-1 explicitly: one matrix product per step, for one run or a batch of them
        # (M is symmetric positive definite and small; the NS's inverse is well conditioned)
        self._m_inverse = scipy.linalg.cho_solve(scipy.linalg.cho_factor(self.M),
                                                 np.eye(self.M.shape[0]))
        n = self.M.shape[0]
        self.state = State(np.zeros(n), np.zeros(n), np.zeros(n))

    def _acceleration(self, load: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (load - v @ self.C.T - x @ self.K.T) @ self._m_inverse.T

    def initialize(self, x0: np.ndarray, v0: np.ndarray, load0: np.ndarray) -> State:
        """Set the initial state; a0 follows from the equation of motion."""
        x0 = np.array(x0, dtype=float)
        v0 = np.array(v0, dtype=float)
        self.state = State(x0, v0, self._acceleration(np.asarray(load0, float), x0, v0))
        return self.state


class CRIntegrator(_Integrator):
    """Chen & Ricles (2008) explicit, unconditionally stable (linear) algorithm.

    alpha = 4 (4M + 2 dt C + dt^2 K)^-1 M,
    v_{n+1} = v_n + dt alpha a_n,   x_{n+1} = x_n + dt v_n + dt^2 alpha a_n,
    M a_{n+1} = p_{n+1} - C v_{n+1} - K x_{n+1}.

    Its poles equal the trapezoidal rule's (second order from rest), but its first step
    differs from it by dt^2 a_0 / 2: from a non-rest initial state the response carries an
    O(dt) error (test_integrators measures both). An RTHS starts from rest.
    """

    def __init__(self, M: np.ndarray, C: np.ndarray, K: np.ndarray, dt: float) -> None:
        super().__init__(M, C, K, dt)
        d = self.dt
        self.alpha = 4.0 * np.linalg.solve(4 * self.M + 2 * d * self.C + d * d * self.K, self.M)

    def step(self, load_now: np.ndarray, load_next: np.ndarray) -> State:
        s, d = self.state, self.dt
        # a_n from the load with the force measured at step n (in an RTHS it was only a
        # prediction when x_n was computed).
        a_n = self._acceleration(load_now, s.x, s.v)
        alpha_a = a_n @ self.alpha.T
        v = s.v + d * alpha_a
        x = s.x + d * s.v + d * d * alpha_a
        self.state = State(x, v, self._acceleration(load_next, x, v))
        return self.state


class NewmarkIntegrator(_Integrator):
    """Newmark average acceleration (gamma = 1/2, beta = 1/4), implicit, unconditionally stable.

    In an RTHS the restoring force of step n+1 is not known when x_{n+1} is computed; the
    load at n+1 is then taken with the force of step n (a one-step lag in the force only).
    ``load_now`` is unused: a_n was fixed when step n was computed.
    """

    gamma = 0.5
    beta = 0.25

    def __init__(self, M: np.ndarray, C: np.ndarray, K: np.ndarray, dt: float) -> None:
        super().__init__(M, C, K, dt)
        g, b, d = self.gamma, self.beta, self.dt
        k_hat = self.K + g / (b * d) * self.C + 1.0 / (b * d * d) * self.M
        self._k_factor = scipy.linalg.lu_factor(k_hat)

    def step(self, load_now: np.ndarray, load_next: np.ndarray) -> State:
        del load_now
        s, g, b, d = self.state, self.gamma, self.beta, self.dt
        rhs = (load_next
               + (s.x / (b * d * d) + s.v / (b * d) + (0.5 / b - 1.0) * s.a) @ self.M.T
               + (g / (b * d) * s.x + (g / b - 1.0) * s.v + d * (0.5 * g / b - 1.0) * s.a)
               @ self.C.T)
        x = scipy.linalg.lu_solve(self._k_factor, rhs.T).T
        v = g / (b * d) * (x - s.x) + (1.0 - g / b) * s.v + d * (1.0 - 0.5 * g / b) * s.a
        a = (x - s.x) / (b * d * d) - s.v / (b * d) - (0.5 / b - 1.0) * s.a
        self.state = State(x, v, a)
        return self.state


INTEGRATORS = {'cr': CRIntegrator, 'newmark': NewmarkIntegrator}
#: the integrators explicit in displacement, which step a nonlinear restoring force with no
#: iteration (Newmark's average acceleration would need them within each step)
EXPLICIT_INTEGRATORS = ('cr',)


@dataclass(frozen=True)
class StepMap:
    """One step of a linear integrator as matrices, on the stacked state z = [x, v, a] (3n):

        z_{n+1} = z_n @ state.T + load_now @ now.T + load_next @ next.T
    """

    state: np.ndarray  # (3n, 3n)
    now: np.ndarray    # (3n, n)
    next: np.ndarray   # (3n, n)


def step_map(integrator: _Integrator) -> StepMap:
    """The matrices of one step of ``integrator``, found by stepping it once from each unit
    state and each unit load (both integrators are linear in the state and the loads, so the
    map is exact to rounding). Leaves ``integrator`` at rest."""
    n = integrator.M.shape[0]
    eye, zeros = np.eye(3 * n), np.zeros((3 * n, n))

    def probe(z: np.ndarray, now: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        integrator.state = State(z[:, :n].copy(), z[:, n:2 * n].copy(), z[:, 2 * n:].copy())
        s = integrator.step(now, nxt)
        return np.hstack([s.x, s.v, s.a]).T

    unit_loads, no_state, no_loads = np.eye(n), np.zeros((n, 3 * n)), np.zeros((n, n))
    result = StepMap(probe(eye, zeros, zeros), probe(no_state, unit_loads, no_loads),
                     probe(no_state, no_loads, unit_loads))
    integrator.state = State(np.zeros(n), np.zeros(n), np.zeros(n))
    return result
