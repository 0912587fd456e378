"""Build a compensator by name from its parameters (the ROS parameters of the node).

Parameters, per algorithm (``<actuator>`` is each actuator's name):

``none``
    nothing.
``feedforward`` (:mod:`rths_compensator.feedforward`, Phillips & Spencer 2012)
    ``model.<actuator>.b0`` (float) and ``model.<actuator>.a`` (list of float, a0 first):
    G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0).
``two_stage`` (:mod:`rths_compensator.two_stage`, Zhou et al.)
    the feedforward parameters, and ``second_stage.<actuator>.sos``: the inverse error model
    as digital second-order sections at the loop rate, rows [b0 b1 b2 1 a1 a2] flattened;
    optional ``second_stage.<actuator>.lead`` (s, 0..0.05, default 0): the error model's
    delay, which the first stage absorbs by compensating x_d(t + lead); ``second_stage.<actuator>.dt``
    (s, written by the identification): the sample time the sections were designed at, and
    a loop at another rate is refused (a file without it is taken at the loop's rate).
``adaptive_two_stage`` (:mod:`rths_compensator.adaptive_two_stage`)
    the two_stage parameters, and optional ``adaptation.window`` (s), ``.cutoff`` (Hz),
    ``.min_rms`` (m), ``.gain_range`` (-), ``.max_lead`` (s), ``.max_curvature`` (s^2),
    ``.max_residual`` (-), ``.band`` (Hz), ``.max_power_above`` (-), ``.fallback`` (s)
    (defaults: :class:`~rths_compensator.adaptive_two_stage.AdaptationSettings`).
``polynomial`` (:mod:`rths_compensator.polynomial_extrapolation`, Horiuchi et al. 1999)
    ``delay.<actuator>`` (s); optional ``extrapolation.order`` (1-3, default 3) and
    ``extrapolation.spacing_steps`` (default 0: automatic).
``inverse`` (:mod:`rths_compensator.inverse_compensation`, Chen & Ricles 2009)
    ``delay.<actuator>`` (s).
``ats`` (:mod:`rths_compensator.adaptive_time_series`, Chae et al. 2013)
    ``ats.<actuator>.initial`` [a0, a1, a2] (-, s, s^2); optional ``ats.<actuator>.lower``,
    ``.upper`` (default half and twice the initial values), ``.window`` (s), ``.cutoff``
    (Hz), ``.min_rms`` (m).

Feedback (:mod:`rths_compensator.feedback`, Phillips & Spencer 2013; the paper's section 5)
    ``feedback.kind`` (``none``, ``lqg``, ``lqi``) adds an LQG or LQI loop on the measured
    displacement to ``feedforward``, ``two_stage`` or ``adaptive_two_stage``, designed on
    each actuator's ``model``; optional ``feedback.error_weight`` (-),
    ``.integral_weight`` (s^-2), ``.process_noise`` (m), ``.sensor_noise`` (m),
    ``.min_gain_margin`` (dB), ``.min_phase_margin`` (deg) (defaults:
    :class:`~rths_compensator.feedback.FeedbackSettings`). The algorithm names
    ``<feedforward>_lqg`` and ``<feedforward>_lqi`` (``feedforward_lqg``, ``two_stage_lqi``,
    ...) are the same with ``feedback.kind`` set.

``rths identify`` writes the parameters of every algorithm but the two-stage ones into one
file; ``rths identify-error`` adds the second stage.
"""
from __future__ import annotations

import math

from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields

import numpy as np

from rths_compensator.adaptive_time_series import AdaptiveTimeSeriesCompensator, AtsSettings
from rths_compensator.adaptive_two_stage import AdaptationSettings, AdaptiveTwoStageCompensator
from rths_compensator.base import Compensator
from rths_compensator.feedback import KINDS, FeedbackLoop, FeedbackSettings, design_feedback
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.inverse_compensation import InverseCompensation
from rths_compensator.passthrough import Passthrough
from rths_compensator.polynomial_extrapolation import PolynomialExtrapolation
from rths_compensator.two_stage import SosFilter, TwoStageCompensator


#: s: the largest |lead| a two_stage parameter file may ask for
MAX_LEAD = 0.05


class CompensatorConfigError(ValueError):
    """A compensator parameter is missing or invalid; the message names it."""


Parameters = Mapping[str, object]


def _required(algorithm: str, parameters: Parameters, keys: Sequence[str]) -> None:
    missing = [k for k in keys if k not in parameters]
    if missing:
        raise CompensatorConfigError(f'{algorithm}: missing parameter(s) {missing}')


def feedforward_models(parameters: Parameters, names: Sequence[str],
                       algorithm: str = 'feedforward') -> list[AllPoleModel]:
    """The G_m of each actuator in ``names`` from ``model.<name>.b0`` / ``.a``."""
    models = []
    for name in names:
        keys = (f'model.{name}.b0', f'model.{name}.a')
        _required(algorithm, parameters, keys)
        try:
            models.append(AllPoleModel(float(parameters[keys[0]]),
                                       tuple(float(v) for v in parameters[keys[1]])))
        except (TypeError, ValueError) as exc:
            raise CompensatorConfigError(f'{algorithm}: model.{name}: {exc}') from None
    return models


