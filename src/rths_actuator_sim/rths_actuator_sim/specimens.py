"""Specimens the actuator rod drives: mechanical systems (kg, N s/m, N/m), linear or with a
hysteretic restoring force on the rod's DOF (:class:`rths_msgs_py.hysteresis.BoucWen`).

DOF 0 is the rod / specimen attachment point. ``force_*`` define what the load cell reads.
"""
from __future__ import annotations

import inspect

from dataclasses import dataclass

import numpy as np

from rths_msgs_py.hysteresis import BoucWen, MRDamper


@dataclass(frozen=True)
class Specimen:
    name: str
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    #: True: the load cell reads the actuator force (the rod pushes the specimen directly).
    force_is_actuator_force: bool
    force_stiffness: np.ndarray
    force_damping: np.ndarray
    #: The specimen as a part of the tested structure, DOF 0 at the interface, without the
    #: rig's own parts (a base plate and its flexures): what a reference (all-numerical)
    #: model of the structure adds to the numerical substructure. (M, C, K), and the names
    #: of DOFs 1.. (DOF 0 is the interface DOF of the NS).
    structural: tuple[np.ndarray, np.ndarray, np.ndarray] = ()
    structural_dof_names: tuple[str, ...] = ()
    #: a hysteretic restoring force on DOF 0 beside K's linear one (None: linear)
    hysteresis: BoucWen | MRDamper | None = None

    @property
    def n_dofs(self) -> int:
        return self.M.shape[0]


def spring_mass_damper(mass: float = 29.13, stiffness: float = 1.19e6,
                       damping_ratio: float = 0.0097) -> Specimen:
    """The benchmark's specimen: m_e x'' + c_e x' + k_e x = F, load cell reads
    F = m_e a + c_e v + k_e x. Defaults: Silva et al. 2020."""
    c = 2 * damping_ratio * np.sqrt(stiffness * mass)
    one = np.ones((1, 1))
    return Specimen('spring_mass_damper', mass * one, c * one, stiffness * one, True,
                    np.zeros(1), np.zeros(1), (mass * one, c * one, stiffness * one))


def base_excited_story(mass: float = 150.0, stiffness: float = 9.47e4, damping_ratio: float = 0.03,
                       base_mass: float = 29.13, base_stiffness: float = 1.19e6,
                       base_damping_ratio: float = 0.0097) -> Specimen:
    """The paper's section-5 PS: one story (mass, stiffness, damping ratio) standing on a base
    plate that the rod drives. The plate rides on flexures of ``base_stiffness`` to the lab
    floor (with a free plate the benchmark's servo loop and this story's mode are unstable
    together). The load cell (strain gauges at the column bases) reads the story's base shear
    k (x_b - x_s) + c (v_b - v_s), the PS restoring force acting on the NS; the flexures'
    force is the lab's, not the structure's, and is not measured. Representative lab-scale
    values (story alone 4.0 Hz, the NS's lower story 3.0 Hz: see
    rths_numerical.structure.TWO_STORY_LOWER); the paper's own did not survive text
    extraction."""
    c = 2 * damping_ratio * np.sqrt(stiffness * mass)
    cb = 2 * base_damping_ratio * np.sqrt(base_stiffness * base_mass)
    M = np.diag([base_mass, mass])
    C = np.array([[c + cb, -c], [-c, c]])
    K = np.array([[stiffness + base_stiffness, -stiffness], [-stiffness, stiffness]])
    story = np.array([[1.0, -1.0], [-1.0, 1.0]])
    return Specimen('base_excited_story', M, C, K, False, np.array([stiffness, -stiffness]),
                    np.array([c, -c]), (np.diag([0.0, mass]), c * story, stiffness * story),
                    ('floor_2',))


def bouc_wen(mass: float = 29.13, stiffness: float = 1.19e6, damping_ratio: float = 0.0097,
             yield_displacement: float = 1.0e-3, post_yield_ratio: float = 0.1,
             beta: float = 0.5, gamma: float = 0.5, exponent: float = 2.0) -> Specimen:
    """A hysteretic spring (:class:`BoucWen`, A = 1) with the benchmark specimen's mass,
    initial stiffness and viscous damping (of the initial stiffness): a yielding brace, a
    steel damper or an isolator at the benchmark's scale, yielding at 1 mm (1190 N) by
    default. The load cell reads the actuator's force, as on the benchmark's specimen; as a
    part of the structure it is that mass, damping and spring, hysteresis included."""
    c = 2 * damping_ratio * np.sqrt(stiffness * mass)
    one = np.ones((1, 1))
    hysteresis = BoucWen(stiffness, yield_displacement, post_yield_ratio, 1.0, beta, gamma,
                         exponent)
    linear = post_yield_ratio * stiffness * one
    return Specimen('bouc_wen', mass * one, c * one, linear, True, np.zeros(1), np.zeros(1),
                    (mass * one, c * one, linear), hysteresis=hysteresis)


