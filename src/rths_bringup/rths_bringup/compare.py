"""``rths compare``: every compensator on the same rigs, records and criteria, on the nominal
plant and on seeded perturbed plants (the RTHS benchmark's robustness study).

Per rig (the two-story frame's, the benchmark's) the compensators' parameters are
identified from recordings on the nominal plant, as ``rths validate`` does (W50 test
-> G_m, delay, ATS start; W40 first-stage test -> G_e): designed on the nominal plant,
then run unchanged on every perturbed one. Each (partition case, record) is one offline
batch (:mod:`rths_bringup.batch`) of every compensator on every plant; batches run in
parallel processes or on a Dask cluster, and each finished one is kept on disk, so a study
resumes and grows (:mod:`rths_bringup.sweep`). The identification is repeated with
``noise_realizations`` draws of the sensor noise: the first realization's parameters run on
every plant; the others on the nominal plant (rows of the same batch), so the tables can
say how far a verdict moves with the noise the identification happened to see. Output:
``results.json`` (every run), ``results.md`` (the tables: compensator x record x criteria,
nominal, mean and worst over the perturbed plants, and the spread over the realizations),
and one PNG per partition case.
"""
from __future__ import annotations

import functools
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rths_msgs_py.yaml_files import load_yaml
from rths_compensator.identification import ErrorModelSettings, IdentificationSettings
from rths_compensator.parameters import read_parameter_file
from rths_compensator.registry import ALGORITHMS as REGISTRY_ALGORITHMS
from rths_numerical.ground_motion import BUILTIN_RECORDS, load_ground_motion

from rths_bringup.batch import BatchRun, run_batch
from rths_bringup.config import RunConfig, builtin_config_path, config_notes, merged_plant, \
    nested_settings, settings_values, validate
from rths_bringup.evaluation import reference_responses
from rths_bringup.health import frozen_reasons
from rths_bringup.metrics import CRITERIA, NOISE_CRITERIA
from rths_bringup.sweep import BatchStore, fingerprint, run_batches
from rths_bringup.validate import ERROR_MODEL_RMS as validate_error_model_rms, \
    IDENTIFICATION_RMS as validate_identification_rms, identify_rig

#: partition case -> (base built-in configuration, structure, record scale relative to the
#: benchmark's 0.4: the two-story rig's 25 mm stroke takes El Centro at 0.2)
CASES = {
    'two_story': ('two_story_el_centro', 'two_story_frame', 0.5),
    **{f'benchmark_case_{i}': ('benchmark_el_centro', f'benchmark_case_{i}', 1.0)
       for i in (1, 2, 3, 4)},
    'mr_damper': ('mr_damper_el_centro', 'benchmark_frame', 1.0),
    'yielding_frame': ('yielding_frame_el_centro', 'yielding_frame', 1.0),
}
#: the cases whose records are scaled down where the structure would drive the rig past
#: STROKE_FILL of its stroke (the benchmark's partitions keep the benchmark's 0.4, and clip
#: where they clip: benchmark case 3 on Kobe). Unfitted, Kobe took the two-story frame's
#: floor to 30 mm against its 25 mm stroke and the yielding frame's to 7.9 mm against 7 mm:
#: every run of every compensator clipped, and the tables compared the safety stage.
FITTED_CASES = ('two_story', 'mr_damper', 'yielding_frame')
#: the share of the rig's stroke a fitted case's reference interface peak may reach
STROKE_FILL = 0.8
#: the cases ``rths compare`` sweeps unless told: every case, linear rigs and nonlinear
DEFAULT_CASES = tuple(CASES)
#: case -> its rig, where not the benchmark's (a rig is identified once for its cases)
RIGS = {'two_story': 'two_story', 'mr_damper': 'mr_damper', 'yielding_frame': 'yielding_brace'}
#: m RMS of a rig's W40 first-stage test where not validate's: the MR damper rig's G_m has
#: half the benchmark's bandwidth (b0), so its first stage asks faster commands, and at
#: 0.12 mm 379 steps of 20 s clipped the 0.3 m/s velocity limit (which refuses the fit)
ERROR_MODEL_RMS = {'mr_damper': 6e-5}
#: rig -> its built-in W50 identification run, whose amplitude its identification here
#: takes (the yielding brace, x_y 1 mm, yields at 0.3 mm RMS and is nearly elastic at 0.2);
#: a rig without one is identified at validate's
IDENTIFICATION_CONFIGS = {'benchmark': 'benchmark_w50_identification',
                          'mr_damper': 'mr_damper_w50_identification',
                          'yielding_brace': 'yielding_frame_w50_identification'}


