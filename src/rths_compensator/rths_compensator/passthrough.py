"""No compensation: the command is the desired displacement."""
from __future__ import annotations

import numpy as np
from rths_msgs_py.signals import InterfaceMotion

from rths_compensator.base import Compensator


class Passthrough(Compensator):
    def step(self, desired: InterfaceMotion) -> np.ndarray:
        return np.array(desired.position, dtype=float)
