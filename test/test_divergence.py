"""A diverging test is stopped (issue 23, part 6): the batch's rule (a tracking error beyond
the reference interface peak + 1 mm, or a non-finite one) and persistent clipping end a run,
offline as the NS node does, with the step, the figures and a non-zero exit."""
import numpy as np
import pytest
from conftest import short_config
from rths_bringup.evaluation import ReferenceResponse, divergence_parameters, \
    reference_response
from rths_bringup.health import run_warnings
from rths_bringup.offline import run_offline
from rths_numerical.divergence import (BEYOND_BOUND, CLIPPING_WINDOW, DIVERGENCE_MARGIN,
                                       EXIT_DIVERGED, MAX_CLIPPED_FRACTION, NON_FINITE,
                                       ClippingWatch, divergence_bound, divergence_code,
                                       divergence_message)

DT = 1 / 1024
GROUND = {'source': 'blwn', 'rms': 0.2, 'f_max': 20.0}


def test_the_rule_is_the_reference_peak_and_a_millimetre():
    bound = divergence_bound([0.01, 0.02])
    np.testing.assert_allclose(bound, [0.01 + DIVERGENCE_MARGIN, 0.02 + DIVERGENCE_MARGIN])
    desired = np.array([0.0, 0.0])
    assert divergence_code(desired, np.array([0.0109, -0.0209]), bound) == 0
    assert divergence_code(desired, np.array([0.0, -0.0211]), bound) == BEYOND_BOUND
    assert divergence_code(desired, np.array([np.nan, 0.0]), bound) == NON_FINITE
    said = divergence_message(512, DT, ['a', 'b'], desired, np.array([0.0, -0.0211]), bound)
    assert said.startswith('diverged at step 512 (0.500 s): b: tracking error 21.10 mm, '
                           'beyond the bound 21.00 mm (the reference interface peak + 1 mm)')
    said = divergence_message(3, DT, ['a', 'b'], desired, np.array([0.0, np.inf]), bound)
    assert 'b: measured inf m for a desired 0.0 m' in said


def test_clipping_most_steps_of_a_window_stops_the_run():
    watch = ClippingWatch(['a', 'b'], DT)
    window = int(np.ceil(CLIPPING_WINDOW / DT))
    counts = lambda a, b: {'a.stroke_limited_steps': a, 'a.velocity_limited_steps': 0,  # noqa
                           'b.stroke_limited_steps': b, 'b.force_limited_steps': 0}
    assert watch.update('compensator', window // 2, counts(window // 2, 0)) is None  # short
    assert watch.update('compensator', window, counts(window // 2, 0)) is None  # at a half
    assert watch.update('numerical_substructure', 2 * window, {'ticks': '9'}) is None
    clipped = int(MAX_CLIPPED_FRACTION * window) + 1
    said = watch.update('compensator', 2 * window, counts(window // 2, clipped))
    assert said.startswith(f'diverged at step {2 * window} (1.000 s): compensator clipped '
                           f"b's command on {clipped} of the last {window} steps")
    # each node is its own: another stage's first look covers the run from its start
    assert watch.update('actuator', 2 * window, counts(0, window + 1)) is not None


def test_offline_stops_at_the_first_step_beyond_the_bound():
    cfg = short_config(ground_motion=GROUND)
    ref = reference_response(cfg)
    whole = run_offline(cfg, progress=False, reference=ref)  # stable: it runs to its end
    assert whole.steps[-1] == cfg.n_steps and whole.diagnostics[-1]['values']['state'] == \
        'finished'
    # a bound of half its largest tracking error: the first error beyond it stops the run
    tight = ReferenceResponse(ref.dof_names, ref.displacement, np.full_like(
        ref.interface_peak, 0.5 * np.abs(whole.measured_position - whole.desired_position).max()
        - DIVERGENCE_MARGIN))
    bound = divergence_parameters(cfg, tight)['divergence_bound']
    rec = run_offline(cfg, progress=False, reference=tight)
    error = np.abs(rec.measured_position - rec.desired_position)[:, 0]
    last = int(rec.steps[-1])
    assert 0 < last < cfg.n_steps and error[last] > bound[0] >= error[:last].max()
    np.testing.assert_array_equal(rec.measured_position, whole.measured_position[:last + 1])
    end = rec.diagnostics[-1]
    assert end['values'] == {'state': 'failed', 'last_step': str(last),
                             'exit_code': str(EXIT_DIVERGED)}
    assert rec.structure_position.shape[0] == len(rec.steps) == last + 1
    assert run_warnings(rec)[0] == f'the run was stopped: {end["message"]}'
    assert end['message'].startswith(f'diverged at step {last} ')


def test_offline_stops_a_run_clipped_most_of_the_time():
    cfg = short_config(ground_motion=GROUND, duration=2.0, limits__stroke=1e-6)
    rec = run_offline(cfg, progress=False)
    end = rec.diagnostics[-1]
    assert end['values']['state'] == 'failed', end
    assert 'compensator clipped actuator_1\'s command on' in end['message']
    assert rec.steps[-1] < cfg.n_steps


def test_an_actuator_test_has_no_divergence_stop():
    from conftest import yaml_values
    from rths_bringup.config import BUILTIN_CONFIGS, validate
    tests = [name for name in BUILTIN_CONFIGS
             if yaml_values(name).get('trajectory', {}).get('kind', 'none') != 'none']
    assert tests, BUILTIN_CONFIGS
    cfg = validate(yaml_values(tests[0]), tests[0])
    assert divergence_parameters(cfg) == {}


@pytest.mark.parametrize('values, message', [
    ([0.01, 0.02], 'one value or one per actuator'), ([-0.01], '>= 0'),
    ([float('nan')], 'one value or one per actuator')])
def test_the_node_refuses_a_bound_it_cannot_use(values, message):
    from rths_numerical.node import _bound
    with pytest.raises(ValueError, match='divergence_bound') as refused:
        _bound(values, ['actuator_1'])
    assert message in str(refused.value)
    assert _bound([0.0], ['a', 'b']) is None
    np.testing.assert_array_equal(_bound([0.5], ['a', 'b']), [0.5, 0.5])