def identification_rms(rig: str) -> float:
    """m RMS of ``rig``'s W50 identification test: its built-in run's
    (:data:`IDENTIFICATION_CONFIGS`), else validate's."""
    if rig not in IDENTIFICATION_CONFIGS:
        return validate_identification_rms
    values = load_yaml(builtin_config_path(IDENTIFICATION_CONFIGS[rig]).read_text())
    return float(values['trajectory']['rms'])
#: (f_max Hz, m RMS) of a second uncompensated test of the nonlinear rigs, at an
#: earthquake test's amplitude within the velocity limit (README, "An amplitude-dependent
#: rig"), whose response the first identification compares with the fitted one: its
#: warnings say how far a linear G_m is from the rig the hybrid test meets
AMPLITUDE_TESTS = {'mr_damper': (15.0, 7e-4), 'yielding_brace': (15.0, 7e-4)}
#: the compensators, with the paper's FF-FB loops (the feedforward with LQG feedback, the
#: two-stage with the LQI of its section 5)
ALGORITHMS = ('none', 'feedforward', 'two_stage', 'adaptive_two_stage', 'feedforward_lqg',
              'two_stage_lqi', 'polynomial', 'inverse', 'ats')
#: what the tables show per run: J1-J9, then J2true / J3true against the plant's true
#: displacement, the noise-corrected J2 and the noise floor (metrics.NOISE_CRITERIA)
SCORES = CRITERIA + NOISE_CRITERIA


#: the generated record's band-limited ground noise: s, Hz, Hz, m/s^2 RMS (before
#: ``scale``), seed
GENERATED = {'duration': 40.0, 'f_min': 0.3, 'f_max': 10.0, 'rms': 0.5, 'seed': 7}


