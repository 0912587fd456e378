"""The reference structure: an all-numerical model of the whole tested structure (the NS plus
a model of each physical part), simulated exactly, to compare the hybrid result with (the
RTHS benchmark's J4-J9, Silva et al. 2020; the paper's figure 15).

Equation of motion relative to the ground, every mass accelerated by the ground:

    M x'' + C x' + K x = -M iota a_g

integrated exactly for a ground acceleration linear between samples (first-order hold of
the state-space form z = [x, x']), so the reference carries no integration error of its own.
A physical part with a hysteretic restoring force (``PhysicalPart.hysteresis``: a Bouc-Wen
spring or an MR damper at its interface DOF, rths_msgs_py.hysteresis) adds its force there
and its states' laws, and so does each yielding story of the NS (on its drift, K reduced to
the law's alpha k); such a structure is integrated by RK4 at :data:`HYSTERETIC_SUBSTEPS` steps per sample, the same
ground acceleration linear between samples (halving the step changes its floors by far
less than 0.1 % of their peak: test_nonlinear_specimens).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
from rths_msgs_py.compiled import copy_into, kernel, kernel_array
from rths_msgs_py.hysteresis import (BILINEAR, LAW_STATES, MR_COMMAND, MR_DAMPER, Bilinear,
                                     BoucWen, MRDamper, law_rates, padded_schedules,
                                     scheduled_voltage)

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
    #: a hysteretic restoring force at DOF 0 beside K's (None: linear)
    hysteresis: BoucWen | MRDamper | None = None


#: RK4 steps per sample of a reference with a hysteretic part: at 1024 Hz the floors of
#: both nonlinear cases under El Centro within 2e-7 of their peak of the same ODE at 64
#: steps (4 gave 6e-7, but 1.2e-6 against solve_ivp over the yielding frame's first 10 s;
#: 16, which it took before, 4e-8 at twice the cost)
HYSTERETIC_SUBSTEPS = 8


@dataclass(frozen=True)
class ReferenceStructure:
    name: str
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    iota: np.ndarray
    dof_names: tuple[str, ...]
    #: (d, law) of each hysteretic restoring force: it acts on the deformation d . x (d a
    #: tuple, one entry per DOF) and pushes the DOFs by d times its force
    hysteretic: tuple[tuple[tuple[float, ...], BoucWen | Bilinear | MRDamper], ...] = ()
    #: each physical part, its DOFs here (its DOF 0, the interface, first) and the index of
    #: its law in ``hysteretic`` (-1: none)
    parts: tuple[tuple[PhysicalPart, tuple[int, ...], int], ...] = ()

    def part_forces(self, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                    law_forces: np.ndarray) -> np.ndarray:
        """The force each physical part exerts on its interface DOF (N), (samples, parts),
        from one structure's response (samples, DOFs; relative to the ground, which the rig
        is: its lab floor does not move) and its laws' forces: the part's row 0 of
        M a + C v + K x over its DOFs, plus its law's force. What the rig's load cell reads
        of it."""
        out = np.zeros((x.shape[0], len(self.parts)))
        for p, (part, dofs, law) in enumerate(self.parts):
            index = list(dofs)
            out[:, p] = a[:, index] @ part.M[0] + v[:, index] @ part.C[0] + \
                x[:, index] @ part.K[0]
            if law >= 0:
                out[:, p] += law_forces[:, law]
        return out


@dataclass(frozen=True)
class ReferenceHistory:
    """Structures' responses at every sample, relative to the ground: displacement (m),
    velocity (m/s), acceleration (m/s^2), (structures, samples, DOFs), and each hysteretic
    law's force (N, in the order of ``ReferenceStructure.hysteretic``), (structures,
    samples, laws)."""

    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    law_forces: np.ndarray


def assemble_reference(ns: Substructure, parts: Sequence[PhysicalPart]) -> ReferenceStructure:
    """NS DOFs first, then each part's own DOFs; a part's DOF 0 merges with its interface."""
    n = ns.n_dofs + sum(p.M.shape[0] - 1 for p in parts)
    M, C, K = (np.zeros((n, n)) for _ in range(3))
    M[:ns.n_dofs, :ns.n_dofs], C[:ns.n_dofs, :ns.n_dofs] = ns.M, ns.C
    K[:ns.n_dofs, :ns.n_dofs] = ns.K
    names = list(ns.dof_names)
    iota = np.concatenate([ns.iota, np.ones(n - ns.n_dofs)])
    start = ns.n_dofs
    hysteretic, placed = [], []
    for story in ns.yielding:  # K keeps the law's alpha k, the law the rest
        d = np.zeros(n)
        d[:ns.n_dofs] = story.direction(ns.n_dofs)
        law = story.law
        K -= (1.0 - law.post_yield_ratio) * law.stiffness * np.outer(d, d)
        hysteretic.append((tuple(d), law))
    for part in parts:
        p = part.M.shape[0]
        if len(part.dof_names) != p - 1:
            raise ValueError(f'a physical part with {p} DOFs needs {p - 1} DOF names, got '
                             f'{part.dof_names}')
        index = [part.interface_dof] + list(range(start, start + p - 1))
        for total, own in ((M, part.M), (C, part.C), (K, part.K)):
            total[np.ix_(index, index)] += own
        law = -1
        if part.hysteresis is not None:
            law = len(hysteretic)
            hysteretic.append((tuple(float(i == part.interface_dof) for i in range(n)),
                               part.hysteresis))
        placed.append((part, tuple(index), law))
        names += part.dof_names
        start += p - 1
    return ReferenceStructure(f'{ns.name} (reference)', M, C, K, iota, tuple(names),
                              tuple(hysteretic), tuple(placed))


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
    history = simulate_history(refs, ag, dt)
    return history.displacement, history.velocity


def simulate_history(refs: Sequence[ReferenceStructure], ag: np.ndarray,
                     dt: float) -> ReferenceHistory:
    """:func:`simulate_references` with the accelerations and the laws' forces."""
    ag = np.asarray(ag, dtype=float)
    if any(ref.hysteretic for ref in refs):
        return _hysteretic_history(refs, ag, dt, HYSTERETIC_SUBSTEPS)
    x, v = _linear_response(refs, ag, dt)
    a = np.empty_like(x)
    for b, ref in enumerate(refs):  # from the equation of motion at each sample
        a[b] = -np.linalg.solve(ref.M, (x[b] @ ref.K.T + v[b] @ ref.C.T).T).T \
            - np.outer(ag, ref.iota)
    return ReferenceHistory(x, v, a, np.zeros((len(refs), len(ag), 0)))