def mr_damper(mass: float = 29.13, stiffness: float = 500.0, voltage: float = 0.0,
              c0a: float = 2100.0, c0b: float = 350.0, k0: float = 4690.0,
              c1a: float = 28300.0, c1b: float = 295.0, alpha_a: float = 14000.0,
              alpha_b: float = 69500.0, mr_gamma: float = 3.63e6, mr_beta: float = 3.63e6,
              mr_a: float = 301.0, mr_exponent: float = 2.0, eta: float = 190.0,
              voltage_schedule: tuple[float, ...] = ()) -> Specimen:
    """A magnetorheological damper on the rod (:class:`rths_msgs_py.hysteresis.MRDamper`,
    Spencer et al. 1997, its published parameters by default; ``stiffness`` its accumulator
    spring k1), the rod and piston of ``mass``, at a fixed coil ``voltage`` (0 V passive-off,
    2.25 V passive-on) or from it a ``voltage_schedule`` (flat time (s), V pairs: each
    voltage from its time on): at the paper's 1.5 cm, 2.5 Hz sine it needs about 1.5 kN at
    2.25 V, within the benchmark actuator's force limit (8.9 kN). The load cell reads the
    actuator's force. As a part of the structure it is the damper alone: no mass (the rod and piston
    are the rig's), its spring k1 and its law."""
    law = MRDamper(c0a, c0b, k0, c1a, c1b, alpha_a, alpha_b, mr_gamma, mr_beta, mr_a,
                   mr_exponent, eta, voltage, tuple(float(v) for v in voltage_schedule))
    one = np.ones((1, 1))
    return Specimen('mr_damper', mass * one, 0.0 * one, stiffness * one, True, np.zeros(1),
                    np.zeros(1), (0.0 * one, 0.0 * one, stiffness * one), hysteresis=law)


SPECIMENS = {'spring_mass_damper': spring_mass_damper, 'base_excited_story': base_excited_story,
             'bouc_wen': bouc_wen, 'mr_damper': mr_damper}
#: the unit of every specimen property (a property's default is its function's)
PROPERTY_UNITS = {'mass': 'kg', 'stiffness': 'N/m', 'damping_ratio': '-', 'base_mass': 'kg',
                  'base_stiffness': 'N/m', 'base_damping_ratio': '-',
                  'yield_displacement': 'm', 'post_yield_ratio': '-', 'beta': '-',
                  'gamma': '-', 'exponent': '-', 'voltage': 'V', 'c0a': 'N s/m',
                  'c0b': 'N s/(m V)', 'k0': 'N/m', 'c1a': 'N s/m', 'c1b': 'N s/(m V)',
                  'alpha_a': 'N/m', 'alpha_b': 'N/(m V)', 'mr_gamma': '1/m^2',
                  'mr_beta': '1/m^2', 'mr_a': '-', 'mr_exponent': '-', 'eta': '1/s',
                  'voltage_schedule': '[s, V] pairs'}
#: the properties that are a list of [time (s), value] pairs, not a number
SCHEDULE_PROPERTIES = frozenset({'voltage_schedule'})


#: the properties that may be 0 (the rest must be positive)
NON_NEGATIVE_PROPERTIES = frozenset({'damping_ratio', 'base_damping_ratio', 'post_yield_ratio',
                                     'beta', 'gamma', 'voltage', 'c0b', 'c1b', 'k0', 'alpha_b',
                                     'mr_gamma', 'mr_beta'})


def specimen_properties(kind: str) -> dict[str, tuple[str, float | tuple]]:
    """The properties of specimen ``kind``: name -> (unit, default; a schedule's a tuple)."""
    return {name: (PROPERTY_UNITS[name], param.default if name in SCHEDULE_PROPERTIES
                   else float(param.default))
            for name, param in inspect.signature(SPECIMENS[kind]).parameters.items()}

#: Standard deviation of the specimen stiffness for perturbed plants, relative to its nominal
#: value: the benchmark's 5.0e4 N/m on its 1.19e6 N/m specimen (4.2 %), applied to any specimen.
STIFFNESS_RELATIVE_STD = 5.0e4 / 1.19e6


def make_specimen(kind: str, **properties: float) -> Specimen:
    if kind not in SPECIMENS:
        raise ValueError(f'specimen must be one of {sorted(SPECIMENS)}, got {kind!r}')
    try:
        return SPECIMENS[kind](**properties)
    except TypeError as exc:
        raise ValueError(f'specimen {kind!r}: {exc}') from None


def perturbed_stiffness(stiffness: float, rng: np.random.Generator) -> float:
    return float(rng.normal(stiffness, STIFFNESS_RELATIVE_STD * stiffness))