@dataclass
class ComparisonSettings:
    """What ``rths compare`` sweeps. ``records``: built-in names, ``generated`` (band-limited
    noise from ``generated``), or paths to AT2 / two-column files (each at ``scale``)."""

    cases: tuple[str, ...] = DEFAULT_CASES
    records: tuple[str, ...] = ('el_centro', 'kobe', 'morgan_hill', 'generated')
    algorithms: tuple[str, ...] = ALGORITHMS
    perturbed_plants: int = 20
    first_seed: int = 1
    scale: float = 0.4                       # the benchmark's record scaling
    duration: float | None = None            # s; None: each record's own length
    generated: dict = field(default_factory=lambda: dict(GENERATED))
    processes: int = 2
    #: where the batches run: None (this machine's process pool, ``processes`` wide), 'local'
    #: (a local Dask cluster of ``processes`` workers) or a Dask scheduler's address
    scheduler: str | None = None
    #: identifications of each rig, each with its own draw of sensor noise (>= 1)
    noise_realizations: int = 3
    identification_duration: float = 20.0
    error_model_duration: float = 20.0
    identification: dict = field(default_factory=dict)   # IdentificationSettings fields
    error_model: dict = field(default_factory=dict)      # ErrorModelSettings fields
    #: rig name ('two_story', 'benchmark', 'mr_damper', 'yielding_brace') -> a parameter
    #: file to use instead of identifying
    parameters: dict = field(default_factory=dict)
    #: run-configuration ``plant`` keys over each case's own (servo_hydraulic.*, noise, ...),
    #: for the identification and every run: another lab's actuator
    plant: dict = field(default_factory=dict)
    #: cases of one's own run configurations, name -> {config: the file, rig: the rig its
    #: plant is (one of RIG_NAMES: its compensators are identified there, on the file's
    #: plant where no built-in case of that rig runs), scale: the record scale relative to
    #: ``scale`` (default 1)}: an OpenSees structure, say. Name them in ``cases`` too.
    case_files: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.cases, self.records = tuple(self.cases), tuple(self.records)
        self.algorithms = tuple(self.algorithms)
        self.case_files = _checked_case_files(self.case_files)
        for label, given, known in (('cases', self.cases, {**CASES, **self.case_files}),
                                    ('algorithms', self.algorithms, REGISTRY_ALGORITHMS)):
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
        if self.scheduler is not None and not (
                self.scheduler == 'local' or '://' in str(self.scheduler)):
            raise ValueError(f'compare: scheduler must be none (a local process pool), local (a '
                             f'local Dask cluster) or a Dask scheduler address such as '
                             f'tcp://host:8786, got {self.scheduler!r}')
        if self.noise_realizations < 1:
            raise ValueError(f'compare: noise_realizations must be >= 1, got '
                             f'{self.noise_realizations}')
        if not isinstance(self.plant, dict) or 'perturbation_seed' in self.plant:
            raise ValueError('compare: plant must be a mapping of run-configuration plant keys '
                             'other than perturbation_seed (the sweep draws the plants), got '
                             f'{self.plant!r}')
        nested_settings(IdentificationSettings, self.identification, 'compare: identification')
        nested_settings(ErrorModelSettings, self.error_model, 'compare: error_model')
        if not isinstance(self.generated, dict) or set(self.generated) != set(GENERATED):
            given = sorted(self.generated) if isinstance(self.generated, dict) else self.generated
            raise ValueError(f'compare: generated must give {sorted(GENERATED)}, got {given}')
        # a bad plant key is refused now, not after the first batch (each case, on the
        # generated record); each other record is read now (a file's header and samples),
        # not after the identification has run
        for case in self.cases:
            case_config(self, case, 'generated')
        for record in self.records:
            if record != 'generated':
                case_config(self, self.cases[0], record)

    @classmethod
    def from_yaml(cls, path: Path | str | None) -> ComparisonSettings:
        if path is None:
            return cls()
        try:
            return cls(**settings_values(cls, path))
        except ValueError as exc:
            raise ValueError(f'{path}: {exc}') from None

    @property
    def seeds(self) -> list[int | None]:
        return [None] + list(range(self.first_seed, self.first_seed + self.perturbed_plants))


#: the rigs a case can be on
RIG_NAMES = ('two_story', 'benchmark', 'mr_damper', 'yielding_brace')


def _checked_case_files(given: object) -> dict[str, dict]:
    """``case_files`` checked (:class:`ComparisonSettings`), each file read and validated."""
    from rths_bringup.config import ConfigError, load_config
    if not isinstance(given, dict):
        raise ValueError(f'compare: case_files must map case names to {{config, rig}}, got '
                         f'{given!r}')
    out = {}
    for name, case in given.items():
        where = f'compare: case_files.{name}'
        if name in CASES:
            raise ValueError(f'{where}: {name} is a built-in case; name yours otherwise')
        if not isinstance(case, dict) or set(case) - {'config', 'rig', 'scale'} or \
                'config' not in case or case.get('rig') not in RIG_NAMES:
            raise ValueError(f'{where} must be {{config: a run configuration file, rig: one '
                             f'of {list(RIG_NAMES)}, scale: optional}}, got {case!r}')
        try:
            cfg = load_config(str(case['config']))
        except ConfigError as exc:
            raise ValueError(f'{where}: {exc}') from None
        if cfg['trajectory.kind'] != 'none' or len(cfg['actuators']) != 1:
            raise ValueError(f'{where}: {case["config"]} must be a hybrid test with one '
                             'actuator (the tables are per actuator_1)')
        out[str(name)] = {'config': str(Path(case['config']).resolve()),
                          'rig': case['rig'], 'scale': float(case.get('scale', 1.0)),
                          'values': cfg.values}
    return out


