"""Only finite numbers, in range, reach a run (issue 12, part 3): a NaN or infinite
coefficient in a compensator parameter file, second-stage sections included, is refused
before the run, naming the key; so are a negative delay, a step count that cannot be held,
and a non-finite duration or dt."""
import math

import pytest
from conftest import short_config
from rths_bringup.config import ConfigError, MAX_STEPS
from rths_compensator.parameters import nest
from rths_compensator.registry import CompensatorConfigError, make_compensator

import yaml

FF = {'model.actuator_1.b0': 3.7e6, 'model.actuator_1.a': [3.68e6, 8.8e4, 284.4]}
TS = {**FF, 'second_stage.actuator_1.sos': [1.0, 0.1, 0.0, 1.0, 0.1, 0.0],
      'second_stage.actuator_1.lead': 1e-3}


def write(tmp_path, flat, name='params.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(flat)}}))
    return str(path)


@pytest.mark.parametrize('algorithm, key, index', [
    ('feedforward', 'model.actuator_1.b0', None),
    ('feedforward', 'model.actuator_1.a', 1),
    ('two_stage', 'second_stage.actuator_1.sos', 4),
    ('two_stage', 'second_stage.actuator_1.lead', None),
])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_a_non_finite_coefficient_is_refused_before_the_run(tmp_path, algorithm, key, index,
                                                             bad):
    params = {k: (list(v) if isinstance(v, list) else v) for k, v in TS.items()}
    if index is None:
        params[key] = bad
    else:
        params[key][index] = bad
    path = write(tmp_path, params)
    with pytest.raises(ConfigError, match=f'{key} must be finite'):
        short_config(compensator__algorithm=algorithm, compensator__parameters=path)
    with pytest.raises(CompensatorConfigError, match=key):
        make_compensator(algorithm, params, ['actuator_1'], 1 / 1024)


def test_the_good_file_passes(tmp_path):
    cfg = short_config(compensator__algorithm='two_stage',
                       compensator__parameters=write(tmp_path, TS))
    assert cfg['compensator.algorithm'] == 'two_stage'


def test_a_negative_delay_is_refused(tmp_path):
    path = write(tmp_path, {'delay.actuator_1': -0.01})
    for algorithm in ('polynomial', 'inverse'):
        with pytest.raises(ConfigError, match=r'delay.actuator_1 must be >= 0 s'):
            short_config(compensator__algorithm=algorithm, compensator__parameters=path)


@pytest.mark.parametrize('overrides, match', [
    ({'duration': math.inf}, 'duration must be a finite number'),
    ({'dt': math.nan}, 'dt must be a finite number'),
    ({'duration': 1e9}, r'steps, more than 1e\+07'),
    ({'dt': 1e-9}, 'finer than any loop can run'),
    ({'limits__stroke': math.inf}, 'limits.stroke must be a finite number'),
])
def test_durations_and_steps_that_cannot_run_are_refused_with_the_figure(overrides, match):
    with pytest.raises(ConfigError, match=match):
        short_config(**overrides)


def test_the_step_bound_is_generous():
    # a 4096 Hz test of 40 minutes fits
    assert 40 * 60 * 4096 < MAX_STEPS
