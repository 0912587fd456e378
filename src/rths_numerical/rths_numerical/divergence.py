"""When a hybrid test has diverged: the rule the batch's runs and a live run share.

A closed hybrid loop that goes unstable (a compensator that overshoots, a load cell wired the
wrong way round) does not stop by itself: the NS follows the force it is given, the
actuator's limits clip what it asks for, and the run ends "finished" with scores of
thousands of percent. A run has diverged from the first step at which the measured interface
displacement is not finite, or differs from the desired one by more than its bound: the
reference structure's interface peak for that actuator (m) plus :data:`DIVERGENCE_MARGIN`.
A stable run's tracking error is a small fraction of the peak; an error beyond the whole
peak and a millimetre is no longer a tracking error of this test's motion (and commands
clipped by the stroke limit while the NS asks for more grow it past the bound, unless the
limit holds the measurement near the desired motion's peak: then :class:`ClippingWatch`,
the stage that clipped most of a window's commands, stops it).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from rths_msgs_py.limits import LIMIT_KINDS

#: exit code of a run stopped as diverged (the NS node's, and rths run's)
EXIT_DIVERGED = 6
#: m added to the reference interface peak: an error beyond both marks a run unstable
DIVERGENCE_MARGIN = 1.0e-3
#: why a run was stopped, by code (the batch's compiled loop stores the codes)
NON_FINITE, BEYOND_BOUND = 1, 2
UNSTABLE_REASONS = {NON_FINITE: 'non-finite response',
                    BEYOND_BOUND: 'tracking error beyond the reference interface peak'}


def divergence_bound(interface_peak: np.ndarray) -> np.ndarray:
    """The tracking-error bound (m) of each actuator from the reference interface peak (m)."""
    return np.asarray(interface_peak, dtype=float) + DIVERGENCE_MARGIN


def divergence_code(desired: np.ndarray, measured: np.ndarray, bound: np.ndarray) -> int:
    """0 if the step's measured displacement (m, per actuator) is within ``bound`` (m) of the
    desired one, else :data:`NON_FINITE` or :data:`BEYOND_BOUND`."""
    error = np.abs(np.asarray(measured) - desired)
    if not np.isfinite(error).all():
        return NON_FINITE
    return BEYOND_BOUND if (error > bound).any() else 0


def divergence_message(step: int, dt: float, names: list[str], desired: np.ndarray,
                       measured: np.ndarray, bound: np.ndarray) -> str:
    """The sentence that stops a diverged live run, naming the actuator, the step and the
    figures."""
    error = np.abs(np.asarray(measured) - desired)
    j = int(np.argmax(np.where(np.isfinite(error), error - bound, np.inf)))
    what = f'{names[j]}: measured {float(measured[j])} m for a desired {float(desired[j])} m' \
        if not np.isfinite(error[j]) else \
        f'{names[j]}: tracking error {1e3 * error[j]:.2f} mm, beyond the bound ' \
        f'{1e3 * bound[j]:.2f} mm (the reference interface peak + ' \
        f'{1e3 * DIVERGENCE_MARGIN:g} mm)'
    return f'diverged at step {step} ({step * dt:.3f} s): {what}; the hybrid loop is ' \
        'unstable (a compensator that overshoots, a force of the wrong sign or scale); ' \
        'stopped, the actuator holds its last command'


#: s of steps at least between two looks at a stage's clipping counts
CLIPPING_WINDOW = 0.5
#: a stage that clipped more than this fraction of an actuator's commands over a window
#: stops the run: the NS asks for motion the rig may not make (the hybrid loop diverged with
#: the measurement held at a limit, which keeps the tracking error within its bound, or the
#: test exceeds the rig); what is left is no test of the specimen
MAX_CLIPPED_FRACTION = 0.5


class ClippingWatch:
    """Persistent clipping, from the cumulative ``<actuator>.<kind>_limited_steps`` counts a
    clipping stage reports on diagnostics (the compensator's safety stage, a simulated
    actuator's own limits), per reporting node, over windows of at least
    :data:`CLIPPING_WINDOW` s of steps since the run's start."""

    def __init__(self, names: list[str], dt: float) -> None:
        self.names = list(names)
        self.dt = dt
        self._since: dict[str, tuple[int, np.ndarray]] = {}

    def update(self, node: str, step: int, values: Mapping[str, object]) -> str | None:
        """The sentence that stops the run if ``node``'s counts at ``step`` say it clipped
        most steps since its last look, else None."""
        if not any(key.endswith('_limited_steps') for key in values):
            return None
        clipped = np.array([max(int(values.get(f'{name}.{kind}_limited_steps', 0))
                                for kind in LIMIT_KINDS) for name in self.names])
        step0, clipped0 = self._since.get(node, (0, np.zeros(len(self.names), dtype=int)))
        span = step - step0
        if span * self.dt < CLIPPING_WINDOW:
            return None
        self._since[node] = (step, clipped)
        share = (clipped - clipped0) / span
        j = int(np.argmax(share))
        if share[j] <= MAX_CLIPPED_FRACTION:
            return None
        return (f'diverged at step {step} ({step * self.dt:.3f} s): {node} clipped '
                f'{self.names[j]}\'s command on {int(clipped[j] - clipped0[j])} of the last '
                f'{span} steps (its stroke, velocity or force limit): the NS asks for motion '
                'the rig may not make, so the hybrid loop is unstable or the test exceeds the '
                'rig; stopped, the actuator holds its last command')
