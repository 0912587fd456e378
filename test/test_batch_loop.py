"""The compiled batch loop (rths_bringup.batch_loop) is the objects' loop, bit for bit: every
compensator, perturbed plants, the safety stage clipping, an adaptation that freezes and a
row that diverges and is stopped."""
from collections import deque

import numpy as np
import pytest
from conftest import short_config
from rths_bringup import batch_loop
from rths_bringup.batch import CHECK_EVERY, BatchRun, batch_grid, compile_batch_loop, run_batch
from rths_bringup.compare import ALGORITHMS
from rths_bringup.config import validate
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from test_adaptive_two_stage import config_with, two_stage_parameters

SIGNALS = ('desired', 'measured', 'true_position', 'command', 'structure')


def all_compensators(channels: int, dt: float) -> list:
    """One object of every registered compensator class (the feedback loop's on two_stage),
    on ``channels`` channels."""
    from rths_bringup.batch import replicate_parameters
    from rths_compensator.registry import BUILDERS, make_compensator
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    params['second_stage.actuator_1.sos'] = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    names = [f'channel_{i}' for i in range(channels)]
    params = replicate_parameters(params, ['actuator_1'], names)
    return [make_compensator(alg, {**params, 'algorithm': alg}, names, dt)
            for alg in (*BUILDERS, 'two_stage_lqi')]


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
    monkeypatch.setattr(batch_loop.BatchLoop, 'enabled', False)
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
    assert ns_a.step == ns_b.step and state_of(ns_a) == state_of(ns_b)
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


@pytest.mark.parametrize('plant', [
    {'plant__transport_delay': 0.0017, 'plant__controller_rate': 4096.0},
    {'plant__valve_supply_force': 3.0e4, 'plant__transport_delay': 2 / 1024},
], ids=['delay-and-sub-steps', 'valve-law'])
def test_a_plant_with_delay_sub_steps_or_the_valve_law_runs_in_the_loop(monkeypatch, plant):
    cfg = short_config(duration=1.0, **plant)
    params = read_parameter_file(resolve_parameter_file('feedforward_two_story_nominal.yaml'))
    rows = both_loops(monkeypatch, cfg, batch_grid(
        {alg: {**params, 'algorithm': alg} for alg in ('none', 'feedforward', 'ats')},
        [None, 3]))
    assert all(r.stable for r in rows)
    assert np.max(np.abs(rows[0].measured - rows[2].measured)) > 0


#: the classes the two-objects test doubles, a fixed one and one that adapts (every class
#: once is the clipping test's loop; every class twice took 73-108 s to compile, three
#: classes twice 95 s, these two 28 s)
TWICE = ('two_stage', 'ats')


def test_two_objects_of_a_class_in_one_loop(monkeypatch, tmp_path):
    """The loop holds any number of objects of any class: two algorithms twice (two groups,
    one object each, their own parameters), each row its objects' loop's."""
    params, path = two_stage_parameters(tmp_path, window=0.25, min_rms=0.0)
    values = dict(config_with(path, duration=1.0).values)
    values['limits'] = {**values['limits'], 'stroke': 0.004}
    initial = params['ats.actuator_1.initial']
    other = {**params, 'adaptation.window': 0.5, 'delay.actuator_1': 0.02,
             'ats.actuator_1.initial': [initial[0], 0.9 * initial[1], initial[2]]}
    runs = [BatchRun(f'{alg} {group}', {**p, 'algorithm': alg}, seed, group)
            for alg in TWICE for group, p in (('a', params), ('b', other))
            for seed in (None, 5)]
    built = []
    build = batch_loop.BatchLoop.build

    def spy(ns, comps, *args, **kwargs):
        built.append([type(c).__name__ for c in comps])
        return build(ns, comps, *args, **kwargs)

    monkeypatch.setattr(batch_loop.BatchLoop, 'build', spy)
    rows = both_loops(monkeypatch, validate(values, 'twice'), runs)
    assert len(built[0]) == 2 * len(TWICE) and len(set(built[0])) == len(TWICE)
    by_label = {(r.algorithm, r.perturbation_seed): r for r in rows}
    differs = [alg for alg in TWICE if not np.array_equal(
        by_label[f'{alg} a', 5].command, by_label[f'{alg} b', 5].command)]
    assert differs == ['ats']  # its own parameters; two_stage's are shared


def test_setup_compiles_the_batch_loop():
    pytest.importorskip('numba')
    assert compile_batch_loop()
    assert batch_loop.batch_steps.signatures
