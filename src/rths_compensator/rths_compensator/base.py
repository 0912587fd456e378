"""The one small interface every compensator implements, and the stage functions its
kernels register (:mod:`rths_msgs_py.compiled`)."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import ENABLED, kernel_array, stage_function
from rths_msgs_py.signals import InterfaceMotion, Measurement

compensate = stage_function('compensate', """compensate(state, x, v, a, out): the command (m)
of one step into ``out`` from the desired displacement (m), velocity (m/s) and acceleration
(m/s^2), one value per channel.""")
on_limited = stage_function('on_limited', """on_limited(state, changed): the safety stage
changed the last command on the channels where ``changed`` (bool) is true.""")
on_measurement = stage_function('on_measurement', """on_measurement(state, position, force):
the measured displacement (m) and force (N) of the step last commanded.""")


def _ignore_limited(state: NamedTuple, changed: np.ndarray) -> None:
    """A fixed compensator: nothing to hold."""


def _ignore_measurement(state: NamedTuple, position: np.ndarray, force: np.ndarray) -> None:
    """A fixed compensator: nothing to learn."""


def register_compensator(state_class: type, step: Callable,
                         limited: Callable = _ignore_limited,
                         measurement: Callable = _ignore_measurement) -> Callable:
    """A compensator's kernels for its ``state_class``: its step (``compensate``) and, for
    an adaptive one, what it does when the safety stage clipped and when it measures.
    Returns the compiled step (for kernels that step this compensator inside their own)."""
    on_limited.register(state_class, limited)
    on_measurement.register(state_class, measurement)
    return compensate.register(state_class, step)


class Compensator:
    """Turns the desired interface motion of one step into the displacement command (m),
    one value per channel (actuator, or run of a batch). ``step`` is called once per step,
    in step order.

    Its state is ``state``, a NamedTuple of arrays that its kernels update in place
    (registered with :func:`register_compensator`); the methods below call them, and so
    does a compiled loop that holds the object (:mod:`rths_bringup.batch_loop`).

    Adaptive compensators also learn from the measured response: they set
    ``uses_measurement`` and receive, through :meth:`observe`, the measurement of each
    commanded step before the command of the next step is asked for. The lock-step node
    therefore waits for measurement n before it computes command n + 1.

    :meth:`prepare_next` may do whatever of the next step does not need its desired motion;
    the node calls it after publishing a command, off the loop's critical path. ``step``
    must give the same command whether or not it was called.
    """

    uses_measurement: bool = False
    #: channels (one command each)
    channels: int
    state: NamedTuple

    def reset(self) -> None:
        """Forget all history (start of a run): a fresh ``state``."""
        raise NotImplementedError

    def compile_kernels(self) -> None:
        """Compile this class's kernels now, not in a loop's first step (on a throwaway
        step; the state is reset after)."""
        if ENABLED:
            zeros = np.zeros(self.channels)
            self.step(InterfaceMotion(0, zeros, zeros, zeros))
            self.limited(np.zeros(self.channels, dtype=bool))
            self.observe(Measurement(0, zeros, zeros))
            self.reset()

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        """Command for the step of ``desired``."""
        out = np.empty(self.channels)
        compensate(self.state, kernel_array(desired.position), kernel_array(desired.velocity),
                   kernel_array(desired.acceleration), out)
        return out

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
        on_limited(self.state, np.ascontiguousarray(changed, dtype=np.bool_))

    def observe(self, measured: Measurement) -> None:
        """The measurement of the step last commanded (the command it answers is the one
        this compensator returned). Non-adaptive compensators ignore it."""
        on_measurement(self.state, kernel_array(measured.position),
                       kernel_array(measured.force))
