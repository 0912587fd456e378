"""The reference structure: an all-numerical model of the whole tested structure (the NS plus
a model of each physical part), simulated exactly, to compare the hybrid result with (the
RTHS benchmark's J4-J9, Silva et al. 2020; the paper's figure 15).

Equation of motion relative to the ground, every mass accelerated by the ground:

    M x'' + C x' + K x = -M iota a_g

integrated exactly for a ground acceleration linear between samples (first-order hold of
the state-space form z = [x, x']), so the reference carries no integration error of its own.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import copy_into, kernel, kernel_array

from rths_numerical.structure import Substructure


@dataclass(frozen=True)
class PhysicalPart:
    """A physical substructure as a part of the structure: (M, C, K) with DOF 0 at the NS
    interface DOF ``interface_dof``; ``dof_names`` name DOFs 1.. (kg, N s/m, N/m)."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    interface_dof: int
    dof_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class ReferenceStructure:
    name: str
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    iota: np.ndarray
    dof_names: tuple[str, ...]


def assemble_reference(ns: Substructure, parts: Sequence[PhysicalPart]) -> ReferenceStructure:
    """NS DOFs first, then each part's own DOFs; a part's DOF 0 merges with its interface."""
    n = ns.n_dofs + sum(p.M.shape[0] - 1 for p in parts)
    M, C, K = (np.zeros((n, n)) for _ in range(3))
    M[:ns.n_dofs, :ns.n_dofs], C[:ns.n_dofs, :ns.n_dofs] = ns.M, ns.C
    K[:ns.n_dofs, :ns.n_dofs] = ns.K
    names = list(ns.dof_names)
    iota = np.concatenate([ns.iota, np.ones(n - ns.n_dofs)])
    start = ns.n_dofs
    for part in parts:
        p = part.M.shape[0]
        if len(part.dof_names) != p - 1:
            raise ValueError(f'a physical part with {p} DOFs needs {p - 1} DOF names, got '
                             f'{part.dof_names}')
        index = [part.interface_dof] + list(range(start, start + p - 1))
        for total, own in ((M, part.M), (C, part.C), (K, part.K)):
            total[np.ix_(index, index)] += own
        names += part.dof_names
        start += p - 1
    return ReferenceStructure(f'{ns.name} (reference)', M, C, K, iota, tuple(names))


def simulate_reference(ref: ReferenceStructure, ag: np.ndarray,
                       dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (m) and velocity (m/s) relative to the ground at every sample of ``ag``
    (m/s^2), from rest; arrays (n_samples, n_dofs)."""
    x, v = simulate_references([ref], ag, dt)
    return x[0], v[0]


def simulate_references(refs: Sequence[ReferenceStructure], ag: np.ndarray,
                        dt: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`simulate_reference` of several structures of equal size under one ground
    motion, stepped together; arrays (structures, n_samples, n_dofs)."""
    n = refs[0].M.shape[0]
    systems = []
    for ref in refs:
        Minv = np.linalg.inv(ref.M)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ ref.K, -Minv @ ref.C]])
        B = np.concatenate([np.zeros(n), -ref.iota])[:, None]
        systems.append(scipy.signal.cont2discrete((A, B, np.eye(2 * n), np.zeros((2 * n, 1))),
                                                  dt, method='foh'))
    Ad, Bd, Cd, Dd = (np.array([s[i] for s in systems]) for i in range(4))
    Bd, Dd = Bd[..., 0], Dd[..., 0]
    ag = np.asarray(ag, dtype=float)
    # the FOH state xi relates to z by z = Cd xi + Dd a_g; from rest, z_0 = 0
    xi = -np.array([np.linalg.lstsq(c, d * ag[0], rcond=None)[0] for c, d in zip(Cd, Dd)])
    out = np.empty((len(refs), len(ag), 2 * n))
    _SIMULATE(Ad, Bd, Cd, Dd, kernel_array(xi), kernel_array(ag), out, np.empty(2 * n))
    return out[..., :n], out[..., n:]


def _simulate(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray, dd: np.ndarray, xi: np.ndarray,
              ag: np.ndarray, out: np.ndarray, following: np.ndarray) -> None:
    """simulate_references' loop, structure by structure: out[b, k] = Cd xi + Dd a_g, then
    xi = Ad xi + Bd a_g (``xi`` updated, ``following`` (states,) a buffer; sums in index
    order)."""
    structures, states = xi.shape
    outputs = cd.shape[1]
    for b in range(structures):
        for k in range(ag.shape[0]):
            a = ag[k]
            for i in range(outputs):
                total = 0.0
                for j in range(states):
                    total += cd[b, i, j] * xi[b, j]
                out[b, k, i] = total + dd[b, i] * a
            for i in range(states):
                total = 0.0
                for j in range(states):
                    total += ad[b, i, j] * xi[b, j]
                following[i] = total + bd[b, i] * a
            copy_into(xi[b], following)


_SIMULATE = kernel(_simulate)
