"""Build a compensator by name from its parameters (the ROS parameters of the node).

Parameters, per algorithm (``actuator`` is each actuator's name):

``none``
    nothing.
``feedforward``
    ``model.<actuator>.b0`` (float) and ``model.<actuator>.a`` (list of float, a0 first):
    G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0). See :mod:`rths_compensator.feedforward`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from rths_compensator.base import Compensator
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.passthrough import Passthrough

ALGORITHMS = ('none', 'feedforward')


class CompensatorConfigError(ValueError):
    """A compensator parameter is missing or invalid; the message names it."""


def make_compensator(algorithm: str, parameters: Mapping[str, object], names: Sequence[str],
                     dt: float) -> Compensator:
    """``parameters`` are flat ROS-style names (``model.actuator_1.b0``) to values."""
    if algorithm == 'none':
        return Passthrough()
    if algorithm == 'feedforward':
        models = []
        for name in names:
            keys = (f'model.{name}.b0', f'model.{name}.a')
            missing = [k for k in keys if k not in parameters]
            if missing:
                raise CompensatorConfigError(f'feedforward: missing parameter(s) {missing}')
            try:
                models.append(AllPoleModel(float(parameters[keys[0]]),
                                           tuple(float(v) for v in parameters[keys[1]])))
            except (TypeError, ValueError) as exc:
                raise CompensatorConfigError(f'feedforward: model.{name}: {exc}') from None
        return ModelFeedforward(models, dt)
    raise CompensatorConfigError(f'algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}')
