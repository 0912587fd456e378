"""Wall time of the RTHS benchmark's robustness sweep with every compensator, and the batch
runner's speed against running the same runs one by one (measured in the same run).

    source env.sh && python benchmarks/compare_sweep.py [--plants 20] [--processes 2]

The sweep: the benchmark's four partition cases x El Centro, Kobe and Morgan Hill (x0.4, full
length with their 5 s of zeros, ~44 s each at 4096 Hz) x (nominal + 20 perturbed plants) x
every compensator, after identifying the benchmark rig from recordings: exactly what
``rths compare`` runs for those cases and records. The baseline: the first few seconds of
one case, every compensator on 3 plants, as single offline runs (rths_bringup.offline)
against one batch.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rths_bringup.batch import batch_grid, run_batch
from rths_bringup.compare import ComparisonSettings, case_config, run_comparison
from rths_bringup.config import validate
from rths_bringup.offline import run_offline
from rths_compensator.parameters import read_parameter_file


def batch_speedup(parameters: Path, seconds: float = 6.0) -> tuple[float, float, int]:
    settings = ComparisonSettings(cases=('benchmark_case_1',), records=('el_centro',),
                                  perturbed_plants=2, duration=seconds)
    cfg = case_config(settings, 'benchmark_case_1', 'el_centro', parameters)
    params = read_parameter_file(parameters)
    comps = {alg: {**params, 'algorithm': alg} for alg in settings.algorithms}
    t0 = time.monotonic()
    run_batch(cfg, batch_grid(comps, settings.seeds), progress=False)
    batch = time.monotonic() - t0
    t0 = time.monotonic()
    for alg in comps:
        for seed in settings.seeds:
            values = dict(cfg.values)
            values['compensator'] = dict(values['compensator'], algorithm=alg)
            values['plant'] = dict(values['plant'], perturbation_seed=seed)
            run_offline(validate(values, 'baseline'), progress=False)
    single = time.monotonic() - t0
    return single, batch, len(comps) * len(settings.seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--plants', type=int, default=20, help='perturbed plants per case')
    parser.add_argument('--processes', type=int, default=2)
    parser.add_argument('--output', help='report folder (default: a temporary one)')
    args = parser.parse_args()
    out = Path(args.output or tempfile.mkdtemp(prefix='rths_sweep_'))
    settings = ComparisonSettings(cases=tuple(f'benchmark_case_{i}' for i in (1, 2, 3, 4)),
                                  records=('el_centro', 'kobe', 'morgan_hill'),
                                  perturbed_plants=args.plants, processes=args.processes)
    t0 = time.monotonic()
    results = run_comparison(settings, out)
    wall = time.monotonic() - t0
    runs = len(results['runs'])
    steps = sum(r['steps'] for r in results['runs'])
    single, batch, n = batch_speedup(Path(results['parameters']['benchmark'][0]))
    print(f'robustness sweep: 4 cases x 3 records x {args.plants + 1} plants x '
          f'{len(settings.algorithms)} compensators, and the nominal plant for '
          f'{settings.noise_realizations - 1} more identifications = {runs} runs, '
          f'{steps / 1e6:.0f} M run-steps')
    print(f'  wall time {wall:.0f} s ({wall / 60:.1f} min) on {args.processes} process(es), '
          f'identification {results["identification_wall_time_s"]:.0f} s; '
          f'{steps / (wall - results["identification_wall_time_s"]):.0f} run-steps/s')
    print(f'  batch vs one by one ({n} runs of 6 s): {single:.1f} s / {batch:.1f} s = '
          f'{single / batch:.1f}x')
    print(f'  report: {out / "results.md"}')


if __name__ == '__main__':
    main()