def _linear_response(refs: Sequence[ReferenceStructure], ag: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact (first-order-hold) response of linear structures."""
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


#: the most parameters a law takes
LAW_PARAMETERS = 13


def simulate_hysteretic(refs: Sequence[ReferenceStructure], ag: np.ndarray, dt: float,
                        substeps: int = HYSTERETIC_SUBSTEPS) -> tuple[np.ndarray, np.ndarray]:
    """:func:`simulate_references` of structures with hysteretic parts (the same DOFs and
    laws in each): RK4 at ``substeps`` steps per sample of ``ag`` (m/s^2, linear between
    samples), from rest (an MR damper's coil at its voltage); arrays (structures,
    n_samples, n_dofs)."""
    history = _hysteretic_history(refs, ag, dt, substeps)
    return history.displacement, history.velocity


def _hysteretic_history(refs: Sequence[ReferenceStructure], ag: np.ndarray, dt: float,
                        substeps: int) -> ReferenceHistory:
    shapes = {tuple((d, law.kind) for d, law in ref.hysteretic) for ref in refs}
    if len(shapes) != 1:
        raise ValueError('the structures simulated together must have the same hysteretic '
                         'parts')
    parts = shapes.pop()
    n, h = refs[0].M.shape[0], len(parts)
    kinds = np.array([kind for _, kind in parts], dtype=np.int64)
    sizes = [LAW_STATES[kind] for kind in kinds]
    offsets = np.array(np.cumsum([0] + sizes[:-1]) + 2 * n, dtype=np.int64)
    minv = [np.linalg.inv(ref.M) for ref in refs]
    stiffness = np.array([mi @ ref.K for mi, ref in zip(minv, refs)])
    damping = np.array([mi @ ref.C for mi, ref in zip(minv, refs)])
    # the force in N per unit of each law's own (zeta's (1 - alpha) k x_y; an MR damper's is N)
    scales = np.array([[1.0 if law.kind == MR_DAMPER else law.hysteretic_force
                        for _, law in ref.hysteretic] for ref in refs]).reshape(len(refs), h)
    directions = np.array([d for d, _ in parts], dtype=float).reshape(h, n)
    # M^-1 times each force's direction, per unit of the law's own
    pushes = np.array([[mi @ d * scale for d, scale in zip(directions, row)]
                       for mi, row in zip(minv, scales)]).reshape(len(refs), h, n)
    laws = np.zeros((len(refs), h, LAW_PARAMETERS))
    start = np.zeros((len(refs), 2 * n + sum(sizes)))
    # an MR damper's command schedule (MRDamper.schedule), per structure and law
    schedules = padded_schedules(
        [law.schedule() if kinds[j] == MR_DAMPER else np.zeros((1, 2))
         for ref in refs for j, (_, law) in enumerate(ref.hysteretic)])
    schedules = schedules.reshape(len(refs), h, *schedules.shape[1:])
    for b, ref in enumerate(refs):
        for j, (_, law) in enumerate(ref.hysteretic):
            values = law.parameters()
            laws[b, j, :len(values)] = values
            if kinds[j] == MR_DAMPER:  # the coil energized before the test
                start[b, offsets[j] + 2] = law.voltage
    iota = np.array([ref.iota for ref in refs], dtype=float)
    ag = kernel_array(np.asarray(ag, dtype=float))
    x, v, a = (np.zeros((len(refs), len(ag), n)) for _ in range(3))
    forces = np.zeros((len(refs), len(ag), h))
    _SIMULATE_HYSTERETIC(stiffness, damping, pushes, directions, kinds, offsets, laws, scales,
                         iota, ag, float(dt), int(substeps), x, v, a, forces, start,
                         np.zeros((5, start.shape[1])), np.zeros(h), schedules)
    return ReferenceHistory(x, v, a, forces)


def _hysteretic_rate(stiffness: np.ndarray, damping: np.ndarray, pushes: np.ndarray,
                     directions: np.ndarray, kinds: np.ndarray, offsets: np.ndarray,
                     laws: np.ndarray, scales: np.ndarray, iota: np.ndarray, b: int,
                     z: np.ndarray, a_g: float, out: np.ndarray, forces: np.ndarray) -> None:
    """dz/dt of structure ``b``, z = [x, v, each law's states]: x' = v, v' = -M^-1 (C v +
    K x + d f of each law's force f) - iota a_g, each law's states by their rates on its
    deformation d . x and its rate d . v; each law's force f (N) into ``forces``."""
    n, h = stiffness.shape[1], directions.shape[0]
    for i in range(n):
        out[i] = z[n + i]
        total = -iota[b, i] * a_g
        for j in range(n):
            total -= stiffness[b, i, j] * z[j] + damping[b, i, j] * z[n + j]
        out[n + i] = total
    for j in range(h):
        law, first = laws[b, j], offsets[j]
        deformation, rate = 0.0, 0.0
        for i in range(n):
            deformation += directions[j, i] * z[i]
            rate += directions[j, i] * z[n + i]
        # zeta for a yielding spring (the push holds (1 - alpha) k x_y), N for a damper
        force = law_rates(kinds[j], deformation, rate, z, first, law, out)
        forces[j] = scales[b, j] * force
        for i in range(n):
            out[n + i] -= pushes[b, j, i] * force


_HYSTERETIC_RATE = kernel(_hysteretic_rate)


def _simulate_hysteretic(stiffness: np.ndarray, damping: np.ndarray, pushes: np.ndarray,
                         directions: np.ndarray, kinds: np.ndarray, offsets: np.ndarray,
                         laws: np.ndarray, scales: np.ndarray, iota: np.ndarray,
                         ag: np.ndarray, dt: float, substeps: int, x: np.ndarray,
                         v: np.ndarray, a: np.ndarray, forces: np.ndarray, start: np.ndarray,
                         work: np.ndarray, scratch: np.ndarray, schedules: np.ndarray) -> None:
    """simulate_hysteretic's loop: RK4 per structure and sample from ``start`` (structures,
    states), the ground acceleration interpolated linearly at each stage; at each sample
    the displacement, velocity, acceleration (relative) and the laws' forces; ``work`` (5,
    states): four stages and a trial state; ``scratch`` (laws,) the stages' forces;
    ``schedules`` (structures, laws, rows, 2) an MR damper's commands, each held from the
    sample at or after its time over the sample's interval, as the plant holds it."""
    structures, n = stiffness.shape[0], stiffness.shape[1]
    states = work.shape[1]
    k1, k2, k3, k4, trial = work[0], work[1], work[2], work[3], work[4]
    step = dt / substeps
    for b in range(structures):
        z = start[b]
        _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws, scales,
                         iota, b, z, ag[0], k1, forces[b, 0])
        for i in range(n):
            a[b, 0, i] = k1[n + i]
        for k in range(ag.shape[0] - 1):
            if schedules.shape[2] > 1:
                for j in range(kinds.shape[0]):
                    if kinds[j] == MR_DAMPER:
                        laws[b, j, MR_COMMAND] = scheduled_voltage(schedules[b, j], k * dt)
            slope = (ag[k + 1] - ag[k]) / substeps
            for s in range(substeps):
                a0 = ag[k] + slope * s
                _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws,
                                 scales, iota, b, z, a0, k1, scratch)
                for i in range(states):
                    trial[i] = z[i] + 0.5 * step * k1[i]
                _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws,
                                 scales, iota, b, trial, a0 + 0.5 * slope, k2, scratch)
                for i in range(states):
                    trial[i] = z[i] + 0.5 * step * k2[i]
                _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws,
                                 scales, iota, b, trial, a0 + 0.5 * slope, k3, scratch)
                for i in range(states):
                    trial[i] = z[i] + step * k3[i]
                _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws,
                                 scales, iota, b, trial, a0 + slope, k4, scratch)
                for i in range(states):
                    z[i] += step / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                for j in range(kinds.shape[0]):  # a stage may overshoot the yield surface
                    if kinds[j] == BILINEAR:
                        z[offsets[j]] = min(1.0, max(-1.0, z[offsets[j]]))
            _HYSTERETIC_RATE(stiffness, damping, pushes, directions, kinds, offsets, laws,
                             scales, iota, b, z, ag[k + 1], k1, forces[b, k + 1])
            for i in range(n):
                x[b, k + 1, i] = z[i]
                v[b, k + 1, i] = z[n + i]
                a[b, k + 1, i] = k1[n + i]


