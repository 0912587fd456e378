"""``rths compare``: every compensator on the same rigs, records and criteria, on the nominal
plant and on seeded perturbed plants (the RTHS benchmark's robustness study).

Per rig (the two-story frame's, the benchmark's) the compensators' parameters are
identified from recordings on the nominal plant, as ``rths validate`` does (W50 test
-> G_m, delay, ATS start; W40 first-stage test -> G_e): designed on the nominal plant,
then run unchanged on every perturbed one. Each (partition case, record) is one offline
batch (:mod:`rths_bringup.batch`) of every compensator on every plant; batches run in
parallel processes. The identification is repeated with ``noise_realizations`` draws of
the sensor noise: the first realization's parameters run on every plant; the others on the
nominal plant (rows of the same batch), so the tables can say how far a verdict moves with
the noise the identification happened to see. Output: ``results.json`` (every run),
``results.md`` (the tables: compensator x record x criteria, nominal, mean and worst over
the perturbed plants, and the spread over the realizations), and one PNG per partition
case.
"""
from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rths_msgs_py.yaml_files import load_yaml
from rths_compensator.identification import ErrorModelSettings, IdentificationSettings
from rths_compensator.parameters import read_parameter_file
from rths_numerical.ground_motion import BUILTIN_RECORDS, load_ground_motion

from rths_bringup.batch import BatchRun, run_batch
from rths_bringup.config import RunConfig, builtin_config_path, settings_values, validate
from rths_bringup.metrics import CRITERIA, NOISE_CRITERIA
from rths_bringup.validate import identify_rig

#: partition case -> (base built-in configuration, structure, record scale relative to the
#: benchmark's 0.4: the two-story rig's 25 mm stroke takes El Centro at 0.2)
CASES = {
    'two_story': ('two_story_el_centro', 'two_story_frame', 0.5),
    **{f'benchmark_case_{i}': ('benchmark_el_centro', f'benchmark_case_{i}', 1.0)
       for i in (1, 2, 3, 4)},
}
ALGORITHMS = ('none', 'feedforward', 'two_stage', 'adaptive_two_stage', 'polynomial', 'inverse',
              'ats')
#: what the tables show per run: J1-J9, then J2true / J3true against the plant's true
#: displacement, the noise-corrected J2 and the noise floor (metrics.NOISE_CRITERIA)
SCORES = CRITERIA + NOISE_CRITERIA


@dataclass
class ComparisonSettings:
    """What ``rths compare`` sweeps. ``records``: built-in names, ``generated`` (band-limited
    noise from ``generated``), or paths to AT2 / two-column files (each at ``scale``)."""

    cases: tuple[str, ...] = tuple(CASES)
    records: tuple[str, ...] = ('el_centro', 'kobe', 'morgan_hill', 'generated')
    algorithms: tuple[str, ...] = ALGORITHMS
    perturbed_plants: int = 20
    first_seed: int = 1
    scale: float = 0.4                       # the benchmark's record scaling
    duration: float | None = None            # s; None: each record's own length
    generated: dict = field(default_factory=lambda: {
        'duration': 40.0, 'f_min': 0.3, 'f_max': 10.0, 'rms': 0.5, 'seed': 7})
    processes: int = 2
    #: identifications of each rig, each with its own draw of sensor noise (>= 1)
    noise_realizations: int = 3
    identification_duration: float = 20.0
    error_model_duration: float = 20.0
    identification: dict = field(default_factory=dict)   # IdentificationSettings fields
    error_model: dict = field(default_factory=dict)      # ErrorModelSettings fields
    #: rig name ('two_story', 'benchmark') -> a parameter file to use instead of identifying
    parameters: dict = field(default_factory=dict)
    #: run-configuration ``plant`` keys over each case's own (servo_hydraulic.*, noise, ...),
    #: for the identification and every run: another lab's actuator
    plant: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.cases, self.records = tuple(self.cases), tuple(self.records)
        self.algorithms = tuple(self.algorithms)
        for label, given, known in (('cases', self.cases, CASES),
                                    ('algorithms', self.algorithms, ALGORITHMS)):
            bad = [g for g in given if g not in known]
            if bad or not given:
                raise ValueError(f'compare: {label} must be a non-empty list of {list(known)}, '
                                 f'got {list(given)}')
        for record in self.records:
            if record not in BUILTIN_RECORDS and record != 'generated' and \
                    not Path(record).is_file():
                raise ValueError(f'compare: record {record!r} is neither built-in '
                                 f'({", ".join(BUILTIN_RECORDS)}), generated, nor a file')
        if self.perturbed_plants < 0:
            raise ValueError(f'compare: perturbed_plants must be >= 0, got '
                             f'{self.perturbed_plants}')
        if self.processes < 1:
            raise ValueError(f'compare: processes must be >= 1, got {self.processes}')
        if self.noise_realizations < 1:
            raise ValueError(f'compare: noise_realizations must be >= 1, got '
                             f'{self.noise_realizations}')
        if not isinstance(self.plant, dict) or 'perturbation_seed' in self.plant:
            raise ValueError('compare: plant must be a mapping of run-configuration plant keys '
                             'other than perturbation_seed (the sweep draws the plants), got '
                             f'{self.plant!r}')
        for case in self.cases:  # a bad plant key is refused now, not after the first batch
            case_config(self, case, 'generated', Path('not read: algorithm none'))

    @classmethod
    def from_yaml(cls, path: Path | str | None) -> ComparisonSettings:
        if path is None:
            return cls()
        return cls(**settings_values(cls, path))

    @property
    def seeds(self) -> list[int | None]:
        return [None] + list(range(self.first_seed, self.first_seed + self.perturbed_plants))