def rig_of(case: str, settings: ComparisonSettings | None = None) -> str:
    if settings is not None and case in settings.case_files:
        return settings.case_files[case]['rig']
    return RIGS.get(case, 'benchmark')


def _case_values(settings: ComparisonSettings, case: str) -> tuple[dict, float]:
    """A case's run-configuration values (its base built-in configuration's, or its file's)
    and its record scale relative to ``settings.scale``."""
    if case in settings.case_files:
        own = settings.case_files[case]
        return json.loads(json.dumps(own['values'], default=str)), own['scale']
    base, structure, relative_scale = CASES[case]
    values = load_yaml(builtin_config_path(base).read_text())
    values['numerical'] = {**values.get('numerical', {}), 'structure': structure}
    return values, relative_scale


def _log(message: str) -> None:
    print(f'[compare] {message}', file=sys.stderr, flush=True)


def case_config(settings: ComparisonSettings, case: str, record: str,
                parameters: Path | None = None) -> RunConfig:
    """The run configuration of one (partition case, record); its compensator is 'none'
    (a batch sets each run's own). A case of :data:`FITTED_CASES` has its record scaled
    down if its reference (nominal plant) would reach beyond :data:`STROKE_FILL` of the
    rig's stroke at the interface."""
    values, relative_scale = _case_values(settings, case)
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
                   'compensator': {'algorithm': 'none',
                                   'parameters': str(parameters) if parameters else None}})
    values['plant'] = merged_plant(values.get('plant') or {}, settings.plant)
    label = f'compare/{case}/{record}'
    if case in FITTED_CASES:
        values['ground_motion']['scale'] = scale * _stroke_fit(
            json.dumps(values, sort_keys=True, default=str), label)
    return validate(values, label)


@functools.lru_cache(maxsize=512)
def _stroke_fit(values: str, label: str) -> float:
    """The factor (<= 1) on the record scale of the run configuration ``values`` (JSON)
    that brings its reference's interface peak (nominal plant) to :data:`STROKE_FILL` of
    the stroke, or 1 where it stays within: exact for a linear structure, a few passes for
    a yielding one (its peak grows faster than its record)."""
    config = json.loads(values)
    target = STROKE_FILL * float(config['limits']['stroke'])
    factor, scale = 1.0, config['ground_motion']['scale']
    for _ in range(6):
        config['ground_motion']['scale'] = scale * factor
        peak = float(np.max(reference_responses(validate(config, label), [None])[0]
                            .interface_peak))
        if peak <= target * (1 + 1e-3):
            break
        factor *= target / peak
    return factor


def record_scale_notes(settings: ComparisonSettings) -> list[str]:
    """Each (fitted case, record) whose record was scaled down to fit the stroke, said."""
    notes = []
    for case in settings.cases:
        if case not in FITTED_CASES:
            continue
        nominal = settings.scale * _case_values(settings, case)[1]
        for record in settings.records:
            cfg = case_config(settings, case, record)
            if cfg['ground_motion.scale'] < nominal * (1 - 1e-9):
                stroke_mm = cfg.values['limits']['stroke'] * 1e3
                notes.append(f'{case}/{Path(record).stem}: the record at '
                             f'{cfg["ground_motion.scale"]:.3g}, not {nominal:g}, so that the '
                             f"structure's interface peak is {STROKE_FILL * 100:g} % of the "
                             f"rig's {stroke_mm:g} mm stroke")
    return notes


#: noise_seed step between identification realizations
REALIZATION_SEED_STEP = 100


@dataclass(frozen=True)
class IdentificationJob:
    """One rig's identification with one draw of the sensor noise, into ``folder``."""

    rig: str
    realization: int
    dt: float
    plant: dict
    limits: dict
    folder: Path
    identification_duration: float
    error_model_duration: float
    identification: dict
    error_model: dict
    error_model_rms: float = validate_error_model_rms
    identification_rms: float = validate_identification_rms
    amplitude_test: tuple[float, float] | None = None


