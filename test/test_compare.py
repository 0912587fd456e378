"""Offline batch runs (= single runs = ROS lock-step runs) and a reduced `rths compare`."""
import json
import re

import numpy as np
import pytest
import yaml
from conftest import short_config
from rths_bringup import cli
from rths_bringup.batch import (CHECK_EVERY, BatchRun, batch_grid, merged_parameters,
                                replicate_parameters, run_batch)
from rths_bringup.compare import ComparisonSettings
from rths_bringup.config import validate, write_parameter_file
from rths_bringup.graph import run_graph
from rths_bringup.offline import run_offline
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from rths_msgs_py.bag import read_recording


def nominal(name='feedforward_benchmark_nominal.yaml'):
    return read_parameter_file(resolve_parameter_file(name))


def single(cfg, algorithm, seed):
    values = dict(cfg.values)
    values['compensator'] = dict(values['compensator'], algorithm=algorithm)
    values['plant'] = dict(values['plant'], perturbation_seed=seed)
    return validate(values, 'single run')


def assert_row_is_run(row, rec, tol=1e-9):
    for mine, theirs in ((row.desired, rec.desired_position), (row.measured, rec.measured_position),
                         (row.command, rec.command), (row.structure, rec.structure_position)):
        assert np.max(np.abs(mine - theirs)) <= tol * np.max(np.abs(theirs))


def test_replicated_parameters_cover_every_channel():
    params = {'model.actuator_1.b0': 2.0, 'model.actuator_1.a': [1.0], 'extrapolation.order': 2}
    out = replicate_parameters(params, ['actuator_1'], ['run0_0', 'run1_0'])
    assert out == {'model.run0_0.b0': 2.0, 'model.run0_0.a': [1.0], 'model.run1_0.b0': 2.0,
                   'model.run1_0.a': [1.0], 'extrapolation.order': 2}


def test_batch_rows_equal_single_offline_runs():
    cfg = short_config('benchmark_el_centro', duration=6.0)  # the record starts after 5 s
    params = nominal()
    comps = {alg: {**params, 'algorithm': alg} for alg in ('feedforward', 'inverse', 'ats')}
    rows = run_batch(cfg, batch_grid(comps, [None, 4, 9]), keep_signals=True, progress=False)
    assert [(r.algorithm, r.perturbation_seed) for r in rows] == \
        [(a, s) for a in comps for s in (None, 4, 9)]
    for row in rows[1::2]:  # a sample of the grid, every algorithm
        assert_row_is_run(row, run_offline(single(cfg, row.algorithm, row.perturbation_seed),
                                           progress=False))
    assert all(r.stable for r in rows)
    assert rows[0].criteria['actuator_1']['J4'] is not None


def test_runs_of_one_algorithm_with_their_own_parameters_equal_single_runs(tmp_path):
    """Two identifications' feedforward parameters in one batch (the rows of one compensator
    object): each row equals the single run with its own file."""
    cfg = short_config('benchmark_el_centro', duration=6.0)
    first = nominal()
    second = {**first, 'model.actuator_1.b0': 1.04 * first['model.actuator_1.b0'],
              'delay.actuator_1': 1.1 * first['delay.actuator_1']}
    runs = [BatchRun('feedforward', {**first, 'algorithm': 'feedforward'}, 4),
            BatchRun('polynomial', {**first, 'algorithm': 'polynomial'}, None),
            BatchRun('feedforward', {**second, 'algorithm': 'feedforward'}, 4),
            BatchRun('polynomial', {**second, 'algorithm': 'polynomial'}, None)]
    rows = run_batch(cfg, runs, keep_signals=True, progress=False)
    assert [(r.algorithm, r.perturbation_seed) for r in rows] == \
        [(r.label, r.perturbation_seed) for r in runs]
    assert np.max(np.abs(rows[0].command - rows[2].command)) > 1e-6  # they do differ
    for run, row, params in zip(runs, rows, (first, first, second, second)):
        path = tmp_path / f'{run.label}_{len(list(tmp_path.iterdir()))}.yaml'
        write_parameter_file(path, 'compensator', params)
        values = dict(single(cfg, run.label, run.perturbation_seed).values)
        values['compensator'] = dict(values['compensator'], parameters=str(path))
        assert_row_is_run(row, run_offline(validate(values, 'single'), progress=False))