def rig_of(case: str) -> str:
    return 'two_story' if case == 'two_story' else 'benchmark'


def _log(message: str) -> None:
    print(f'[compare] {message}', file=sys.stderr, flush=True)


def case_config(settings: ComparisonSettings, case: str, record: str,
                parameters: Path) -> RunConfig:
    """The run configuration of one (partition case, record)."""
    base, structure, relative_scale = CASES[case]
    values = load_yaml(builtin_config_path(base).read_text())
    ground = dict(values.get('ground_motion') or {})
    scale = settings.scale * relative_scale
    if record == 'generated':
        g = settings.generated
        ground.update({'source': 'blwn', 'scale': scale, 'f_min': float(g['f_min']),
                       'f_max': float(g['f_max']), 'rms': float(g['rms']), 'seed': int(g['seed'])})
        duration = float(g['duration'])
    else:
        ground.update({'source': record, 'scale': scale})
        duration = load_ground_motion(record).duration
    values.update({'name': f'{case}_{Path(record).stem}', 'duration': settings.duration or duration,
                   'ground_motion': ground,
                   'compensator': {'algorithm': 'none', 'parameters': str(parameters)}})
    values['numerical'] = {**values.get('numerical', {}), 'structure': structure}
    values['plant'] = merged_plant(values.get('plant') or {}, settings.plant)
    return validate(values, f'compare/{case}/{record}')


def merged_plant(plant: dict, overrides: dict) -> dict:
    """A run configuration's ``plant`` section with ``overrides`` (sections merged)."""
    out = dict(plant)
    for key, value in overrides.items():
        out[key] = {**(out.get(key) or {}), **value} if isinstance(value, dict) and \
            isinstance(out.get(key), dict) else value
    return out


#: noise_seed step between identification realizations
REALIZATION_SEED_STEP = 100


def _identify(settings: ComparisonSettings, out: Path) -> dict[str, list[Path]]:
    """Per rig, the parameter file of each identification realization (a given file: one)."""
    files: dict[str, list[Path]] = {}
    for rig in dict.fromkeys(rig_of(c) for c in settings.cases):
        if rig in settings.parameters:
            files[rig] = [Path(settings.parameters[rig])]
            continue
        case = next(c for c in settings.cases if rig_of(c) == rig)
        values = load_yaml(builtin_config_path(CASES[case][0]).read_text())
        plant = {k: v for k, v in merged_plant(values['plant'], settings.plant).items()
                 if k != 'perturbation_seed'}
        files[rig] = []
        for r in range(settings.noise_realizations):
            noisy = {**plant, 'noise_seed': int(plant.get('noise_seed', 0))
                     + REALIZATION_SEED_STEP * r}
            _log(f'identifying the {rig} rig on its nominal plant, noise realization '
                 f'{r + 1}/{settings.noise_realizations}')
            _, ts_file, _, _ = identify_rig(
                float(values['dt']), noisy, values.get('limits', {}),
                out / 'identification' / rig / f'realization_{r}',
                settings.identification_duration, settings.error_model_duration,
                IdentificationSettings(**settings.identification),
                ErrorModelSettings(**settings.error_model),
                log=lambda m: _log(f'  {rig}: {m}'))
            files[rig].append(ts_file)
    return files


