"""The one small interface every compensator implements."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rths_msgs_py.signals import InterfaceMotion, Measurement


class Compensator:
    """Turns the desired interface motion of one step into the displacement command (m),
    one value per actuator. ``step`` is called once per step, in step order.

    Adaptive compensators also learn from the measured response: they set
    ``uses_measurement`` and receive, through :meth:`observe`, the measurement of each
    commanded step before the command of the next step is asked for. The lock-step node
    therefore waits for measurement n before it computes command n + 1.

    :meth:`prepare_next` may do whatever of the next step does not need its desired motion;
    the node calls it after publishing a command, off the loop's critical path. ``step``
    must give the same command whether or not it was called.
    """

    uses_measurement: bool = False

    def reset(self) -> None:
        """Forget all history (start of a run)."""

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        """Command for the step of ``desired``."""
        raise NotImplementedError

    def prepare_next(self) -> None:
        """Work of the next step that does not need its desired motion (optional)."""

    def diagnostics(self, names: Sequence[str]) -> dict[str, object]:
        """What an adaptive compensator reports on diagnostics, keys ``<name>.<what>`` for
        each channel's name in ``names`` (its state, whether it froze and why); nothing for
        a fixed one."""
        return {}

    def limited(self, changed: np.ndarray) -> None:
        """The safety stage changed the command this compensator returned last, on the
        channels where ``changed`` (bool, one per channel) is true: the measurement to come
        answers a command it did not ask for. Called only on such steps; an adaptive
        compensator holds its fit, a fixed one ignores it."""

    def observe(self, measured: Measurement) -> None:
        """The measurement of the step last commanded (the command it answers is the one
        this compensator returned). Non-adaptive compensators ignore it."""
