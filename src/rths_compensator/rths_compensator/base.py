"""The one small interface every compensator implements."""
from __future__ import annotations

from typing import Protocol

import numpy as np
from rths_msgs_py.signals import InterfaceMotion


class Compensator(Protocol):
    """Turns the desired interface motion of one step into the displacement command (m),
    one value per actuator. Called once per step, in step order."""

    def reset(self) -> None:
        """Forget all history (start of a run)."""

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        """Command for the step of ``desired``."""
