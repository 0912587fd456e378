"""Hysteretic restoring forces, the laws a plant's specimen and a reference structure (and
yielding numerical stories) share: the Bouc-Wen model (Wen 1976), the bilinear spring with
kinematic hardening, and the MR damper of Spencer et al. (1997). Plain numbers, SI; each
rate law is a compiled kernel the integrators call per stage."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rths_msgs_py.compiled import kernel

#: a law's kind where a kernel takes it (its class's ``kind``; 0 where there is none)
BOUC_WEN, MR_DAMPER, BILINEAR = 1, 2, 3
#: the states each kind of law adds to an ODE's (zeta; the MR damper's y, z and coil u)
LAW_STATES = {BOUC_WEN: 1, MR_DAMPER: 3, BILINEAR: 1}
#: where an MR damper's command (V) is in its parameters(): a stepper with a schedule sets it
MR_COMMAND = 12


@dataclass(frozen=True)
class _YieldingSpring:
    """What :class:`BoucWen` and :class:`Bilinear` share: the initial stiffness k (N/m), the
    yield displacement x_y (m) and the post-yield stiffness ratio alpha, split alike (K holds
    alpha k, the law (1 - alpha) k x_y zeta)."""

    stiffness: float
    yield_displacement: float
    post_yield_ratio: float

    def _check(self, label: str, checks: dict[str, bool], ranges: str) -> None:
        """Each shared range, then ``checks``; the first out of range is named."""
        checks = {'stiffness': self.stiffness > 0,
                  'yield_displacement': self.yield_displacement > 0,
                  'post_yield_ratio': 0 <= self.post_yield_ratio < 1, **checks}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f'{label}: {name} = {getattr(self, name)} is out of range '
                                 f'({ranges})')

    @property
    def hysteretic_force(self) -> float:
        """N per unit of zeta: (1 - alpha) k x_y."""
        return (1.0 - self.post_yield_ratio) * self.stiffness * self.yield_displacement


@dataclass(frozen=True)
class BoucWen(_YieldingSpring):
    """The hysteretic part of a restoring force on a specimen's DOF 0 (Wen 1976):

        r = alpha k x + (1 - alpha) k x_y zeta,
        zeta' = (A x' - beta |x'| |zeta|^(n-1) zeta - gamma x' |zeta|^n) / x_y

    k the initial stiffness (N/m), x_y the yield displacement (m), alpha the post-yield
    stiffness ratio, zeta dimensionless (with A = 1 and beta + gamma = 1 it stays within
    +-1: the yield force is k x_y for alpha = 0; a larger n yields more sharply, the
    elastic-perfectly-plastic spring in the limit). The specimen's K holds alpha k; this
    the rest, stepped by :func:`bouc_wen_rate`."""

    kind: ClassVar[int] = BOUC_WEN

    a: float = 1.0
    beta: float = 0.5
    gamma: float = 0.5
    exponent: float = 2.0

    def __post_init__(self) -> None:
        self._check('bouc_wen', {'exponent': self.exponent >= 1, 'a': self.a > 0,
                                 'beta': self.beta + self.gamma > 0},
                    'stiffness, yield_displacement, a > 0; 0 <= post_yield_ratio < 1; '
                    'exponent >= 1; beta + gamma > 0')

    def parameters(self) -> np.ndarray:
        """[A, beta, gamma, n, x_y]: what :func:`bouc_wen_rate` takes after zeta and x'."""
        return np.array([self.a, self.beta, self.gamma, self.exponent,
                         self.yield_displacement])


@kernel
def bouc_wen_rate(zeta: float, velocity: float, a: float, beta: float, gamma: float,
                  n: float, x_y: float) -> float:
    """zeta' (1/s) of :class:`BoucWen` at ``zeta`` and the DOF's velocity (m/s)."""
    size = abs(zeta)
    # |zeta|^(n-1) once, by a product for the usual n = 2 (a power is a libm call, and the
    # batch steps this law some 100 times per step and run)
    lower = size if n == 2.0 else size ** (n - 1.0)
    return (a * velocity - beta * abs(velocity) * lower * zeta
            - gamma * velocity * lower * size) / x_y


