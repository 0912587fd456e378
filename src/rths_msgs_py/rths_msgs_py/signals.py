"""Per-step loop signals as plain numpy dataclasses (no ROS import), shared by the
algorithms and the nodes. Arrays are ordered like the run's actuator names.

Several are built every step of a kHz loop: slotted, not frozen (half the construction
cost); treat them as values all the same.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class InterfaceMotion:
    """Desired interface motion of one step: displacement m, velocity m/s, acceleration m/s^2."""

    step: int
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(slots=True)
class Measurement:
    """Measured actuator displacement (m) and load-cell force (N) of one step."""

    step: int
    position: np.ndarray
    force: np.ndarray