def _run_job(job: tuple) -> list[dict]:
    """One batch: (case, record), every compensator with the first realization's parameters
    on every plant and with the other realizations' on the nominal plant."""
    settings, case, record, files = job
    cfg = case_config(settings, case, record, files[0])
    runs, realizations = [], []
    for realization, parameters in enumerate(files):
        params = read_parameter_file(parameters)
        for alg in settings.algorithms:
            for seed in settings.seeds if realization == 0 else [None]:
                runs.append(BatchRun(alg, {**params, 'algorithm': alg}, seed))
                realizations.append(realization)
    t0 = time.monotonic()
    results = run_batch(cfg, runs, label=f'{case}/{Path(record).stem}')
    wall = time.monotonic() - t0
    return [{'case': case, 'record': Path(record).stem, 'algorithm': r.algorithm,
             'realization': realization,
             'perturbation_seed': r.perturbation_seed, 'criteria': r.criteria['actuator_1'],
             'limits': r.limits, 'unstable_step': r.unstable_step,
             'unstable_time_s': None if r.stable else r.unstable_step * cfg['dt'],
             'unstable_reason': r.unstable_reason, 'batch_wall_time_s': wall,
             'steps': cfg.n_steps} for r, realization in zip(results, realizations)]


def summarize(runs: list[dict]) -> list[dict]:
    """Per (case, record, algorithm): nominal, mean and worst over the perturbed plants of
    :data:`SCORES` (unstable runs excluded from mean and worst, and counted), with the first
    realization's parameters; and over the realizations, on the nominal plant, the lowest
    and highest of each score (``realizations``: their count)."""
    groups: dict[tuple, list[dict]] = {}
    spread: dict[tuple, list[dict]] = {}
    for r in runs:
        key = (r['case'], r['record'], r['algorithm'])
        if r.get('realization', 0) == 0:
            groups.setdefault(key, []).append(r)
        if r['perturbation_seed'] is None and r['unstable_step'] is None:
            spread.setdefault(key, []).append(r)
    rows = []
    for (case, record, algorithm), group in groups.items():
        nominal = next((r for r in group if r['perturbation_seed'] is None), None)
        nominal_runs = spread.get((case, record, algorithm), [])  # one per realization
        perturbed = [r for r in group if r['perturbation_seed'] is not None]
        stable = [r for r in perturbed if r['unstable_step'] is None]
        row = {'case': case, 'record': record, 'algorithm': algorithm,
               'nominal': nominal['criteria'] if nominal else None,
               'nominal_unstable': nominal is not None and nominal['unstable_step'] is not None,
               'perturbed': len(perturbed), 'unstable': len(perturbed) - len(stable),
               'first_unstable_time_s': min((r['unstable_time_s'] for r in group
                                             if r['unstable_time_s'] is not None), default=None),
               'limited_runs': sum(1 for r in group if any(v for v in r['limits'].values())),
               'mean': {}, 'worst': {}, 'realizations': len(nominal_runs),
               'realization_low': {}, 'realization_high': {}}
        for key in SCORES:
            values = [r['criteria'].get(key) for r in stable]
            values = [v for v in values if v is not None]
            row['mean'][key] = float(np.mean(values)) if values else None
            row['worst'][key] = float(np.max(values)) if values else None
            nominal_values = [r['criteria'].get(key) for r in nominal_runs]
            nominal_values = [v for v in nominal_values if v is not None]
            row['realization_low'][key] = float(np.min(nominal_values)) if nominal_values \
                else None
            row['realization_high'][key] = float(np.max(nominal_values)) if nominal_values \
                else None
        rows.append(row)
    return rows


def _cell(value: float | None, key: str) -> str:
    if value is None:
        return 'n/a'
    return f'{1e3 * value:.2f}' if key == 'J1' else f'{value:.2f}'