@dataclass(frozen=True)
class Bilinear(_YieldingSpring):
    """A bilinear restoring force with kinematic hardening: the elastic-perfectly-plastic
    spring of stiffness (1 - alpha) k and yield displacement x_y beside the linear alpha k,

        r = alpha k x + (1 - alpha) k x_y zeta,
        zeta' = x' / x_y, held at +-1 while the motion pushes it beyond,

    the limit of :class:`BoucWen` for a large exponent, as its K and hysteretic force share
    the same split (K holds alpha k)."""

    kind: ClassVar[int] = BILINEAR

    def __post_init__(self) -> None:
        self._check('bilinear', {}, 'stiffness, yield_displacement > 0; 0 <= '
                    'post_yield_ratio < 1')

    def parameters(self) -> np.ndarray:
        """[0, 0, 0, 0, x_y]: x_y where :meth:`BoucWen.parameters` has it."""
        return np.array([0.0, 0.0, 0.0, 0.0, self.yield_displacement])


@kernel
def bilinear_rate(zeta: float, velocity: float, x_y: float) -> float:
    """zeta' (1/s) of :class:`Bilinear`: x' / x_y, nothing while at the yield surface and
    pushed beyond it."""
    if (zeta >= 1.0 and velocity > 0.0) or (zeta <= -1.0 and velocity < 0.0):
        return 0.0
    return velocity / x_y


#: the largest deformation of one RK4 step of a Bouc-Wen law in :func:`hysteretic_step`,
#: as a fraction of its x_y
INCREMENT_FRACTION = 0.05


