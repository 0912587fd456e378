"""No compensation: the command is the desired displacement."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rths_compensator.base import Compensator, register_compensator


class PassthroughState(NamedTuple):
    """Nothing: the command is the desired displacement."""


def _passthrough_step(state: PassthroughState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                      out: np.ndarray) -> None:
    for c in range(x.shape[0]):
        out[c] = x[c]


register_compensator(PassthroughState, _passthrough_step)


class Passthrough(Compensator):
    """``channels`` commands, each its desired displacement."""

    def __init__(self, channels: int) -> None:
        self.channels = channels
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        self.state = PassthroughState()