def _feedforward(parameters: Parameters, names: Sequence[str], dt: float,
                 algorithm: str = 'feedforward',
                 leads: Sequence[float] | None = None) -> ModelFeedforward:
    return ModelFeedforward(feedforward_models(parameters, names, algorithm), dt, leads)


def _check_design_rate(name: str, designed: object, dt: float) -> None:
    """The digital second stage of actuator ``name``, designed at ``designed`` s, runs at
    this loop's ``dt`` (to within 1e-9 of it: a rate written out), or is refused."""
    key = f'second_stage.{name}.dt'
    try:
        seconds = float(designed)
    except (TypeError, ValueError):
        seconds = math.nan
    if not seconds > 0:
        raise CompensatorConfigError(f'two_stage: {key} must be a number (s) above 0, got '
                                     f'{designed!r}')
    if abs(seconds - dt) > 1e-9 * dt:
        raise CompensatorConfigError(
            f'two_stage: second_stage.{name} is digital, designed at {1 / seconds:g} Hz '
            f'({key}), but this loop runs at {1 / dt:g} Hz (dt {dt:g} s): identify the error '
            'model at the loop\'s rate (rths identify-error on a recording at that rate)')


def _two_stage(parameters: Parameters, names: Sequence[str], dt: float) -> TwoStageCompensator:
    leads = []
    for name in names:
        key = f'second_stage.{name}.lead'
        try:
            leads.append(float(parameters.get(key, 0.0)))
        except (TypeError, ValueError):
            raise CompensatorConfigError(f'two_stage: {key} must be a number (s), got '
                                         f'{parameters[key]!r}') from None
        # the error model's delay, 0..max_lead as identified: the first stage leads x_d by
        # it; a negative lead would make the command lag, which no fit asks for
        if not np.isfinite(leads[-1]) or not 0.0 <= leads[-1] <= MAX_LEAD:
            raise CompensatorConfigError(f'two_stage: {key} must be a delay in 0..{MAX_LEAD} s '
                                         f'(the error model\'s, which the first stage leads '
                                         f'by), got {leads[-1]}')
    feedforward = _feedforward(parameters, names, dt, 'two_stage', leads)
    filters = []
    for name in names:
        key = f'second_stage.{name}.sos'
        _required('two_stage', parameters, [key])
        if f'second_stage.{name}.dt' in parameters:
            _check_design_rate(name, parameters[f'second_stage.{name}.dt'], dt)
        values = np.asarray(parameters[key], dtype=float)
        if values.size == 0 or values.size % 6:
            raise CompensatorConfigError(f'two_stage: {key} must hold 6 coefficients per '
                                         f'section, got {values.size}')
        try:
            filters.append(SosFilter(values.reshape(-1, 6)))
        except ValueError as exc:
            raise CompensatorConfigError(f'two_stage: {key}: {exc}') from None
    return TwoStageCompensator(feedforward, filters)


def _numbers(settings_class: type, prefix: str, parameters: Parameters,
             algorithm: str) -> dict[str, float]:
    """The numeric fields of ``settings_class`` given as ``<prefix>.<field>`` parameters
    (a field not given keeps its default)."""
    options = {}
    for f in fields(settings_class):
        key = f'{prefix}.{f.name}'
        if f.type in (float, 'float') and key in parameters:
            try:
                options[f.name] = float(parameters[key])
            except (TypeError, ValueError):
                raise CompensatorConfigError(f'{algorithm}: {key} must be a number, got '
                                             f'{parameters[key]!r}') from None
    return options


def _adaptive_two_stage(parameters: Parameters, names: Sequence[str],
                        dt: float) -> Compensator:
    options = _numbers(AdaptationSettings, 'adaptation', parameters, 'adaptive_two_stage')
    two_stage = _two_stage(parameters, names, dt)
    try:
        return AdaptiveTwoStageCompensator(two_stage, AdaptationSettings(**options), dt)
    except ValueError as exc:   # a setting out of range, or of this loop's rate
        raise CompensatorConfigError(f'adaptive_two_stage: {exc}') from None


def _delays(algorithm: str, parameters: Parameters, names: Sequence[str]) -> list[float]:
    keys = [f'delay.{name}' for name in names]
    _required(algorithm, parameters, keys)
    delays = [float(parameters[k]) for k in keys]  # type: ignore[arg-type]
    for key, delay in zip(keys, delays):
        if not delay >= 0:
            raise CompensatorConfigError(f'{algorithm}: {key} must be >= 0 s (a delay to '
                                         f'compensate), got {delay:g}')
    return delays


def _check_finite(algorithm: str, parameters: Parameters) -> None:
    """Every number (and every number of a list) is finite: a NaN or infinite coefficient
    would run to the end as NaN commands, or be clipped by the limits without a word."""
    for key, value in parameters.items():
        for v in value if isinstance(value, (list, tuple)) else (value,):
            if isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isfinite(v):
                raise CompensatorConfigError(f'{algorithm}: {key} must be finite, got {value!r}')


