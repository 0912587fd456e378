"""Sensor noise and the A/D and D/A converters of the benchmark (method.md section 4)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Converter:
    """Saturation at +-``full_scale`` then rounding to multiples of ``step`` (half to even),
    applied to the signal in its SI unit (the benchmark: +-3.8 and 1/2^18 on displacements
    in metres); the plant bank's kernel applies it (:func:`rths_actuator_sim.actuator.
    bank_apply`: the D/A on the command, the A/D on the measured displacement)."""

    full_scale: float = 3.8
    step: float = 2.0 ** -18


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise per sample: displacement sigma m, force sigma N (benchmark values)."""

    displacement: float = 1.6e-5
    force: float = 2.18
