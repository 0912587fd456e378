"""Sweeps that resume and grow, and the same sweep on a Dask cluster."""
import json

import pytest
from rths_bringup import batch, compare, sweep
from rths_bringup.compare import ComparisonSettings, run_comparison
from rths_bringup.sweep import BatchStore, SweepError, run_batches
from rths_compensator.parameters import resolve_parameter_file


def settings(**overrides):
    """The two-story rig with its nominal parameter file (no identification), 3 s records."""
    values = dict(cases=('two_story',), records=('el_centro', 'generated'),
                  algorithms=('none', 'feedforward', 'ats'), perturbed_plants=1, duration=3.0,
                  generated={'duration': 3.0, 'f_min': 0.3, 'f_max': 10.0, 'rms': 0.5,
                             'seed': 7},
                  noise_realizations=1, processes=1,
                  parameters={'two_story': str(resolve_parameter_file(
                      'feedforward_two_story_nominal.yaml'))})
    return ComparisonSettings(**{**values, **overrides})


def without_wall_times(results):
    return [{k: v for k, v in r.items() if k != 'batch_wall_time_s'} for r in results['runs']]


class CountingBatches:
    """run_batch, counting the runs it is given; ``fail_on`` (a record) raises instead."""

    def __init__(self, monkeypatch, fail_on=None):
        self.runs, self.fail_on, real = [], fail_on, batch.run_batch

        def counted(cfg, runs, **kwargs):
            if self.fail_on and self.fail_on in cfg['name']:
                raise RuntimeError('the machine went down')
            self.runs += [(cfg['name'], r.label, r.perturbation_seed) for r in runs]
            return real(cfg, runs, **kwargs)

        monkeypatch.setattr(compare, 'run_batch', counted)


def test_an_interrupted_study_resumes_without_redoing_finished_batches(tmp_path, monkeypatch):
    fresh = run_comparison(settings(), tmp_path / 'fresh')
    study = tmp_path / 'study'
    first = CountingBatches(monkeypatch, fail_on='generated')
    with pytest.raises(SweepError, match='batch two_story_generated_.* failed: RuntimeError: '
                                         'the machine went down'):
        run_comparison(settings(), study)
    assert {name for name, _, _ in first.runs} == {'two_story_el_centro'}
    assert len(list((study / 'batches').glob('*.json'))) == 1  # what finished is kept
    again = CountingBatches(monkeypatch)
    resumed = run_comparison(settings(), study)
    assert {name for name, _, _ in again.runs} == {'two_story_generated'}
    assert resumed['runs_found'] == 3 * 2
    assert without_wall_times(resumed) == without_wall_times(fresh)
    assert resumed['summary'] == fresh['summary']
    assert (study / 'results.md').read_text().split('Wall time')[1].split('\n', 1)[1] == \
        (tmp_path / 'fresh' / 'results.md').read_text().split('Wall time')[1].split('\n', 1)[1]


def test_a_study_grows_by_what_it_lacks_only(tmp_path, monkeypatch):
    study = tmp_path / 'study'
    run_comparison(settings(records=('el_centro',)), study)
    grown = CountingBatches(monkeypatch)
    results = run_comparison(settings(records=('el_centro',), perturbed_plants=2,
                                      algorithms=('none', 'feedforward', 'ats', 'polynomial')),
                             study)
    # the new plant with every compensator, and the new compensator on the old plants
    assert sorted(grown.runs, key=str) == sorted(
        [('two_story_el_centro', alg, 2) for alg in ('none', 'feedforward', 'ats')]
        + [('two_story_el_centro', 'polynomial', seed) for seed in (None, 1, 2)], key=str)
    assert len(results['runs']) == 4 * 3 and results['runs_found'] == 3 * 2
    # a changed setting is a new run, not an old one found
    changed = CountingBatches(monkeypatch)
    run_comparison(settings(records=('el_centro',), duration=2.0), study)
    assert len(changed.runs) == 3 * 2
    # and so is a run of other code (the study resumed after an upgrade)
    assert len(sweep.code_version()) == 20
    monkeypatch.setattr(sweep, 'code_version', lambda: 'another version')
    upgraded = CountingBatches(monkeypatch)
    assert run_comparison(settings(records=('el_centro',), duration=2.0), study)[
        'runs_found'] == 0
    assert len(upgraded.runs) == 3 * 2


