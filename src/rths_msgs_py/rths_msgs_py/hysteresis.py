"""Hysteretic restoring forces, the laws a plant's specimen and a reference structure (and
yielding numerical stories) share: the Bouc-Wen model (Wen 1976). Plain numbers, SI; the rate
law is a compiled kernel the plant's and the reference's integrators call per stage."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rths_msgs_py.compiled import kernel


@dataclass(frozen=True)
class BoucWen:
    """The hysteretic part of a restoring force on a specimen's DOF 0 (Wen 1976):

        r = alpha k x + (1 - alpha) k x_y zeta,
        zeta' = (A x' - beta |x'| |zeta|^(n-1) zeta - gamma x' |zeta|^n) / x_y

    k the initial stiffness (N/m), x_y the yield displacement (m), alpha the post-yield
    stiffness ratio, zeta dimensionless (with A = 1 and beta + gamma = 1 it stays within
    +-1: the yield force is k x_y for alpha = 0; a larger n yields more sharply, the
    elastic-perfectly-plastic spring in the limit). The specimen's K holds alpha k; this
    the rest, stepped by :func:`bouc_wen_rate`."""

    stiffness: float
    yield_displacement: float
    post_yield_ratio: float
    a: float = 1.0
    beta: float = 0.5
    gamma: float = 0.5
    exponent: float = 2.0

    def __post_init__(self) -> None:
        checks = {'stiffness': self.stiffness > 0, 'yield_displacement':
                  self.yield_displacement > 0, 'post_yield_ratio':
                  0 <= self.post_yield_ratio < 1, 'exponent': self.exponent >= 1,
                  'a': self.a > 0, 'beta': self.beta + self.gamma > 0}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f'bouc_wen: {name} = {getattr(self, name)} is out of range '
                                 '(stiffness, yield_displacement, a > 0; 0 <= '
                                 'post_yield_ratio < 1; exponent >= 1; beta + gamma > 0)')

    @property
    def hysteretic_force(self) -> float:
        """N per unit of zeta: (1 - alpha) k x_y."""
        return (1.0 - self.post_yield_ratio) * self.stiffness * self.yield_displacement

    def parameters(self) -> np.ndarray:
        """[A, beta, gamma, n, x_y]: what :func:`bouc_wen_rate` takes after zeta and x'."""
        return np.array([self.a, self.beta, self.gamma, self.exponent,
                         self.yield_displacement])


@kernel
def bouc_wen_rate(zeta: float, velocity: float, a: float, beta: float, gamma: float,
                  n: float, x_y: float) -> float:
    """zeta' (1/s) of :class:`BoucWen` at ``zeta`` and the DOF's velocity (m/s)."""
    size = abs(zeta)
    return (a * velocity - beta * abs(velocity) * size ** (n - 1.0) * zeta
            - gamma * velocity * size ** n) / x_y
