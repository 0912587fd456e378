"""Sensor noise and the A/D and D/A converters of the benchmark (method.md section 4)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Converter:
    """Saturation at +-``full_scale`` then rounding to multiples of ``step``, applied to the
    signal in its SI unit (the benchmark: +-3.8 and 1/2^18 on displacements in metres)."""

    full_scale: float = 3.8
    step: float = 2.0 ** -18

    def __call__(self, value: float | np.ndarray) -> np.ndarray:
        fs = self.full_scale
        return self.quantize(np.minimum(np.maximum(value, -fs), fs))

    def quantize(self, value: float | np.ndarray) -> np.ndarray:
        """Rounding only, for a signal known to be within full scale."""
        # rint (half to even) is np.round's rule, without its overhead
        return np.rint(value / self.step) * self.step


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise per sample: displacement sigma m, force sigma N (benchmark values)."""

    displacement: float = 1.6e-5
    force: float = 2.18