def test_an_identification_cut_short_is_moved_aside_and_run_again(tmp_path, monkeypatch,
                                                                    capsys):
    """A study stopped mid-identification left a recording, and no stamp of its inputs:
    resumed, that folder is kept beside (a recording is never overwritten) and the rig is
    identified afresh; a finished one is found by its stamp."""
    job = compare._identification_jobs(settings(parameters={}), tmp_path)[0]
    partial = job.folder / 'tests' / 'identification_w50' / 'recording'
    partial.mkdir(parents=True)
    (partial / 'recording_0.mcap').write_bytes(b'cut short')
    calls = []

    def identify(dt, plant, limits, out, *args, **kwargs):
        calls.append(out)
        assert not (out / 'tests').exists()   # the rig's folder is its own again
        (out / 'two_stage.yaml').parent.mkdir(parents=True, exist_ok=True)
        (out / 'two_stage.yaml').write_text('identified')
        return None, out / 'two_stage.yaml', None, None

    monkeypatch.setattr(compare, 'identify_rig', identify)
    assert compare._identify_job(job) == [{'file': str(job.folder / 'two_stage.yaml'),
                                           'found': False}]
    aside = [p for p in tmp_path.rglob('*superseded*') if p.is_dir()]
    assert len(aside) == 1 and (aside[0] / 'tests' / 'identification_w50' / 'recording' /
                                'recording_0.mcap').read_bytes() == b'cut short'
    assert 'moved to' in capsys.readouterr().err
    assert compare._identify_job(job)[0]['found'] and len(calls) == 1


def test_an_unreadable_batch_file_is_run_again(tmp_path, capsys):
    store = BatchStore(tmp_path)
    store.write('good', [{'fingerprint': 'a', 'value': 1}])
    (tmp_path / 'broken.json').write_text('[{"fingerprint": "b", ')  # cut off mid-write
    assert store.runs() == {'a': {'fingerprint': 'a', 'value': 1}}
    assert 'broken.json cannot be read' in capsys.readouterr().err


def test_a_reduced_sweep_on_a_two_worker_dask_cluster_equals_the_local_one(tmp_path):
    distributed = pytest.importorskip('dask.distributed')
    local = run_comparison(settings(processes=2), tmp_path / 'local')
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        on_dask = run_comparison(settings(processes=2, scheduler=cluster.scheduler_address),
                                 tmp_path / 'dask')
    assert without_wall_times(on_dask) == without_wall_times(local)
    assert json.loads((tmp_path / 'dask' / 'results.json').read_text())['summary'] == \
        json.loads((tmp_path / 'local' / 'results.json').read_text())['summary']


def test_a_scheduler_that_is_not_one_is_named():
    with pytest.raises(ValueError, match='scheduler must be none'):
        settings(scheduler='my-laptop')


def test_a_sweep_without_a_single_score_still_writes_its_figures(tmp_path):
    """0.5 s of El Centro, which starts with 5 s of zeros: no run has a J4, and the figure
    says so instead of failing on a log axis with nothing to show (J4 here)."""
    nominal = str(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    results = run_comparison(settings(cases=('benchmark_case_1',), records=('el_centro',),
                                      duration=0.5, perturbed_plants=0, algorithms=('none',),
                                      parameters={'benchmark': nominal}), tmp_path)
    assert results['summary'][0]['nominal']['J4'] is None  # the reference has not moved
    assert (tmp_path / 'benchmark_case_1.png').stat().st_size > 500


def test_the_time_to_go_weighs_the_jobs_by_their_cost(monkeypatch):
    clock = iter([0.0, 30.0, 40.0])   # start, after the first job, after the second
    monkeypatch.setattr(sweep.time, 'monotonic', lambda: next(clock))
    lines = []
    run_batches(lambda job: [job], [3, 1], ['long', 'short'], lambda i, r: None,
                log=lines.append, costs=[3.0, 1.0], kind='identification')
    assert lines == ['identification 1/2 done (long); 30 s so far, about 10 s to go',
                     'identification 2/2 done (short); 40 s so far, about 0 s to go']