def test_runs_of_one_algorithm_that_differ_in_a_shared_setting_get_their_own_objects():
    """Settings no actuator holds (a polynomial's order; each identification's own sensor
    noise in feedback.*) cannot be merged into one compensator object: the batch gives each
    value its own, and each row is the run alone; merging them is refused, naming the key."""
    cfg = short_config('benchmark_el_centro', duration=0.1)
    params = {**nominal(), 'algorithm': 'polynomial'}
    runs = [BatchRun('a', {**params, 'extrapolation.order': 2}),
            BatchRun('b', {**params, 'extrapolation.order': 3})]
    both = run_batch(cfg, runs, keep_signals=True, progress=False)
    alone = [run_batch(cfg, [run], keep_signals=True, progress=False)[0] for run in runs]
    assert np.max(np.abs(both[0].command - both[1].command)) > 0   # they differ
    for row, single_row in zip(both, alone):
        np.testing.assert_array_equal(row.command, single_row.command)
    with pytest.raises(ValueError, match="runs 'a' and 'b' of polynomial differ in "
                                         "extrapolation.order"):
        merged_parameters(runs, list(cfg['actuators']), [['r0'], ['r1']])


def test_batch_row_equals_a_ros_lockstep_run(tmp_path, domain_id):
    cfg = short_config()  # two-story frame over DDS, perturbed plant 3
    params = nominal('feedforward_two_story_nominal.yaml')
    rows = run_batch(cfg, batch_grid({'feedforward': {**params, 'algorithm': 'feedforward'}},
                                     [None, 3]), keep_signals=True, progress=False)
    result = run_graph(single(cfg, 'feedforward', 3), tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0
    assert_row_is_run(rows[1], read_recording(result.recording))


def test_an_unstable_run_is_stopped_and_the_others_go_on():
    # the two-story frame uncompensated: its loop diverges after ~5 s of band-limited noise
    cfg = short_config(duration=8.0, ground_motion__source='blwn', ground_motion__scale=0.1,
                       ground_motion__f_min=0.3)
    params = nominal('feedforward_two_story_nominal.yaml')
    comps = {alg: {**params, 'algorithm': alg} for alg in ('none', 'ats')}
    rows = run_batch(cfg, batch_grid(comps, [None]), keep_signals=True, progress=False)
    none, ats = rows
    assert not none.stable and 0 < none.unstable_step < cfg.n_steps
    assert 'tracking error' in none.unstable_reason
    stopped = none.unstable_step + CHECK_EVERY  # stopped at the next check, not diverging
    assert np.all(none.command[stopped:] == 0.0)
    assert np.any(none.command[:none.unstable_step] != 0.0)
    assert ats.stable and np.isfinite(ats.criteria['actuator_1']['J2'])


def test_reduced_comparison_writes_the_table_and_says_it_on_the_console(tmp_path, capsys):
    # one algorithm of each kind (none, feedforward, the two-stage and its adaptive stage,
    # a feedback loop, a peer); every one runs in the batch loop in test_batch_loop.py
    values = dict(
        cases=['two_story', 'benchmark_case_1'], records=['el_centro', 'generated'],
        algorithms=['none', 'feedforward', 'two_stage', 'adaptive_two_stage', 'two_stage_lqi',
                    'ats'],
        perturbed_plants=1, duration=8.0,
        generated={'duration': 8.0, 'f_min': 0.3, 'f_max': 10.0, 'rms': 0.5, 'seed': 7},
        identification_duration=12.0, error_model_duration=12.0,
        identification={'segment': 2.0}, error_model={'segment': 2.0}, noise_realizations=2)
    (tmp_path / 'settings.yaml').write_text(yaml.safe_dump(values))
    out = tmp_path / 'study'
    with pytest.raises(SystemExit) as code:   # as the user runs it: rths compare
        cli.main(['compare', str(tmp_path / 'settings.yaml'), '--output', str(out)])
    assert code.value.code == 0
    console = capsys.readouterr()
    assert console.out.strip() == str(out / 'results.md')
    settings = ComparisonSettings(**values)
    results = json.loads((out / 'results.json').read_text())
    rows = results['summary']
    assert len(rows) == 2 * 2 * len(settings.algorithms)
    # nominal + 1 perturbed with the first identification, the nominal with the second
    assert len(results['runs']) == len(rows) * 3
    assert all(len(files) == 2 for files in results['parameters'].values())
    assert all(r['realizations'] == 2 for r in rows
               if r['algorithm'] in ('feedforward', 'two_stage', 'adaptive_two_stage', 'ats'))
    second = [r for r in results['runs'] if r['realization'] == 1]
    assert {r['perturbation_seed'] for r in second} == {None}
    for name in ('results.md', 'results.json', 'two_story.png', 'benchmark_case_1.png'):
        assert (out / name).stat().st_size > 500, name
    table = (out / 'results.md').read_text()
    for alg in settings.algorithms:
        assert f'| {alg} |' in table
    assert '2 identification noise realizations' in table and 'J2true' in table
    ff = next(r for r in rows if r['algorithm'] == 'feedforward')
    assert ff['realization_low']['J2'] <= ff['nominal']['J2'] <= ff['realization_high']['J2']
    by = {(r['case'], r['record'], r['algorithm']): r for r in rows}
    uncompensated = by[('two_story', 'generated', 'none')]
    assert uncompensated['unstable'] == uncompensated['perturbed'] == 1   # of the perturbed
    assert uncompensated['first_unstable_time_s'] > 0
    for key, row in by.items():
        if key[2] in ('feedforward', 'two_stage', 'adaptive_two_stage', 'ats'):
            assert row['unstable'] == 0, key
            assert row['mean']['J2'] is not None and row['worst']['J2'] >= row['mean']['J2']
    assert by[('benchmark_case_1', 'el_centro', 'feedforward')]['mean']['J9'] is not None
    assert by[('two_story', 'el_centro', 'feedforward')]['mean']['J6'] is None
    # every warning on the console and in results.md: here the uncompensated two-story
    # frame's unstable runs, and whatever the identification said
    unstable, = [w for w in results['warnings'] if w.startswith('two_story/generated none: ')
                 and 'stopped as unstable' in w]
    assert int(re.search(r'(\d) of 3 runs stopped as unstable', unstable).group(1)) >= 2
    for warning in results['warnings']:
        assert f'WARNING: {warning}' in console.err and f'- {warning}' in table
    assert 'J2 (%), mean over the records' in console.err and '| two_stage |' in console.err


def test_bad_comparison_settings_are_named():
    with pytest.raises(ValueError, match='cases'):
        ComparisonSettings(cases=('three_story',))
    with pytest.raises(ValueError, match="record 'nowhere.at2'"):
        ComparisonSettings(records=('nowhere.at2',))


def test_the_compare_figure_compares_bars_by_length():
    """1.19 against 1.63 reads as what it is on a linear axis from zero (issue 22, part 7);
    an uncompensated run's 400 % is cut at the axis and written on its bar."""
    from rths_bringup.compare import case_figure
    rows = [{'case': 'c', 'record': 'r', 'algorithm': alg, 'perturbed': 2,
             'nominal_unstable': False, 'nominal': None,
             'mean': {'J2': j2, 'J2true': j2, 'J4': j2},
             'worst': {'J2': 1.1 * j2, 'J2true': 1.1 * j2, 'J4': 1.1 * j2}}
            for alg, j2 in (('two_stage', 1.19), ('feedforward', 1.63), ('ats', 1.4),
                            ('none', 400.0))]
    fig = case_figure(rows, 'c')
    for ax in fig.axes:
        assert ax.get_yscale() == 'linear' and ax.get_ylim()[0] == 0.0
        assert 1.63 < ax.get_ylim()[1] < 400.0
        assert [t.get_text() for t in ax.texts] == ['400']
        heights = sorted(b.get_height() for b in ax.patches)
        assert heights[:2] == [1.19, 1.4]


def test_the_fitted_cases_fit_their_stroke_under_every_default_record():
    """A fitted case's structure (its reference, nominal plant) stays within STROKE_FILL of
    the rig's stroke at the interface under each default record, its record scaled down
    where it would not, and the comparison says so; the benchmark's partitions keep the
    benchmark's 0.4. Unfitted, Kobe drove the two-story frame to 30 mm against its 25 mm
    stroke: every run of every compensator clipped."""
    from rths_bringup.compare import (DEFAULT_CASES, FITTED_CASES, STROKE_FILL, case_config,
                                      record_scale_notes)
    from rths_bringup.evaluation import reference_responses
    settings = ComparisonSettings()
    for case in DEFAULT_CASES:
        for record in settings.records:
            cfg = case_config(settings, case, record)
            if case not in FITTED_CASES:
                assert cfg['ground_motion.scale'] == 0.4, (case, record)
                continue
            stroke = cfg.values['limits']['stroke']
            peak = float(np.max(reference_responses(cfg, [None])[0].interface_peak))
            assert peak <= STROKE_FILL * stroke * 1.001, (case, record, peak)
    notes = record_scale_notes(settings)
    kobe, = [n for n in notes if n.startswith('two_story/kobe: ')]
    assert 'not 0.2' in kobe and '25 mm stroke' in kobe
    assert not [n for n in notes if n.startswith('two_story/el_centro')]  # 18 mm: within