def _identification_jobs(settings: ComparisonSettings, out: Path) -> list[IdentificationJob]:
    """Per rig without a given parameter file, one job per noise realization."""
    jobs = []
    for rig in dict.fromkeys(rig_of(c, settings) for c in settings.cases):
        if rig in settings.parameters:
            continue
        # the rig's plant: its first built-in case's, else the first file case's on it
        case = sorted((c for c in settings.cases if rig_of(c, settings) == rig),
                      key=lambda c: c in settings.case_files)[0]
        values = _case_values(settings, case)[0]
        plant = {k: v for k, v in merged_plant(values['plant'], settings.plant).items()
                 if k != 'perturbation_seed'}
        for r in range(settings.noise_realizations):
            noisy = {**plant, 'noise_seed': int(plant.get('noise_seed', 0))
                     + REALIZATION_SEED_STEP * r}
            jobs.append(IdentificationJob(
                rig, r, float(values['dt']), noisy, values.get('limits', {}),
                out / 'identification' / rig / f'realization_{r}',
                settings.identification_duration, settings.error_model_duration,
                settings.identification, settings.error_model,
                ERROR_MODEL_RMS.get(rig, validate_error_model_rms),
                identification_rms(rig),
                AMPLITUDE_TESTS.get(rig) if r == 0 else None))
    return jobs


def _identify_job(job: IdentificationJob) -> list[dict]:
    """Run ``job``, or take what it finds in its folder from the same inputs (a resumed
    study); returns the two-stage parameter file and whether it was found."""
    inputs = fingerprint(job.dt, job.plant, job.limits, job.identification_duration,
                         job.error_model_duration, job.identification, job.error_model,
                         job.error_model_rms, job.identification_rms, job.amplitude_test)
    stamp, ts_file = job.folder / 'inputs.sha', job.folder / 'two_stage.yaml'
    found = ts_file.is_file() and stamp.is_file() and stamp.read_text() == inputs
    if not found and job.folder.is_dir() and any(job.folder.iterdir()):
        # one cut short, or of other inputs or code: kept, but not in the way (a recording
        # is never overwritten)
        stamp_now = f'{time.strftime("%Y%m%d-%H%M%S")}-{time.time_ns() % 10 ** 6:06d}'
        aside = job.folder.with_name(f'{job.folder.name}.superseded-{stamp_now}')
        job.folder.rename(aside)
        _log(f'  {job.rig} realization {job.realization + 1}: {job.folder} held an '
             f'identification cut short or of other inputs; moved to {aside.name}')
    if not found:
        _, ts_file, _, _ = identify_rig(
            job.dt, job.plant, job.limits, job.folder, job.identification_duration,
            job.error_model_duration, IdentificationSettings(**job.identification),
            ErrorModelSettings(**job.error_model),
            log=lambda m: _log(f'  {job.rig} realization {job.realization + 1}: {m}'),
            error_model_rms=job.error_model_rms, identification_rms=job.identification_rms,
            amplitude_test=job.amplitude_test)
        stamp.write_text(inputs)
    return [{'file': str(ts_file), 'found': found}]


def _identification_cost(job: IdentificationJob) -> float:
    """Steps the job's tests take: its expected work."""
    tests = job.identification_duration * (2 if job.amplitude_test else 1) + \
        job.error_model_duration
    return tests / job.dt