@kernel
def hysteretic_step(kind: int, zeta: float, increment: float, p: np.ndarray) -> float:
    """zeta after a deformation ``increment`` (m) from ``zeta``, the deformation linear in
    between (both laws are rate independent, so time does not enter): a bilinear's exactly
    (zeta + increment / x_y, clipped to +-1), a Bouc-Wen's by RK4 in the deformation, in
    steps of at most :data:`INCREMENT_FRACTION` of x_y; ``p`` the law's ``parameters()``.
    A loop step's drift is mostly one such step (El Centro x0.4 on the yielding frame: 0.03
    x_y at most at 1024 Hz): a whole NS run with eight RK4 steps per increment moved the
    floors by 1e-7 of their peak, where CR's own error is 1e-3, and the four it took before
    were half of the yielding frame's batch."""
    if kind == BILINEAR:
        return min(1.0, max(-1.0, zeta + increment / p[4]))
    steps = 1 + int(abs(increment) / (INCREMENT_FRACTION * p[4]))
    h = increment / steps
    for _ in range(steps):
        k1 = bouc_wen_rate(zeta, h, p[0], p[1], p[2], p[3], p[4])
        k2 = bouc_wen_rate(zeta + 0.5 * k1, h, p[0], p[1], p[2], p[3], p[4])
        k3 = bouc_wen_rate(zeta + 0.5 * k2, h, p[0], p[1], p[2], p[3], p[4])
        k4 = bouc_wen_rate(zeta + k3, h, p[0], p[1], p[2], p[3], p[4])
        zeta += (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
    return zeta


@kernel
def hysteretic_history(kind: int, deformation: np.ndarray, p: np.ndarray,
                       zeta: np.ndarray) -> None:
    """zeta along a ``deformation`` history (m, from rest: zeta 0 before its first sample)
    into ``zeta``, the law stepped over each sample's increment by :func:`hysteretic_step`,
    as the NS steps a yielding story."""
    state, last = 0.0, 0.0
    for k in range(deformation.shape[0]):
        state = hysteretic_step(kind, state, deformation[k] - last, p)
        last = deformation[k]
        zeta[k] = state


@dataclass(frozen=True)
class MRDamper:
    """A magnetorheological damper, the phenomenological model of Spencer, Dyke, Sain and
    Carlson (1997), "Phenomenological model for magnetorheological dampers", J. Eng. Mech.
    123(3), 230-238 (its Bouc-Wen element in series with the dashpot c1, the accumulator's
    spring k1 in parallel):

        F  = c1 y' + k1 (x - x0)
        y' = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1)
        z' = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y')
        alpha = alpha_a + alpha_b u,  c1 = c1a + c1b u,  c0 = c0a + c0b u
        u' = -eta (u - v)              (the coil's first-order lag; v the command, V)

    Defaults: the paper's identified parameters (0-2.25 V damper), in SI: c0a 21.0 N s/cm,
    c0b 3.50 N s/(cm V), k0 46.9 N/cm, c1a 283 N s/cm, c1b 2.95 N s/(cm V), alpha_a 140 N/cm,
    alpha_b 695 N/(cm V), gamma = beta = 363 cm^-2, A 301, n 2, eta 190 1/s. k1 (5.00 N/cm)
    is the specimen's linear spring (its ``stiffness``); the accumulator's preload k1 x0 is a
    constant force a zeroed load cell does not read, left out. The command v is ``voltage``
    (0: passive-off, 2.25 V: passive-on), or a staircase from it: ``voltage_schedule``, flat
    (t1, v1, t2, v2, ...), v_i from t_i (s, increasing) on (:meth:`schedule`,
    :func:`scheduled_voltage`). Stepped by :func:`mr_damper_rates`."""

    kind: ClassVar[int] = MR_DAMPER

    c0a: float = 2100.0       # N s/m
    c0b: float = 350.0        # N s/(m V)
    k0: float = 4690.0        # N/m
    c1a: float = 28300.0      # N s/m
    c1b: float = 295.0        # N s/(m V)
    alpha_a: float = 14000.0  # N/m
    alpha_b: float = 69500.0  # N/(m V)
    gamma: float = 3.63e6     # 1/m^2
    beta: float = 3.63e6      # 1/m^2
    a: float = 301.0
    exponent: float = 2.0
    eta: float = 190.0        # 1/s
    voltage: float = 0.0      # V
    voltage_schedule: tuple[float, ...] = ()  # (s, V) pairs, flat

    def __post_init__(self) -> None:
        pairs = self.voltage_schedule
        times, volts = pairs[0::2], pairs[1::2]
        if len(pairs) % 2 or not all(np.isfinite(pairs)) or any(t < 0 for t in times) or \
                any(b <= a for a, b in zip(times, times[1:])) or any(v < 0 for v in volts):
            raise ValueError(f'mr_damper: voltage_schedule = {list(pairs)} must be [time (s), '
                             'voltage (V)] pairs, times >= 0 and increasing, voltages >= 0')
        positive = ('c0a', 'c1a', 'eta', 'a')
        non_negative = ('c0b', 'k0', 'c1b', 'alpha_a', 'alpha_b', 'gamma', 'beta', 'voltage')
        for name in positive + non_negative:
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0 or (name in positive and value == 0):
                raise ValueError(f'mr_damper: {name} = {value} must be '
                                 f'{"positive" if name in positive else ">= 0"}')
        if self.exponent < 1:
            raise ValueError(f'mr_damper: exponent = {self.exponent} must be >= 1')

    def schedule(self) -> np.ndarray:
        """The command as rows [from time (s), V]: (0, ``voltage``), then the schedule's."""
        return np.array([0.0, self.voltage, *self.voltage_schedule]).reshape(-1, 2)

    @property
    def voltages(self) -> tuple[float, ...]:
        """Every command voltage the damper sees (V)."""
        return (self.voltage, *self.voltage_schedule[1::2])

    def parameters(self) -> np.ndarray:
        """The 13 numbers :func:`mr_damper_rates` takes, in its order (the command: the
        starting ``voltage``; a stepper with a schedule sets it each step)."""
        return np.array([self.c0a, self.c0b, self.k0, self.c1a, self.c1b, self.alpha_a,
                         self.alpha_b, self.gamma, self.beta, self.a, self.exponent, self.eta,
                         self.voltage])

    def small_motion(self, voltage: float | None = None) -> tuple[np.ndarray, float]:
        """About rest at ``voltage`` (V; None: its starting one) (u = v, |z| small: z' = A
        (x' - y'), so z = A (x - y) from rest; z - A (x - y) would be a mode of its own at
        s = 0, the damper's offset, not an instability): y' = row . [x, x', y] and the
        force c1 y', returned as (row (3,), c1): the linear damper a stability check sees."""
        u = self.voltage if voltage is None else voltage
        alpha, c0, c1 = self.alpha_a + self.alpha_b * u, self.c0a + self.c0b * u, \
            self.c1a + self.c1b * u
        spring = alpha * self.a + self.k0
        return np.array([spring, c0, -spring]) / (c0 + c1), c1


def padded_schedules(schedules: list[np.ndarray]) -> np.ndarray:
    """Staircase schedules (each (rows, 2), :meth:`MRDamper.schedule`) as one array
    (schedules, rows, 2), the shorter ones padded with rows at infinity holding their last
    voltage, for :func:`scheduled_voltage`."""
    rows = max([len(s) for s in schedules], default=1)
    out = np.zeros((len(schedules), rows, 2))
    for i, schedule in enumerate(schedules):
        out[i, :len(schedule)] = schedule
        out[i, len(schedule):] = [np.inf, schedule[-1, 1]]
    return out


@kernel
def scheduled_voltage(schedule: np.ndarray, t: float) -> float:
    """The command (V) at ``t`` (s) of a staircase ``schedule`` (rows [from time (s), V],
    times increasing, the first 0: :meth:`MRDamper.schedule`)."""
    v = schedule[0, 1]
    for i in range(1, schedule.shape[0]):
        if t < schedule[i, 0] - 1e-12:
            break
        v = schedule[i, 1]
    return v


@kernel
def mr_damper_rates(x: float, v: float, y: float, z: float, u: float,
                    p: np.ndarray) -> tuple[float, float, float, float]:
    """(y', z', u', F - k1 x) of :class:`MRDamper` at the rod's x (m) and x' (m/s), the
    internal y (m), z (m) and the coil's u (V); ``p`` its :meth:`MRDamper.parameters`."""
    alpha, c0, c1 = p[5] + p[6] * u, p[0] + p[1] * u, p[3] + p[4] * u
    dy = (alpha * z + c0 * v + p[2] * (x - y)) / (c0 + c1)
    rel = v - dy
    size = abs(z)
    lower = size if p[10] == 2.0 else size ** (p[10] - 1.0)  # as in bouc_wen_rate
    dz = -p[7] * abs(rel) * z * lower - p[8] * rel * lower * size + p[9] * rel
    return dy, dz, -p[11] * (u - p[MR_COMMAND]), c1 * dy


@kernel
def law_rates(kind: int, deformation: float, rate: float, z: np.ndarray, first: int,
              p: np.ndarray, out: np.ndarray) -> float:
    """One law of ``kind`` in an ODE whose states are ``z`` (its own from ``first``, as
    :data:`LAW_STATES` counts them): its states' rates into ``out`` at the same places, at
    its deformation (m) and that's rate (m/s); returns its force in its own unit: zeta for
    the yielding springs (the force is that times their ``hysteretic_force``), N for the MR
    damper (less its accumulator's k1 x, which the structure's K holds). ``p`` the law's
    ``parameters()``, an MR damper's with its command (V) at :data:`MR_COMMAND`."""
    if kind == BOUC_WEN:
        out[first] = bouc_wen_rate(z[first], rate, p[0], p[1], p[2], p[3], p[4])
        return z[first]
    if kind == BILINEAR:
        out[first] = bilinear_rate(z[first], rate, p[4])
        return z[first]
    dy, dz, du, force = mr_damper_rates(deformation, rate, z[first], z[first + 1],
                                        z[first + 2], p)
    out[first], out[first + 1], out[first + 2] = dy, dz, du
    return force