def _polynomial(parameters: Parameters, names: Sequence[str], dt: float) -> Compensator:
    return PolynomialExtrapolation(_delays('polynomial', parameters, names), dt,
                                   int(parameters.get('extrapolation.order', 3)),
                                   int(parameters.get('extrapolation.spacing_steps', 0)))


def _inverse(parameters: Parameters, names: Sequence[str], dt: float) -> Compensator:
    return InverseCompensation(_delays('inverse', parameters, names), dt)


def _ats(parameters: Parameters, names: Sequence[str], dt: float) -> Compensator:
    settings = []
    for name in names:
        prefix = f'ats.{name}.'
        _required('ats', parameters, [prefix + 'initial'])
        initial = tuple(float(v) for v in parameters[prefix + 'initial'])
        options = {key: float(parameters[prefix + key]) for key in ('window', 'cutoff', 'min_rms')
                   if prefix + key in parameters}
        lower = parameters.get(prefix + 'lower', [v - 0.5 * abs(v) for v in initial])
        upper = parameters.get(prefix + 'upper', [v + abs(v) for v in initial])
        try:
            settings.append(AtsSettings(initial, tuple(float(v) for v in lower),
                                        tuple(float(v) for v in upper), **options))
        except (TypeError, ValueError) as exc:
            raise CompensatorConfigError(f'ats: {prefix.rstrip(".")}: {exc}') from None
    return AdaptiveTimeSeriesCompensator(settings, dt)


BUILDERS: dict[str, Callable[[Parameters, Sequence[str], float], Compensator]] = {
    'none': lambda parameters, names, dt: Passthrough(len(names)),
    'feedforward': _feedforward,
    'two_stage': _two_stage,
    'adaptive_two_stage': _adaptive_two_stage,
    'polynomial': _polynomial,
    'inverse': _inverse,
    'ats': _ats,
}
#: the feedforwards a feedback loop may be added to
WITH_FEEDBACK = ('feedforward', 'two_stage', 'adaptive_two_stage')
#: ``<feedforward>_<kind>``: a feedforward with that feedback (``feedback.kind``)
FEEDBACK_ALGORITHMS = {f'{base}_{kind}': (base, kind) for base in WITH_FEEDBACK
                       for kind in KINDS[1:]}
ALGORITHMS = tuple(BUILDERS) + tuple(FEEDBACK_ALGORITHMS)


def split_algorithm(algorithm: str, parameters: Parameters) -> tuple[str, str]:
    """(feedforward algorithm, feedback kind) of ``algorithm`` and ``feedback.kind``."""
    base, kind = FEEDBACK_ALGORITHMS.get(algorithm, (algorithm, None))
    given = str(parameters.get('feedback.kind', 'none'))
    if given not in KINDS:
        raise CompensatorConfigError(f'{algorithm}: feedback.kind must be one of '
                                     f'{list(KINDS)}, got {given!r}')
    if kind is not None and given not in ('none', kind):
        raise CompensatorConfigError(f'{algorithm}: feedback.kind {given!r} contradicts the '
                                     f'algorithm\'s {kind!r}')
    kind = kind or given
    if kind != 'none' and base not in WITH_FEEDBACK:
        raise CompensatorConfigError(f'{algorithm}: a feedback loop adds to one of '
                                     f'{list(WITH_FEEDBACK)}, not to {base}')
    return base, kind


def feedback_settings(parameters: Parameters, kind: str,
                      algorithm: str = 'feedback') -> FeedbackSettings:
    """The ``feedback.*`` parameters over :class:`FeedbackSettings`' defaults."""
    options = _numbers(FeedbackSettings, 'feedback', parameters, algorithm)
    try:
        return FeedbackSettings(kind, **options)
    except ValueError as exc:
        raise CompensatorConfigError(f'{algorithm}: {exc}') from None


def make_compensator(algorithm: str, parameters: Parameters, names: Sequence[str],
                     dt: float) -> Compensator:
    """``parameters`` are flat ROS-style names (``model.actuator_1.b0``) to values."""
    if algorithm not in ALGORITHMS:
        raise CompensatorConfigError(f'algorithm must be one of {list(ALGORITHMS)}, got '
                                     f'{algorithm!r}')
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise CompensatorConfigError(f'{algorithm}: dt must be a positive finite number of '
                                     f'seconds, got {dt!r}')
    _check_finite(algorithm, parameters)
    base, kind = split_algorithm(algorithm, parameters)
    try:
        compensator = BUILDERS[base](parameters, names, dt)
        if kind == 'none':
            return compensator
        settings = feedback_settings(parameters, kind, algorithm)
        designs = [design_feedback(model, settings, dt, name) for model, name in
                   zip(feedforward_models(parameters, names, algorithm), names)]
        return FeedbackLoop(compensator, designs)
    except CompensatorConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise CompensatorConfigError(f'{algorithm}: {exc}') from None