def identify_rigs(settings: ComparisonSettings, out: Path) -> dict[str, list[Path]]:
    """Per rig, the parameter file of each identification realization (a given file: one).
    The identifications run side by side on this machine (they write their recordings and
    plots here); one already in ``out`` with the same inputs is taken as it is."""
    # the longest first (the benchmark rig's, at 4x the two-story frame's rate): the
    # workers then finish together, not one waiting out the last long identification
    jobs = sorted(_identification_jobs(settings, out), key=lambda j: -_identification_cost(j))
    found: dict[tuple[str, int], Path] = {}

    def done(i: int, result: list[dict]) -> None:
        job = jobs[i]
        found[(job.rig, job.realization)] = Path(result[0]['file'])
        if result[0]['found']:
            _log(f'  {job.rig} realization {job.realization + 1}: found in {job.folder}')

    _log(f'{len(jobs)} identification(s) (rigs x noise realizations) on the nominal plant'
         + (f' (each rig\'s, with the settings\' plant overrides {settings.plant})'
            if settings.plant else ''))
    run_batches(_identify_job, jobs, [f'{j.rig}/{j.realization + 1}' for j in jobs], done,
                processes=min(settings.processes, max(len(jobs), 1)), log=_log,
                kind='identification', costs=[_identification_cost(j) for j in jobs])
    files: dict[str, list[Path]] = {}
    for rig in dict.fromkeys(rig_of(c, settings) for c in settings.cases):
        if rig in settings.parameters:
            files[rig] = [Path(settings.parameters[rig])]
        else:
            files[rig] = [found[(rig, r)] for r in range(settings.noise_realizations)]
    return files


def _plan(settings: ComparisonSettings, parameters: dict[str, list[dict]]) -> list[dict]:
    """Every run the settings ask for, in table order: (case, record, realization,
    algorithm, seed) with its fingerprint; ``parameters``: per rig, each realization's."""
    planned = []
    for case in settings.cases:
        params = parameters[rig_of(case, settings)]
        for record in settings.records:
            cfg = case_config(settings, case, record)
            base = {k: v for k, v in cfg.values.items() if k != 'compensator'}
            if cfg['numerical.engine'] == 'opensees':   # an edited model runs again
                base['numerical_model_sha256'] = hashlib.sha256(
                    Path(cfg['numerical.model']).read_bytes()).hexdigest()
            for r, realization in enumerate(params):
                for alg in settings.algorithms:
                    for seed in settings.seeds if r == 0 else [None]:
                        planned.append({'case': case, 'record': record, 'realization': r,
                                        'algorithm': alg, 'perturbation_seed': seed,
                                        'fingerprint': fingerprint(base, alg, realization, seed)})
    return planned


def _run_job(job: tuple) -> list[dict]:
    """One batch: the runs of one (case, record) that a study still lacks (any compensator,
    plant and identification realization), on the realizations' parameters; ``cfg`` the
    case's configuration (:func:`case_config`, made once where the study is planned: a
    fitted case's scale costs reference runs)."""
    cfg, case, record, params, wanted = job
    runs = [BatchRun(w['algorithm'], {**params[w['realization']], 'algorithm': w['algorithm']},
                     w['perturbation_seed']) for w in wanted]
    t0 = time.monotonic()
    results = run_batch(cfg, runs, label=f'{case}/{Path(record).stem}')
    wall = time.monotonic() - t0
    return [{'case': case, 'record': Path(record).stem, 'algorithm': r.algorithm,
             'realization': w['realization'],
             'perturbation_seed': r.perturbation_seed, 'criteria': r.criteria['actuator_1'],
             'limits': r.limits, 'unstable_step': r.unstable_step,
             'unstable_time_s': None if r.stable else r.unstable_step * cfg['dt'],
             'unstable_reason': r.unstable_reason, 'batch_wall_time_s': wall,
             'frozen': frozen_reasons(r.compensator),
             'steps': cfg.n_steps, 'fingerprint': w['fingerprint']}
            for r, w in zip(results, wanted)]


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


def identification_warnings(files: dict[str, list[Path]]) -> list[str]:
    """The warnings the identification wrote into the parameter files a study uses (the
    first stage's fit beside each two_stage file, and the second stage's), per rig and
    realization."""
    out = []
    for rig, rig_files in files.items():
        for r, path in enumerate(rig_files):
            where = f'{rig} identification {r + 1}' if len(rig_files) > 1 else \
                f'{rig} parameters'
            for source in dict.fromkeys((path.with_name('feedforward.yaml'), path)):
                if source.is_file():
                    out += [f'{where}: {line[len("# WARNING: "):]}'
                            for line in source.read_text().splitlines()
                            if line.startswith('# WARNING: ')]
    return out


