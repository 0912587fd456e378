"""Per-step loop signals as plain numpy dataclasses (no ROS import), shared by the
algorithms and the nodes. Arrays are ordered like the run's actuator names."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InterfaceMotion:
    """Desired interface motion of one step: displacement m, velocity m/s, acceleration m/s^2."""

    step: int
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class Measurement:
    """Measured actuator displacement (m) and load-cell force (N) of one step."""

    step: int
    position: np.ndarray
    force: np.ndarray