def results_table(rows: list[dict], statistic: str = 'mean') -> str:
    """Markdown: one line per (case, record, algorithm); J1 in ms, the rest in %. 'unstable':
    runs stopped as unstable (excluded from mean and worst); 'limited': runs in which the
    safety limits clipped commands (the rig could not do what the test asked)."""
    head = '| case | record | compensator | ' + ' | '.join(SCORES) + ' | unstable | limited |'
    lines = [head, '|' + ' --- |' * (len(SCORES) + 5)]
    for r in rows:
        values = r[statistic] if statistic != 'nominal' else (r['nominal'] or {})
        if statistic == 'nominal':
            unstable = 'yes' if r['nominal_unstable'] else ''
            if r['nominal_unstable']:
                values = {}
        else:
            unstable = f'{r["unstable"]}/{r["perturbed"]}' if r['unstable'] else ''
        limited = f'{r["limited_runs"]}/{r["perturbed"] + 1}' if r['limited_runs'] else ''
        lines.append(f'| {r["case"]} | {r["record"]} | {r["algorithm"]} | ' +
                     ' | '.join(_cell(values.get(k), k) for k in SCORES) +
                     f' | {unstable} | {limited} |')
    return '\n'.join(lines)


def overview_table(rows: list[dict], key: str = 'J2') -> str:
    """Markdown: compensator x partition case, ``key`` averaged over the records and the
    perturbed plants (stable runs); '(k unstable)' when some runs were."""
    cases = list(dict.fromkeys(r['case'] for r in rows))
    algorithms = list(dict.fromkeys(r['algorithm'] for r in rows))
    lines = ['| compensator | ' + ' | '.join(cases) + ' |', '|' + ' --- |' * (len(cases) + 1)]
    for alg in algorithms:
        cells = []
        for case in cases:
            mine = [r for r in rows if r['case'] == case and r['algorithm'] == alg]
            values = [r['mean'][key] for r in mine if r['mean'][key] is not None]
            unstable = sum(r['unstable'] for r in mine)
            cell = _cell(float(np.mean(values)), key) if values else 'n/a'
            cells.append(cell + (f' ({unstable} unstable)' if unstable else ''))
        lines.append(f'| {alg} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def realization_table(rows: list[dict], keys: tuple[str, ...] = ('J2', 'J2true', 'J4')) -> str:
    """Markdown: per (case, record, compensator), each of ``keys`` on the nominal plant as the
    lowest and highest over the identification's noise realizations."""
    lines = ['| case | record | compensator | realizations | ' +
             ' | '.join(f'{k} low-high' for k in keys) + ' |',
             '|' + ' --- |' * (len(keys) + 4)]
    for r in rows:
        cells = [f'{_cell(r["realization_low"].get(k), k)}-{_cell(r["realization_high"].get(k), k)}'
                 for k in keys]
        lines.append(f'| {r["case"]} | {r["record"]} | {r["algorithm"]} | {r["realizations"]} | '
                     + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def report_text(results: dict) -> str:
    """results.md: the overview, then nominal, mean and worst tables, then the spread over
    the identification's noise realizations."""
    s, rows = results['settings'], results['summary']
    return (f'# rths compare\n\nNominal plant and {s["perturbed_plants"]} perturbed plants '
            f'(seeds {s["first_seed"]}..); records x{s["scale"]} (the benchmark\'s scaling; the '
            f'two-story rig x0.5 more). J1 in ms, J2-J9 in %. Wall time '
            f'{results["wall_time_s"]:.0f} s.\n\n'
            f'## Overview: J2 (tracking), mean over records and perturbed plants\n\n'
            f'{overview_table(rows, "J2")}\n\n'
            f'## Overview: J2true (tracking against the plant\'s true displacement: no sensor '
            f'noise)\n\n{overview_table(rows, "J2true")}\n\n'
            f'## Overview: J4 (floor 1 against the reference structure)\n\n'
            f'{overview_table(rows, "J4")}\n\n'
            f'## Nominal plant\n\n{results_table(rows, "nominal")}\n\n'
            f'## Perturbed plants: mean\n\n{results_table(rows, "mean")}\n\n'
            f'## Perturbed plants: worst\n\n{results_table(rows, "worst")}\n\n'
            f'## Nominal plant over {s["noise_realizations"]} identification noise '
            f'realizations (lowest-highest)\n\nEach rig identified again with another draw of '
            f'the sensor noise; every table above uses the first.\n\n'
            f'{realization_table(rows)}\n')


def _figures(rows: list[dict], out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    for case in dict.fromkeys(r['case'] for r in rows):
        mine = [r for r in rows if r['case'] == case]
        records = list(dict.fromkeys(r['record'] for r in mine))
        algorithms = list(dict.fromkeys(r['algorithm'] for r in mine))
        fig, axes = plt.subplots(1, 3, figsize=(18, 4.5))
        width = 0.8 / len(algorithms)
        for ax, key, title in ((axes[0], 'J2', 'J2: tracking error, std-based (%)'),
                               (axes[1], 'J2true', 'J2true: against the true displacement (%)'),
                               (axes[2], 'J4', 'J4: floor 1 against the reference (%)')):
            for i, alg in enumerate(algorithms):
                mean, worst = [], []
                for rec in records:
                    r = next(x for x in mine if x['record'] == rec and x['algorithm'] == alg)
                    if r['perturbed'] == 0:  # nominal plant only
                        value = None if r['nominal_unstable'] else (r['nominal'] or {}).get(key)
                        mean.append(np.nan if value is None else value)
                        worst.append(mean[-1])
                    else:
                        mean.append(np.nan if r['mean'][key] is None else r['mean'][key])
                        worst.append(np.nan if r['worst'][key] is None else r['worst'][key])
                x = np.arange(len(records)) + (i - (len(algorithms) - 1) / 2) * width
                ax.bar(x, mean, width, label=alg, color=f'C{i}')
                ax.errorbar(x, mean, yerr=[np.zeros(len(x)), np.subtract(worst, mean)],
                            fmt='none', ecolor='k', elinewidth=0.8, capsize=2)
                for xi, value in zip(x, mean):  # every run of it unstable: no bar, say so
                    if np.isnan(value):
                        ax.text(xi, 0.02, 'unstable', rotation=90, ha='center', va='bottom',
                                fontsize=7, color=f'C{i}', transform=ax.get_xaxis_transform())
            ax.set_xticks(np.arange(len(records)), records)
            ax.set_yscale('log')
            ax.set_title(title)
        axes[0].legend(fontsize=8)
        fig.suptitle(f'{case}: mean over the perturbed plants (bars), worst (whiskers)')
        fig.tight_layout()
        fig.savefig(out / f'{case}.png', dpi=110)
        plt.close(fig)


def run_comparison(settings: ComparisonSettings, out: Path) -> dict:
    """The whole sweep into ``out``; returns what results.json holds."""
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    files = _identify(settings, out)
    t_ident = time.monotonic() - t0
    jobs = [(settings, case, record, files[rig_of(case)])
            for case in settings.cases for record in settings.records]
    _log(f'{len(jobs)} batches of {len(settings.algorithms)} compensators (x '
         f'{len(settings.seeds)} plants with the first realization, the nominal plant with '
         f'the others), {settings.processes} process(es)')
    runs: list[dict] = []
    if settings.processes == 1:
        for i, job in enumerate(jobs):
            runs += _run_job(job)
            _log(f'batch {i + 1}/{len(jobs)} done')
    else:
        with ProcessPoolExecutor(settings.processes) as pool:
            for i, batch in enumerate(pool.map(_run_job, jobs)):
                runs += batch
                _log(f'batch {i + 1}/{len(jobs)} done ({batch[0]["case"]}, {batch[0]["record"]})')
    rows = summarize(runs)
    results = {'settings': asdict(settings),
               'parameters': {k: [str(p) for p in v] for k, v in files.items()},
               'identification_wall_time_s': t_ident,
               'wall_time_s': time.monotonic() - t0, 'summary': rows, 'runs': runs}
    (out / 'results.json').write_text(json.dumps(results, indent=2, default=str))
    (out / 'results.md').write_text(report_text(results))
    _figures(rows, out)
    _log(f'done in {results["wall_time_s"]:.0f} s ({t_ident:.0f} s identification): '
         f'{out / "results.md"}')
    return results