def run_warnings_of(runs: list[dict]) -> list[str]:
    """Per (case, record, compensator): the runs that went unstable, that the safety limits
    clipped and whose adaptive correction froze, with the first plant of each."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r['case'], r['record'], r['algorithm']), []).append(r)

    def plant(r: dict) -> str:
        seed = r['perturbation_seed']
        where = 'the nominal plant' if seed is None else f'perturbed plant {seed}'
        return where + (f' (identification {r["realization"] + 1})' if r.get('realization')
                        else '')

    out = []
    for (case, record, algorithm), group in groups.items():
        label, n = f'{case}/{record} {algorithm}', len(group)
        unstable = [r for r in group if r['unstable_step'] is not None]
        if unstable:
            first = unstable[0]
            out.append(f'{label}: {len(unstable)} of {n} runs stopped as unstable, the first on '
                       f'{plant(first)} at {first["unstable_time_s"]:.2f} s '
                       f'({first["unstable_reason"]}); mean and worst leave them out')
        limited = [r for r in group if any(int(v) for v in r['limits'].values())]
        if limited:
            out.append(f'{label}: the safety limits clipped commands in {len(limited)} of {n} '
                       f'runs, the first on {plant(limited[0])}: the specimen did not get the '
                       'motion the NS asked for')
        frozen = [r for r in group if r.get('frozen')]
        if frozen:
            reason = next(iter(frozen[0]['frozen'].values()))
            out.append(f'{label}: the adaptive correction froze in {len(frozen)} of {n} runs, '
                       f'the first on {plant(frozen[0])} ({reason}); from there it returned '
                       'to the fixed stages alone')
    return out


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
    overrides = (f'Each case\'s plant with the settings\' overrides {s["plant"]} (identification '
                 'included): "nominal" is that plant. ') if s['plant'] else ''
    return (f'# rths compare\n\nNominal plant and {s["perturbed_plants"]} perturbed plants '
            f'(seeds {s["first_seed"]}..); records x{s["scale"]} (the benchmark\'s scaling; the '
            f'two-story rig x0.5 more). {overrides}J1 in ms, J2-J9 in %. Wall time '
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
            f'{realization_table(rows)}\n\n'
            f'## Notes and warnings\n\n'
            + (''.join(f'- note: {n}\n' for n in results['notes'])
               + ''.join(f'- {w}\n' for w in results['warnings']) or 'None.\n'))


#: a bar chart's axis runs from 0 to at most this many times the median bar: a bar beyond
#: it (an uncompensated run's hundreds of percent) is cut there and its value written on it
BAR_AXIS_MEDIANS = 4.0


def case_figure(rows: list[dict], case: str) -> object:
    """One case's J2, J2true and J4 per record and compensator: bars the mean over the
    perturbed plants, whiskers the worst; on linear axes from zero, so that bars compare by
    length (on a log axis 1.19 against 1.63 looked like a tenth)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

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
        heights = [b.get_height() for b in ax.patches]
        scored = [h for h in heights if np.isfinite(h) and h > 0]
        if scored:
            top = 1.15 * min(max(scored), BAR_AXIS_MEDIANS * float(np.median(scored)))
            ax.set_ylim(0.0, top)
            for bar in ax.patches:
                if np.isfinite(bar.get_height()) and bar.get_height() > top:
                    ax.text(bar.get_x() + bar.get_width() / 2, 0.98 * top,
                            f'{bar.get_height():.3g}', rotation=90, ha='center', va='top',
                            fontsize=7, color='w')
        else:  # no run scored (too short for its record, or every one unstable)
            ax.text(0.5, 0.5, 'no scores', ha='center', transform=ax.transAxes)
        ax.set_title(title)
    # one legend, in a row below the panels: inside one it hid bars
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=9,
               frameon=False)
    fig.suptitle(f'{case}: mean over the perturbed plants (bars), worst (whiskers)')
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def _figures(rows: list[dict], out: Path) -> None:
    import matplotlib.pyplot as plt

    for case in dict.fromkeys(r['case'] for r in rows):
        fig = case_figure(rows, case)
        fig.savefig(out / f'{case}.png', dpi=110)
        plt.close(fig)


