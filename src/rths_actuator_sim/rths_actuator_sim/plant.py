"""The servo-hydraulic actuator of the RTHS benchmark (Silva et al. 2020) with its specimen.

Blocks of the benchmark (method.md section 4), as time-domain equations. States
z = [q, q', F, x, x', (specimen internal DOFs: positions, then velocities), (a hysteretic
specimen's own states, rths_msgs_py.hysteresis: a Bouc-Wen's zeta, an MR damper's y, z, u)]:

    e     = gain u - x                         (inner displacement loop, unit feedback)
    q''   = a1 beta0 e - beta1 q' - beta2 q    (servo-valve, G_s)
    F'    = phi(q, F) q - a3 F - a2 x'         (actuator chamber with CSI, G_a and a2 s)
    m_r x'' = F - f_spec                       (specimen DOF the rod drives, G_x)

phi = 1 in the linear benchmark; the optional servo-valve nonlinearity uses the orifice law
phi = sqrt(max(0, 1 - sign(q) F / F_supply)). In the linear case command -> displacement is

    G = gain G_s G_0 / (1 + G_s G_0),   G_0 = G_a G_x / (1 + G_a G_x a2 s)

(fifth order for the spring-mass-damper specimen, seventh for the base-excited story), a
model richer than the third-order one a compensator identifies. The linear plant is
discretized exactly (zero-order hold on u); the nonlinear one by RK4 sub-steps.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
import scipy.signal
from rths_msgs_py.hysteresis import BOUC_WEN, LAW_STATES

from rths_actuator_sim.specimens import Specimen


@dataclass(frozen=True)
class ServoHydraulicParameters:
    """Benchmark servo-hydraulic parameters, SI (Silva et al. 2020, table of method.md)."""

    a1_beta0: float = 2.1283e13
    a2: float = 4.2297e6
    a3: float = 3.3
    beta1: float = 425.0
    beta2: float = 9.9976e4
    #: on the command ahead of the inner loop (e = gain u - x): the plant's static gain
    gain: float = 1.0261

    #: Standard deviations of the benchmark's perturbed plants.
    STD = {'a3': 1.3, 'beta1': 3.3, 'beta2': 3.3e3}

    def perturbed(self, rng: np.random.Generator) -> ServoHydraulicParameters:
        """Draw a3, beta1, beta2 independently from normals around these values."""
        return replace(self, **{k: float(rng.normal(getattr(self, k), s))
                                for k, s in self.STD.items()})


class ServoHydraulicPlant:
    """The model of one channel, command u (m) -> rod displacement x (m) and measured
    specimen force (N): continuous (A, B), its exact ZOH discretization at dt (Ad, Bd) and the
    load cell's row. :class:`rths_actuator_sim.actuator.ActuatorBank` steps it (RK4
    sub-steps when the valve law is on)."""

    def __init__(self, params: ServoHydraulicParameters, specimen: Specimen, dt: float,
                 valve_supply_force: float | None = None, substeps: int = 4) -> None:
        if not dt > 0:
            raise ValueError(f'dt must be positive, got {dt}')
        self.params = params
        self.specimen = specimen
        self.dt = dt
        self.valve_supply_force = valve_supply_force
        self.substeps = substeps
        self.A, self.B = self._continuous()
        n = self.A.shape[0]
        # Exact ZOH discretization: expm([[A, B], [0, 0]] dt).
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n], aug[:n, n] = self.A, self.B
        phi = scipy.linalg.expm(aug * dt)
        self.Ad, self.Bd = phi[:n, :n], phi[:n, n]

    # state layout
    Q, QD, F, X = 0, 1, 2, 3

    @property
    def law_state(self) -> int | None:
        """The state index of a hysteretic specimen's first state of its own (Bouc-Wen: its
        zeta; MR damper: y, z, the coil's u), after the DOFs', else None."""
        return 3 + 2 * self.specimen.n_dofs if self.specimen.hysteresis is not None else None

    @property
    def law_kind(self) -> int:
        """The specimen's law's kind (rths_msgs_py.hysteresis; 0: a linear specimen)."""
        law = self.specimen.hysteresis
        return 0 if law is None else law.kind

    def _continuous(self) -> tuple[np.ndarray, np.ndarray]:
        p, sp = self.params, self.specimen
        nd = sp.n_dofs  # specimen DOFs, the rod first
        law = sp.hysteresis
        n = 3 + 2 * nd + (LAW_STATES[law.kind] if law is not None else 0)
        A = np.zeros((n, n))
        B = np.zeros(n)
        pos, vel = slice(3, 3 + nd), slice(3 + nd, 3 + 2 * nd)
        X, V = 3, 3 + nd
        A[0, 1] = 1.0
        A[1, 0], A[1, 1], A[1, X] = -p.beta2, -p.beta1, -p.a1_beta0
        B[1] = p.a1_beta0 * p.gain
        A[2, 0], A[2, 2], A[2, V] = 1.0, -p.a3, -p.a2
        Minv = np.linalg.inv(sp.M)
        A[pos, vel] = np.eye(nd)
        A[vel, pos] = -Minv @ sp.K
        A[vel, vel] = -Minv @ sp.C
        A[vel, 2] = Minv[:, 0]  # actuator force drives the rod DOF
        if self.law_kind == BOUC_WEN:  # r's hysteretic part on DOF 0, linear in zeta
            zeta = self.law_state
            A[vel, zeta] = -Minv[:, 0] * law.hysteretic_force
            # zeta's row linearized at rest (zeta = 0); the bank integrates its own law
            A[zeta, V] = law.a / law.yield_displacement
        # an MR damper's force and its states' rows are all the bank's kernel's (nonlinear
        # in them): zero here, linearized in small_motion
        return A, B

    def small_motion(self, voltage: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the plant for motion well within a hysteretic specimen's yield, the
        plant itself if linear. Bouc-Wen: zeta = A x / x_y, so the hysteretic spring is a
        linear one of (1 - alpha) k A (no zeta state: linearized, zeta - A x / x_y would be a
        mode of its own, at s = 0, which is the specimen's residual offset, not an
        instability). MR damper: about rest at ``voltage`` (None: its starting one;
        ``MRDamper.small_motion``): y linear, z = A (x - y), the coil's u held."""
        law, nd = self.specimen.hysteresis, self.specimen.n_dofs
        if law is None:
            return self.A, self.B
        first, minv = self.law_state, np.linalg.inv(self.specimen.M)[:, 0]
        vel = slice(3 + nd, 3 + 2 * nd)
        if self.law_kind == BOUC_WEN:
            keep = np.arange(len(self.B)) != first
            A = self.A[np.ix_(keep, keep)].copy()
            A[vel, 3] -= minv * law.hysteretic_force * law.a / law.yield_displacement
            return A, self.B[keep]
        keep = np.arange(len(self.B)) < first + 1  # y kept; z = A (x - y), u = v
        A = self.A[np.ix_(keep, keep)].copy()
        row, c1 = law.small_motion(voltage)
        dy = np.zeros(len(A))
        dy[[3, 3 + nd, first]] = row  # y' in x, x', y
        A[first] = dy
        A[vel] -= minv[:, None] * c1 * dy[None]  # the damper's force c1 y' on the rod
        return A, self.B[keep]

    def force_row(self) -> np.ndarray:
        """Measured force as a linear function of the state."""
        nd = self.specimen.n_dofs
        row = np.zeros(len(self.B))
        if self.specimen.force_is_actuator_force:
            row[2] = 1.0
        else:
            row[3:3 + nd] = self.specimen.force_stiffness
            row[3 + nd:] = self.specimen.force_damping
        return row

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in s of the linear plant, command u -> displacement x (of its
        :meth:`small_motion` model if the specimen is hysteretic)."""
        A, B = self.small_motion()
        C = np.zeros((1, len(B)))
        C[0, self.X] = 1.0
        num, den = scipy.signal.ss2tf(A, B[:, None], C, np.zeros((1, 1)))
        return num[0], den
