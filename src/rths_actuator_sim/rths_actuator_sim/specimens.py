"""Specimens the actuator rod drives, as linear mechanical systems (kg, N s/m, N/m).

DOF 0 is the rod / specimen attachment point. ``force_*`` define what the load cell reads.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
                    np.zeros(1), np.zeros(1))


def base_excited_story(mass: float = 100.0, stiffness: float = 3.0e5, damping_ratio: float = 0.03,
                       base_mass: float = 29.13, base_stiffness: float = 1.19e6,
                       base_damping_ratio: float = 0.0097) -> Specimen:
    """The paper's section-5 PS: one story (mass, stiffness, damping ratio) standing on a base
    plate that the rod drives. The plate rides on flexures of ``base_stiffness`` to the lab
    floor (with a free plate the benchmark's servo loop and this story's mode are unstable
    together). The load cell (strain gauges at the column bases) reads the story's base shear
    k (x_b - x_s) + c (v_b - v_s), the PS restoring force acting on the NS; the flexures'
    force is the lab's, not the structure's, and is not measured. Representative lab-scale
    values (story alone 8.7 Hz); the paper's own did not survive text extraction."""
    c = 2 * damping_ratio * np.sqrt(stiffness * mass)
    cb = 2 * base_damping_ratio * np.sqrt(base_stiffness * base_mass)
    M = np.diag([base_mass, mass])
    C = np.array([[c + cb, -c], [-c, c]])
    K = np.array([[stiffness + base_stiffness, -stiffness], [-stiffness, stiffness]])
    return Specimen('base_excited_story', M, C, K, False, np.array([stiffness, -stiffness]),
                    np.array([c, -c]))


SPECIMENS = {'spring_mass_damper': spring_mass_damper, 'base_excited_story': base_excited_story}

#: Standard deviation of the benchmark specimen stiffness for perturbed plants, N/m.
STIFFNESS_STD = 5.0e4


def make_specimen(kind: str, **properties: float) -> Specimen:
    if kind not in SPECIMENS:
        raise ValueError(f'specimen must be one of {sorted(SPECIMENS)}, got {kind!r}')
    try:
        return SPECIMENS[kind](**properties)
    except TypeError as exc:
        raise ValueError(f'specimen {kind!r}: {exc}') from None


def perturbed_stiffness(stiffness: float, rng: np.random.Generator) -> float:
    return float(rng.normal(stiffness, STIFFNESS_STD))