_SIMULATE_HYSTERETIC = kernel(_simulate_hysteretic)


#: s, the longest RK4 step of :class:`PrescribedPart`: the MR damper's internal dynamics
#: ((alpha A + k0) / (c0 + c1), about 1650 1/s at 2.25 V) leave RK4 stable below 1.7 ms
PRESCRIBED_RK4_STEP = 1.0 / 2048


class PrescribedPart:
    """A physical part driven at its DOF 0 by a prescribed motion (relative to the ground),
    for a reference whose NS is not matrices (an OpenSees model, coupled at a fine step:
    :func:`rths_numerical.opensees.coupled_reference`). Its other DOFs, every mass
    accelerated by the ground, and its law's states are integrated by RK4 over each step,
    the interface motion and the ground acceleration linear in between:

        M_ii x_i'' + C_ii x_i' + K_ii x_i = -C_i0 x_0' - K_i0 x_0 - M_ii 1 a_g,

    and :meth:`force` is what it exerts on DOF 0 besides the inertia of DOF 0's own mass
    (``interface_mass``, kg, which the NS carries): row 0 of C x' + K x plus its law's force
    (N). A part whose mass matrix couples DOF 0 with the others is refused."""

    def __init__(self, part: PhysicalPart) -> None:
        M, C, K = (np.atleast_2d(np.asarray(q, float)) for q in (part.M, part.C, part.K))
        if np.any(M[0, 1:]) or np.any(M[1:, 0]):
            raise ValueError('a physical part whose mass matrix couples its interface DOF '
                             'with its others has no prescribed-motion form here')
        self.interface_mass = float(M[0, 0])
        self._n = M.shape[0] - 1
        self._m_inverse = np.linalg.inv(M[1:, 1:]) if self._n else np.zeros((0, 0))
        self._row_c, self._row_k = C[0], K[0]
        self._c, self._k = C[1:], K[1:]
        self._law = part.hysteresis
        self._kind = 0 if self._law is None else self._law.kind
        self._parameters = np.zeros(0) if self._law is None else \
            kernel_array(self._law.parameters())
        self._scale = 1.0 if self._kind in (0, MR_DAMPER) else self._law.hysteretic_force
        self._schedule = self._law.schedule() if self._kind == MR_DAMPER else None
        states = LAW_STATES.get(self._kind, 0)
        self.state = np.zeros(2 * self._n + states)   # [x_i, v_i, the law's states]
        self._rates = np.empty_like(self.state)   # what force() computes and does not keep
        if self._kind == MR_DAMPER:   # the coil energized before the test
            self.state[2 * self._n + 2] = self._law.voltage

    def _law_force(self, s: np.ndarray, x0: float, v0: float, t: float,
                   out: np.ndarray) -> float:
        """The law's force (N) at state ``s`` and the interface's x_0, x_0'; its states'
        rates into ``out``."""
        if self._law is None:
            return 0.0
        if self._kind == MR_DAMPER:
            self._parameters[MR_COMMAND] = scheduled_voltage(self._schedule, t)
        return self._scale * law_rates(self._kind, x0, v0, s, 2 * self._n, self._parameters,
                                       out)

    def _rate(self, s: np.ndarray, x0: float, v0: float, ag: float, t: float) -> np.ndarray:
        n = self._n
        out = np.empty_like(s)
        x = np.concatenate(([x0], s[:n]))
        v = np.concatenate(([v0], s[n:2 * n]))
        out[:n] = s[n:2 * n]
        out[n:2 * n] = self._m_inverse @ (-self._c @ v - self._k @ x) - ag
        self._law_force(s, x0, v0, t, out)
        return out

    def force(self, x0: float, v0: float, t: float) -> float:
        """The part's force on DOF 0 (N) at its current state and the interface's x_0 (m),
        x_0' (m/s) at time ``t`` (s)."""
        n, s = self._n, self.state
        x = np.concatenate(([x0], s[:n]))
        v = np.concatenate(([v0], s[n:2 * n]))
        return float(self._row_c @ v + self._row_k @ x
                     + self._law_force(s, x0, v0, t, self._rates))

    def advance(self, t: float, h: float, start: tuple[float, float, float],
                end: tuple[float, float, float]) -> None:
        """Over ``h`` (s) from ``t``, the interface (x_0, x_0', a_g) going linearly from
        ``start`` to ``end``: RK4 in steps of at most :data:`PRESCRIBED_RK4_STEP`."""
        if not self.state.size:
            return
        steps = max(1, int(np.ceil(h / PRESCRIBED_RK4_STEP - 1e-9)))
        step = h / steps
        a, b = np.asarray(start, float), np.asarray(end, float)
        s = self.state
        for i in range(steps):
            here, mid, there = (a + (b - a) * (i + f) / steps for f in (0.0, 0.5, 1.0))
            k1 = self._rate(s, *here, t)
            k2 = self._rate(s + 0.5 * step * k1, *mid, t)
            k3 = self._rate(s + 0.5 * step * k2, *mid, t)
            k4 = self._rate(s + step * k3, *there, t)
            s = s + step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self.state = s

    @property
    def displacement(self) -> np.ndarray:
        """The part's own DOFs' displacement (m, relative to the ground)."""
        return self.state[:self._n].copy()
