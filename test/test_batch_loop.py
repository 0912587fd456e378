"""The compiled batch loop (rths_bringup.batch_loop) is the objects' loop, bit for bit: every
compensator, perturbed plants, the safety stage clipping, an adaptation that freezes and a
row that diverges and is stopped."""
from collections import deque

import numpy as np
import pytest
from conftest import short_config
from rths_bringup import batch_loop
from rths_bringup.batch import CHECK_EVERY, batch_grid, compile_batch_loop, run_batch
from rths_bringup.compare import ALGORITHMS
from rths_bringup.config import validate
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from test_adaptive_two_stage import config_with, two_stage_parameters

SIGNALS = ('desired', 'measured', 'true_position', 'command', 'structure')


def state_of(value, depth=0):
    """An object's state as comparable values: its arrays (bytes), numbers and strings,
    through its attributes and containers (four levels deep)."""
    if isinstance(value, np.ndarray):   # bit for bit (a NaN equals itself)
        return value.dtype.str, value.shape, value.tobytes()
    if isinstance(value, (float, np.generic)):
        return repr(value)
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if depth > 3 or callable(value):
        return type(value).__name__
    if isinstance(value, dict):
        return {k: state_of(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple, deque)):
        return [state_of(v, depth + 1) for v in value]
    if hasattr(value, '__dict__'):
        return {k: state_of(v, depth + 1) for k, v in vars(value).items()}
    return type(value).__name__


def both_loops(monkeypatch, cfg, runs):
    """The batch through the compiled loop (checked to be the one used), then with it
    turned off: the same signals and scores, and the objects hold the same state after."""
    pytest.importorskip('numba')
    built, objects_after = [], []
    build = batch_loop.BatchLoop.build

    def spy(ns, comps, *args, **kwargs):
        built.append(build(ns, comps, *args, **kwargs))
        objects_after.append((ns, comps, args[1], args[2]))  # and the safety stage, the bank
        return built[-1]

    monkeypatch.setattr(batch_loop.BatchLoop, 'build', spy)
    compiled = run_batch(cfg, runs, keep_signals=True, progress=False)
    assert built and built[0] is not None, 'the batch did not run through the compiled loop'
    monkeypatch.setattr(batch_loop, '_BATCH_STEPS', None)
    objects = run_batch(cfg, runs, keep_signals=True, progress=False)
    assert built[-1] is None
    for a, b in zip(compiled, objects):
        for name in SIGNALS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name),
                                          err_msg=f'{a.algorithm} {a.perturbation_seed} {name}')
        assert (a.criteria, a.limits, a.unstable_step, a.unstable_reason) == \
            (b.criteria, b.limits, b.unstable_step, b.unstable_reason)
    (ns_a, comps_a, *pieces_a), (ns_b, comps_b, *pieces_b) = objects_after
    for a, b in zip(comps_a, comps_b):
        assert state_of(a) == state_of(b), f'{type(a).__name__} after the loop'
    for a, b in zip(pieces_a, pieces_b):
        assert state_of(a) == state_of(b), f'{type(a).__name__} after the loop'
    assert ns_a.step == ns_b.step and np.array_equal(ns_a._z, ns_b._z)
    assert state_of(ns_a._forces) == state_of(ns_b._forces)
    return compiled


@pytest.mark.parametrize('max_residual', [0.01, 0.05])   # the adaptation freezes / holds
def test_every_compensator_on_perturbed_plants_with_the_safety_stage_clipping(
        monkeypatch, tmp_path, max_residual):
    params, path = two_stage_parameters(tmp_path, window=0.25, min_rms=0.0,
                                        max_residual=max_residual)
    values = dict(config_with(path, duration=1.5).values)
    values['limits'] = {**values['limits'], 'stroke': 0.004}   # m: it clips the peaks
    rows = both_loops(monkeypatch, validate(values, 'clipping'), batch_grid(
        {alg: {**params, 'algorithm': alg} for alg in ALGORITHMS}, [None, 5, 11]))
    clipped = [r.limits['actuator_1.stroke_limited_steps'] for r in rows]
    assert all(c > 0 for c in clipped) and max(clipped) < len(rows[0].command) // 4
    two_stage, adaptive = (rows[3 * ALGORITHMS.index(a)] for a in
                           ('two_stage', 'adaptive_two_stage'))
    assert np.max(np.abs(adaptive.command - two_stage.command)) > 0   # it adapted


def test_a_row_that_diverges_is_stopped_as_the_objects_stop_it(monkeypatch):
    # the two-story frame uncompensated: its loop diverges after ~5 s of band-limited noise
    cfg = short_config(duration=8.0, ground_motion__source='blwn', ground_motion__scale=0.1,
                       ground_motion__f_min=0.3)
    params = read_parameter_file(resolve_parameter_file('feedforward_two_story_nominal.yaml'))
    rows = both_loops(monkeypatch, cfg, batch_grid(
        {alg: {**params, 'algorithm': alg} for alg in ('none', 'ats', 'feedforward')}, [None]))
    none = rows[0]
    assert not none.stable and np.all(none.command[none.unstable_step + CHECK_EVERY:] == 0.0)
    assert rows[1].stable and rows[2].stable


def test_setup_compiles_the_batch_loop():
    pytest.importorskip('numba')
    assert compile_batch_loop()
    assert batch_loop._BATCH_STEPS.signatures
