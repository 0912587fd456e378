"""Wall time of the `rths compare` defaults, and what the sweep engine gains, measured in the
same invocation.

    source env.sh && python benchmarks/compare_sweep.py [--processes 2] [--sample 4]
                                                        [--skip-sweep] [--output DIR]

1. The defaults (every compensator on the two-story frame and the benchmark's four
   partition cases x four records x 21 plants, each rig identified three times), into a
   fresh folder: wall time, runs and runs per second.
2. The engine against the one before it, on a sample (``--sample`` seconds of benchmark
   case 1 under El Centro and Kobe, every compensator, 21 plants, three identifications'
   parameters): today's one batch per (case, record) holding every identification's runs,
   against one batch per (case, record, identification), as the engine ran them before;
   the compiled batch loop against the same objects stepped from Python (each object's
   kernel called once per step: the engine before it); and one local worker against two on
   benchmark case 1's batches under every default record, whole (the defaults' own batches
   of that case). (There is no numpy path to compare with: each step is written once, and
   ``RTHS_COMPILED=0`` runs the same functions as Python, for debugging.)
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rths_bringup import batch_loop
from rths_bringup.batch import BatchRun, run_batch
from rths_bringup.compare import ComparisonSettings, case_config, identify_rigs, \
    run_comparison
from rths_bringup.sweep import run_batches
from rths_compensator.parameters import read_parameter_file


def _sample_job(job: tuple) -> list[dict]:
    settings, record, runs = job
    cfg = case_config(settings, 'benchmark_case_1', record)
    return [{'J2': r.criteria['actuator_1']['J2']}
            for r in run_batch(cfg, runs, progress=False)]


def sample_jobs(files: list[Path], seconds: float | None, merged: bool = True,
                records: tuple[str, ...] = ('el_centro', 'kobe')) -> list[tuple]:
    """The sample's batches: one per record holding every identification's runs, or one
    per (record, identification); ``seconds`` None: each record whole, the longest first."""
    settings = ComparisonSettings(cases=('benchmark_case_1',), records=records,
                                  duration=seconds, noise_realizations=len(files))
    records = sorted(records, key=lambda rec: -case_config(settings, 'benchmark_case_1',
                                                           rec).n_steps)
    params = [read_parameter_file(f) for f in files]

    def runs(realizations) -> list[BatchRun]:
        return [BatchRun(alg, {**params[r], 'algorithm': alg}, seed) for r in realizations
                for alg in settings.algorithms
                for seed in (settings.seeds if r == 0 else [None])]

    if merged:
        return [(settings, rec, runs(range(len(files)))) for rec in records]
    return [(settings, rec, runs([r])) for rec in records for r in range(len(files))]


def timed(jobs: list[tuple], processes: int) -> float:
    t0 = time.monotonic()
    run_batches(_sample_job, jobs, [f'sample {i}' for i in range(len(jobs))],
                lambda i, result: None, processes=processes, log=lambda m: None)
    return time.monotonic() - t0


def engine_sample(files: list[Path], seconds: float) -> None:
    timings = {}
    for label, jobs in (('one batch per (case, record)', sample_jobs(files, seconds)),
                        ('one batch per (case, record, identification)',
                         sample_jobs(files, seconds, merged=False))):
        timings[label] = timed(jobs, 1)
        n = sum(len(j[2]) for j in jobs)
        print(f'  {label}: {len(jobs)} batches, {n} runs of {seconds:g} s in '
              f'{timings[label]:.1f} s ({n / timings[label]:.1f} runs/s)', flush=True)
    merged_1, split_1 = timings.values()
    batch_loop.BatchLoop.enabled = False   # each object's kernel called from Python, per step
    try:
        objects_1 = timed(sample_jobs(files, seconds), 1)
    finally:
        batch_loop.BatchLoop.enabled = True
    print(f'  one batch per (case, record), the objects stepped from Python (one kernel call '
          f'each per step, the loop before the compiled one): {objects_1:.1f} s', flush=True)
    # the workers on whole records: the sample's batches are too short to gain on two
    # workers' start (spawning, loading the kernels from numba's cache)
    whole = sample_jobs(files, None, records=ComparisonSettings().records)
    runs = sum(len(j[2]) for j in whole)
    one, two = timed(whole, 1), timed(whole, 2)
    print(f'  benchmark case 1 under every default record, whole ({len(whole)} batches, '
          f'{runs} runs): 1 worker (this process) {one:.1f} s, 2 workers (a process pool) '
          f'{two:.1f} s', flush=True)
    print(f'  engine: {split_1:.1f} s / {merged_1:.1f} s = {split_1 / merged_1:.2f}x faster '
          f'than a batch per identification; compiled loop: {objects_1:.1f} s / '
          f'{merged_1:.1f} s = {objects_1 / merged_1:.2f}x faster than the objects stepped '
          f'from Python; 1 -> 2 local workers '
          f'(whole records): {one:.1f} s / {two:.1f} s = {one / two:.2f}x')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--processes', type=int, default=2)
    # 8 s: the adaptive compensators refit every step once their 1-2 s windows are full;
    # a 4 s sample was mostly their filling, and hid what their refits cost
    parser.add_argument('--sample', type=float, default=8.0,
                        help='seconds of each sample run (the engine comparison)')
    parser.add_argument('--skip-sweep', action='store_true',
                        help='only the engine comparison (identifies the benchmark rig)')
    parser.add_argument('--output', help='report folder (default: a temporary one)')
    args = parser.parse_args()
    out = Path(args.output or tempfile.mkdtemp(prefix='rths_sweep_'))
    if args.skip_sweep:  # the benchmark rig's identifications only (found again in --output)
        files = identify_rigs(ComparisonSettings(cases=('benchmark_case_1',),
                                                 processes=args.processes), out)
    else:
        t0 = time.monotonic()
        results = run_comparison(ComparisonSettings(processes=args.processes), out)
        wall = time.monotonic() - t0
        runs = len(results['runs'])
        steps = sum(r['steps'] for r in results['runs'])
        print(f'rths compare defaults: {runs} runs ({steps / 1e6:.0f} M run-steps) in '
              f'{wall:.0f} s ({wall / 60:.1f} min) on {args.processes} process(es), '
              f'identification {results["identification_wall_time_s"]:.0f} s: '
              f'{runs / wall:.2f} runs/s; report {out / "results.md"}', flush=True)
        files = {rig: [Path(p) for p in found] for rig, found in results['parameters'].items()}
    print(f'engine sample ({args.sample:g} s of benchmark case 1, El Centro and Kobe, every '
          'compensator, 21 plants, 3 identifications):', flush=True)
    engine_sample(files['benchmark'], args.sample)


if __name__ == '__main__':
    main()