def plant_notes(settings: ComparisonSettings) -> list[str]:
    """How each case's plant is realized (a transport delay in whole steps, the
    servo-controller's sub-steps), per case."""
    return list(dict.fromkeys(f'{case}: {note}' for case in settings.cases
                              for note in config_notes(case_config(settings, case, 'generated'))))


def run_comparison(settings: ComparisonSettings, out: Path) -> dict:
    """The whole sweep into ``out``; returns what results.json holds. Each finished batch is
    kept in ``out/batches`` as it completes: run again into the same folder (interrupted,
    or with more plants, records or compensators), only the runs not found there run."""
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    notes = plant_notes(settings) + record_scale_notes(settings)   # said first
    for note in notes:
        _log(f'note: {note}')
    files = identify_rigs(settings, out)
    t_ident = time.monotonic() - t0
    parameters = {rig: [read_parameter_file(f) for f in rig_files]
                  for rig, rig_files in files.items()}
    planned = _plan(settings, parameters)
    store = BatchStore(out / 'batches')
    on_disk = store.runs()
    missing = [p for p in planned if p['fingerprint'] not in on_disk]
    batches = []
    for case in settings.cases:
        for record in settings.records:
            wanted = [p for p in missing if p['case'] == case and p['record'] == record]
            if wanted:
                cfg = case_config(settings, case, record)
                batches.append((cfg.n_steps * len(wanted),
                                (cfg, case, record, parameters[rig_of(case, settings)],
                                 wanted),
                                f'{case}_{Path(record).stem}_'
                                f'{fingerprint([w["fingerprint"] for w in wanted])[:10]}'))
    # the longest first: the workers then finish together, not one waiting out a long
    # batch begun last (the tables are built in plan order, whatever the order run)
    batches.sort(key=lambda batch: -batch[0])
    costs, jobs, names = ([b[i] for b in batches] for i in range(3))
    _log(f'{len(planned)} runs: {len(planned) - len(missing)} found in {store.folder}, '
         f'{len(missing)} to run in {len(jobs)} batch(es) (one per case and record: every '
         f'compensator on every plant with the first identification, on the nominal plant '
         f'with the others), on '
         + (f'Dask ({settings.scheduler})' if settings.scheduler else
            f'{settings.processes} process(es)'))

    def keep(i: int, batch: list[dict]) -> None:
        store.write(names[i], batch)
        # as read back: a resumed study's tables are built from the same values
        on_disk.update({r['fingerprint']: r for r in json.loads(json.dumps(batch, default=str))})

    run_batches(_run_job, jobs, names, keep, processes=settings.processes,
                scheduler=settings.scheduler, log=_log, costs=costs)
    runs = [on_disk[p['fingerprint']] for p in planned]
    rows = summarize(runs)
    results = {'settings': asdict(settings),
               'parameters': {k: [str(p) for p in v] for k, v in files.items()},
               'identification_wall_time_s': t_ident,
               'wall_time_s': time.monotonic() - t0, 'runs_found': len(planned) - len(missing),
               'notes': notes,
               'warnings': identification_warnings(files) + run_warnings_of(runs),
               'summary': rows, 'runs': runs}
    (out / 'results.json').write_text(json.dumps(results, indent=2, default=str))
    (out / 'results.md').write_text(report_text(results))
    _figures(rows, out)
    _log(f'done in {results["wall_time_s"]:.0f} s ({t_ident:.0f} s identification): '
         f'{out / "results.md"}')
    return results
