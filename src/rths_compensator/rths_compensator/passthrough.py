"""No compensation: the command is the desired displacement."""
from __future__ import annotations

import numpy as np
from rths_msgs_py.signals import InterfaceMotion


class Passthrough:
    def reset(self) -> None:
        pass

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        return np.array(desired.position, dtype=float)
