"""Build a compensator by name from its parameters (the ROS parameters of the node).

Parameters, per algorithm (``actuator`` is each actuator's name):

``none``
    nothing.
``feedforward``
    ``model.<actuator>.b0`` (float) and ``model.<actuator>.a`` (list of float, a0 first):
    G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0). See :mod:`rths_compensator.feedforward`.
``two_stage``
    the feedforward parameters, and ``second_stage.<actuator>.sos``: the inverse error model
    as digital second-order sections at the loop rate, rows [b0 b1 b2 1 a1 a2] flattened.
    See :mod:`rths_compensator.two_stage`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from rths_compensator.base import Compensator
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.passthrough import Passthrough
from rths_compensator.two_stage import SosFilter, TwoStageCompensator

ALGORITHMS = ('none', 'feedforward', 'two_stage')


class CompensatorConfigError(ValueError):
    """A compensator parameter is missing or invalid; the message names it."""


def make_compensator(algorithm: str, parameters: Mapping[str, object], names: Sequence[str],
                     dt: float) -> Compensator:
    """``parameters`` are flat ROS-style names (``model.actuator_1.b0``) to values."""
    if algorithm == 'none':
        return Passthrough()
    if algorithm in ('feedforward', 'two_stage'):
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
        feedforward = ModelFeedforward(models, dt)
        if algorithm == 'feedforward':
            return feedforward
        filters = []
        for name in names:
            key = f'second_stage.{name}.sos'
            if key not in parameters:
                raise CompensatorConfigError(f'two_stage: missing parameter {key}')
            values = np.asarray(parameters[key], dtype=float)
            if values.size == 0 or values.size % 6:
                raise CompensatorConfigError(f'two_stage: {key} must hold 6 coefficients per '
                                             f'section, got {values.size}')
            try:
                filters.append(SosFilter(values.reshape(-1, 6)))
            except ValueError as exc:
                raise CompensatorConfigError(f'two_stage: {key}: {exc}') from None
        return TwoStageCompensator(feedforward, filters)
    raise CompensatorConfigError(f'algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}')
