"""``rths validate``: the paper's workflow on the simulated plant, in one command.

1. identification test: BLWN 0-50 Hz, uncompensated -> G_m (rths identify);
2. error-model test: BLWN with the first stage -> G_e (rths identify-error);
3. the paper's eight tracking cases, W10-W40 (BLWN 0-f Hz) and C10-C40 (chirps up to f Hz),
   each with feedforward, two-stage, adaptive two-stage and the paper's FF-FB loop (the
   two-stage feedforward with LQI feedback, its section 5);
4. the closed-loop check tracking tests cannot give: a short RTHS of the benchmark
   structure (partition case 1, El Centro at 40 %) with each compensator.

Every test is recorded as a rosbag2 recording in the report folder and everything the
compensators know comes from those recordings. Runs use the offline backend (the same
algorithm objects as the ROS graph, bit for bit). Amplitudes are chosen so the compensated
command stays inside the actuator's 300 mm/s velocity limit.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from html import escape
from pathlib import Path

import numpy as np

from rths_msgs_py.yaml_files import load_yaml
from rths_compensator.frequency_response import estimate_frf
from rths_compensator.identification import ErrorModelSettings, IdentificationSettings, \
    band_report_lines, fit_warnings, identify_bag, identify_error_bag
from rths_msgs_py.bag import Recording, write_recording

from rths_bringup.config import RunConfig, builtin_config_path, config_notes, \
    merged_plant, nested_settings, settings_values, validate
from rths_bringup.evaluation import reference_response, run_criteria
from rths_bringup.health import run_warnings
from rths_bringup.metrics import normalized_rms_error, show, tracking_metrics
from rths_bringup.offline import run_offline
from rths_bringup.sweep import run_batches

#: case -> (kind, top frequency Hz, RMS (blwn) or amplitude (chirp) m)
CASES = {
    'W10': ('blwn', 10.0, 1.0e-3), 'W20': ('blwn', 20.0, 4.0e-4),
    'W30': ('blwn', 30.0, 2.5e-4), 'W40': ('blwn', 40.0, 1.2e-4),
    'C10': ('chirp', 10.0, 1.0e-3), 'C20': ('chirp', 20.0, 4.0e-4),
    'C30': ('chirp', 30.0, 2.5e-4), 'C40': ('chirp', 40.0, 1.2e-4),
}
METHODS = ('feedforward', 'two_stage', 'adaptive_two_stage', 'two_stage_lqi')
#: X_m / X_d points below this coherence are left out of the phase criterion: there the
#: estimate's own phase scatter is several degrees (a 10 s chirp spends little time at 1 Hz)
PHASE_MIN_COHERENCE = 0.95


#: the plant of every validation test (a run configuration's ``plant`` section): the
#: benchmark rig with its sensor noise, drawn from seed 2
VALIDATION_PLANT = {'specimen': 'spring_mass_damper', 'noise': True, 'noise_seed': 2}


@dataclass
class ValidationSettings:
    """Durations (s), the plant, envelopes, and seeds. ``plant`` holds run-configuration
    ``plant`` keys over :data:`VALIDATION_PLANT` (sections merged, as ``rths compare``'s
    overrides are over each case's plant); after construction, the whole plant."""

    dt: float = 1.0 / 4096.0
    plant: dict = field(default_factory=dict)
    identification_duration: float = 20.0
    error_model_duration: float = 20.0
    case_duration: float = 10.0
    closed_loop_duration: float = 30.0
    identification: dict = field(default_factory=dict)   # IdentificationSettings fields
    error_model: dict = field(default_factory=dict)      # ErrorModelSettings fields
    cases: tuple[str, ...] = tuple(CASES)
    #: the tests after the identification run side by side in this many processes
    processes: int = 2

    def __post_init__(self) -> None:
        """Every setting checked before anything runs (nested keys, cases, the plant)."""
        self.cases = tuple(self.cases)
        bad = sorted(set(self.cases) - set(CASES))
        if bad or not self.cases:
            raise ValueError(f'validate: cases must be a non-empty list of {list(CASES)}; '
                             f'unknown: {bad}')
        if not isinstance(self.processes, int) or self.processes < 1:
            raise ValueError(f'validate: processes must be a whole number >= 1, got '
                             f'{self.processes!r}')
        nested_settings(IdentificationSettings, self.identification, 'validate: identification')
        nested_settings(ErrorModelSettings, self.error_model, 'validate: error_model')
        if not isinstance(self.plant, dict):
            raise ValueError(f'validate: plant must be a mapping of run-configuration plant '
                             f'keys, got {self.plant!r}')
        self.plant = merged_plant(VALIDATION_PLANT, self.plant)
        _plant_config(self)   # a bad plant key or value refused now, not after identifying

    @classmethod
    def from_yaml(cls, path: Path | str | None) -> ValidationSettings:
        if path is None:
            return cls()
        try:
            return cls(**settings_values(cls, path))
        except ValueError as exc:
            raise ValueError(f'{path}: {exc}') from None


def _test_config(s: ValidationSettings, name: str, duration: float, kind: str, f_max: float,
                 size: float, algorithm: str, params: Path | None, seed: int) -> RunConfig:
    return actuator_test_config(s.dt, s.plant, {}, name, duration, kind, f_max, size,
                                algorithm, params, seed)


def actuator_test_config(dt: float, plant: dict, limits: dict, name: str, duration: float,
                         kind: str, f_max: float, size: float, algorithm: str,
                         params: Path | None, seed: int) -> RunConfig:
    """An actuator test (no structure) of the rig ``plant`` / ``limits``: BLWN 0-f_max Hz at
    RMS ``size`` m, or a chirp 0.5-f_max Hz of amplitude ``size`` m."""
    values = {'name': name, 'dt': dt, 'duration': duration, 'plant': dict(plant),
              'limits': dict(limits),
              'trajectory': {'kind': kind, 'f_min': 0.0 if kind == 'blwn' else 0.5,
                             'f_max': f_max, 'rms': size, 'amplitude': size, 'seed': seed,
                             'ramp': 1.0},
              'compensator': {'algorithm': algorithm,
                              'parameters': str(params) if params else None}}
    return validate(values, f'validate/{name}')


#: m RMS of the W40 first-stage test (the error model's recording): small enough that the
#: first stage's commands stay within the benchmark's 0.3 m/s velocity limit
ERROR_MODEL_RMS = 1.2e-4
#: m RMS of the W50 identification test
IDENTIFICATION_RMS = 3.0e-4


def identify_rig(dt: float, plant: dict, limits: dict, out: Path, identification_duration: float,
                 error_model_duration: float, ident: IdentificationSettings,
                 err: ErrorModelSettings, log=None,
                 error_model_rms: float = ERROR_MODEL_RMS,
                 identification_rms: float = IDENTIFICATION_RMS,
                 amplitude_test: tuple[float, float] | None = None
                 ) -> tuple[Path, Path, list, list]:
    """Steps 1-2 on one rig: the W50 identification test (of ``identification_rms`` m) and
    the W40 first-stage test (of ``error_model_rms`` m), each recorded in ``out/tests``;
    returns the feedforward and the two-stage parameter files (the latter holds every
    algorithm's parameters), the identified plants and error models. ``amplitude_test``
    (f_max Hz, RMS m): a second uncompensated test at that amplitude, whose response the
    identification compares with the fitted one (an amplitude-dependent rig: its warnings
    go into the feedforward file's)."""
    tests = out / 'tests'
    (log or _log)('identification test (W50, uncompensated)')
    _, bag = _record(actuator_test_config(dt, plant, limits, 'identification_w50',
                                          identification_duration, 'blwn', 50.0,
                                          identification_rms, 'none',
                                          None, 3), tests)
    others = []
    if amplitude_test is not None:
        f_max, rms = amplitude_test
        (log or _log)(f'amplitude test (W{f_max:g} at {rms * 1e3:g} mm RMS, uncompensated)')
        others.append(_record(actuator_test_config(
            dt, plant, limits, 'amplitude_test', identification_duration, 'blwn', f_max, rms,
            'none', None, 4), tests)[1])
    ff_file = out / 'feedforward.yaml'
    plants = identify_bag(bag, ff_file, ident, plot=out / 'plant_bode.png', progress=False,
                          amplitude_bags=others)
    (log or _log)('error-model test (W40 with the first stage)')
    _, bag = _record(actuator_test_config(dt, plant, limits, 'error_model_w40',
                                          error_model_duration, 'blwn', 40.0, error_model_rms,
                                          'feedforward', ff_file, 5), tests)
    ts_file = out / 'two_stage.yaml'
    errors = identify_error_bag(bag, ff_file, ts_file, err, progress=False)
    (out / 'two_stage_error_model.png').replace(out / 'error_model.png')
    return ff_file, ts_file, plants, errors


def _closed_loop_config(s: ValidationSettings, algorithm: str, params: Path) -> RunConfig:
    values = load_yaml(builtin_config_path('benchmark_el_centro').read_text())
    values.update({'name': f'closed_loop_{algorithm}', 'dt': s.dt,
                   'duration': s.closed_loop_duration, 'plant': dict(s.plant),
                   'compensator': {'algorithm': algorithm, 'parameters': str(params)}})
    return validate(values, f'validate/closed_loop_{algorithm}')


def _record(cfg: RunConfig, folder: Path) -> tuple[Recording, Path]:
    rec = run_offline(cfg, progress=False)
    return rec, write_recording(rec, folder / cfg['name'] / 'recording')


def _log(message: str) -> None:
    print(f'[validate] {message}', file=sys.stderr, flush=True)


def _plant_config(s: ValidationSettings) -> RunConfig:
    """A short actuator test of the settings' plant: the plant every test runs on."""
    return _test_config(s, 'plant', s.case_duration, 'blwn', 10.0, 1.0e-4, 'none', None, 0)


def plant_notes(settings: ValidationSettings) -> list[str]:
    """How the plant of every test is realized (a transport delay in whole sub-steps, the
    servo-controller's sub-steps)."""
    return config_notes(_plant_config(settings))


def run_validation(settings: ValidationSettings, out: Path) -> dict:
    """Run the whole workflow into ``out``; returns the results written to results.json."""
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    tests = out / 'tests'
    ident = IdentificationSettings(**settings.identification)
    err = ErrorModelSettings(**settings.error_model)
    notes = plant_notes(settings)   # said first
    for note in notes:
        _log(f'note: {note}')
    ff_file, ts_file, plants, errors = identify_rig(
        settings.dt, settings.plant, {}, out, settings.identification_duration,
        settings.error_model_duration, ident, err,
        log=lambda message: _log(f'1-2/4 {message}'))
    warnings = [f'identification: {w}' for p in plants for w in fit_warnings(p, ident)]
    warnings += [f'error model: {w}' for m in errors for w in m.warnings]

    files = {'feedforward': ff_file, 'two_stage': ts_file, 'adaptive_two_stage': ts_file,
             'two_stage_lqi': ts_file}
    cases: dict[str, dict] = {}
    frfs: dict[tuple[str, str], object] = {}
    records: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    by_case: dict[str, list[str]] = {}
    jobs = [_Job(settings, case, i, files, tests) for i, case in enumerate(settings.cases)]
    jobs += [_Job(settings, None, 0, {m: files[m]}, tests) for m in METHODS]
    closed: dict[str, dict] = {}
    closed_warnings: dict[str, list[str]] = {}

    def done(i: int, result: list[dict]) -> None:
        for run in result:
            if run['case'] is None:
                closed[run['method']] = run['metrics']
                closed_warnings[run['method']] = run['warnings']
                continue
            cases.setdefault(run['case'], {})[run['method']] = run['metrics']
            frfs[(run['case'], run['method'])] = run['frf']
            records[(run['case'], run['method'])] = run['sync']
            by_case.setdefault(run['case'], []).extend(
                f'{run["case"]} {run["method"]}: {w}' for w in run['warnings'])

    _log(f'3-4/4 the {len(settings.cases)} tracking cases and the closed-loop check (benchmark '
         f'case 1, El Centro x0.4), in {settings.processes} process(es)')
    run_batches(_run_job, jobs, [j.name for j in jobs], done, processes=settings.processes,
                log=lambda m: _log(f'  {m}'), kind='test',
                costs=[j.duration for j in jobs])
    cases = {case: {m: cases[case][m] for m in METHODS} for case in settings.cases}
    closed = {m: closed[m] for m in METHODS}
    warnings += [w for case in settings.cases for w in by_case.get(case, [])]
    warnings += [f'closed loop {m}: {w}' for m in METHODS for w in closed_warnings[m]]

    results = {
        'settings': asdict(settings), 'plant_model': {p.name: {'b0': p.model.b0,
                                                                'a': list(p.model.a)}
                                                      for p in plants},
        'plant_fit_errors': {p.name: [asdict(e) for e in p.errors] for p in plants},
        'error_model': {m.name: {'static_gain': m.model.static_gain, 'lead_s': m.model.lead,
                                 'sections': [asdict(s) for s in m.model.sections],
                                 'gain_step': asdict(m.model.gain_step)
                                 if m.model.gain_step else None,
                                 'bands': [asdict(b) for b in m.bands], 'warnings': m.warnings,
                                 'report': band_report_lines(m)}
                        for m in errors},
        'cases': cases, 'closed_loop': closed, 'notes': notes, 'warnings': warnings,
        'wall_time_s': time.monotonic() - t0,
    }
    (out / 'results.json').write_text(json.dumps(results, indent=2, default=str))
    _case_figures(frfs, records, settings.cases, out)
    _index_page(results, out)
    print(summary_text(results), file=sys.stderr, flush=True)
    _log(f'done in {results["wall_time_s"]:.0f} s: {out / "index.html"}')
    return results


def summary_text(results: dict) -> str:
    """The console's account of a validation: the tracking cases (RMSE of x_m and of the
    true displacement, %, and the largest |phase| to 30 Hz, deg, per compensator), the
    closed-loop check (RMSE, J2, J2true, J4, %), then every note and warning."""
    methods = list(next(iter(results['cases'].values())))
    width = max(len(m) for m in methods) + 2
    lines = ['tracking tests: RMSE % (true RMSE %) | max |phase| to 30 Hz, deg',
             'case  ' + ''.join(f'{m:>{width + 16}}' for m in methods)]
    for case, by_method in results['cases'].items():
        cells = [f'{show(v["normalized_rms_error_percent"])} '
                 f'({show(v["normalized_rms_error_percent_true"])}) | '
                 f'{show(v["max_abs_phase_deg_to_30hz"], spec=".1f")}'
                 for v in (by_method[m] for m in methods)]
        lines.append(f'{case:<6}' + ''.join(f'{c:>{width + 16}}' for c in cells))
    lines += ['closed loop (benchmark case 1, El Centro x0.4): RMSE, J2, J2true, J4 (%)']
    for method, v in results['closed_loop'].items():
        c = v['criteria']
        lines.append(f'  {method:<{width}} {show(v["normalized_rms_error_percent"]):>7} '
                     + ' '.join(f'{show(c.get(k)):>7}' for k in ('J2', 'J2true', 'J4')))
    lines += [f'note: {n}' for n in results['notes']]
    lines += [f'WARNING: {w}' for w in results['warnings']] or ['no warnings']
    return '\n'.join(lines)


@dataclass(frozen=True)
class _Job:
    """One tracking case with each compensator (``case``), or the closed-loop check with
    the one compensator of ``files`` (``case`` None); its recordings go to ``tests``."""

    settings: ValidationSettings
    case: str | None
    index: int
    files: dict
    tests: Path

    @property
    def name(self) -> str:
        return self.case or f'closed loop {next(iter(self.files))}'

    @property
    def duration(self) -> float:
        s = self.settings
        return s.closed_loop_duration if self.case is None else s.case_duration * len(METHODS)


def _run_job(job: _Job) -> list[dict]:
    """The job's runs, each recorded: metrics, warnings and, for a case, its X_m / X_d and
    its x_d, x_m (for the figures)."""
    s, out = job.settings, []
    if job.case is None:
        method, params = next(iter(job.files.items()))
        cfg = _closed_loop_config(s, method, params)
        rec, _ = _record(cfg, job.tests)
        metrics = tracking_metrics(rec.desired_position[:, 0], rec.measured_position[:, 0],
                                   rec.dt)
        metrics['criteria'] = run_criteria(rec, reference_response(cfg))[rec.names[0]]
        metrics['limits'] = rec.limit_counts()
        return [{'case': None, 'method': method, 'metrics': metrics,
                 'warnings': run_warnings(rec)}]
    kind, f_top, size = CASES[job.case]
    for method in METHODS:
        cfg = _test_config(s, f'{job.case}_{method}', s.case_duration, kind, f_top, size,
                           method, job.files[method], 11 + job.index)
        rec, _ = _record(cfg, job.tests)
        xd, xm = rec.desired_position[:, 0], rec.measured_position[:, 0]
        frf = estimate_frf(xd, xm, rec.dt, segment=2.0).band(1.0, f_top)
        m = tracking_metrics(xd, xm, rec.dt)
        to_30 = frf.band(1.0, 30.0)
        coherent = to_30.coherence >= PHASE_MIN_COHERENCE
        m.update({'normalized_rms_error_percent_true': normalized_rms_error(
                      xd, rec.true_position[:, 0]),
                  'max_magnitude': float(frf.magnitude.max()),
                  'max_abs_phase_deg': float(np.max(np.abs(frf.phase_deg))),
                  'max_abs_phase_deg_to_30hz': float(np.max(np.abs(
                      to_30.phase_deg[coherent]))) if coherent.any() else None,
                  'phase_points_below_coherence': int((~coherent).sum())})
        m['limited_steps'] = sum(int(v) for k, v in rec.limit_counts().items()
                                 if k.endswith('_limited_steps'))
        out.append({'case': job.case, 'method': method, 'metrics': m, 'frf': frf,
                    'sync': (xd, xm), 'warnings': run_warnings(rec)})
    return out


def _case_figures(frfs, records, case_names, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    n = len(case_names)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 6), squeeze=False)
    sync, saxes = plt.subplots(2, n // 2 if n > 1 else 1, figsize=(3.2 * max(1, n // 2), 6.4),
                               squeeze=False)
    for j, case in enumerate(case_names):
        for method, color in zip(METHODS, ('C0', 'C3', 'C2')):
            frf = frfs[(case, method)]
            axes[0, j].plot(frf.frequency, frf.magnitude, color=color, lw=0.9, label=method)
            axes[1, j].plot(frf.frequency, frf.phase_deg, color=color, lw=0.9)
            xd, xm = records[(case, method)]
            ax = saxes.flat[j]
            ax.plot(1e3 * xd, 1e3 * xm, color=color, lw=0.4, alpha=0.7, label=method)
        axes[0, j].set_title(case)
        axes[0, j].axhline(1.0, color='k', lw=0.5)
        axes[1, j].axhspan(-5, 5, color='0.9', zorder=0)
        axes[1, j].set_xlabel('Hz')
        saxes.flat[j].set_title(case)
        saxes.flat[j].set_xlabel('x_d (mm)')
        saxes.flat[j].set_ylabel('x_m (mm)')
    axes[0, 0].set_ylabel('|X_m / X_d|')
    axes[1, 0].set_ylabel('phase (deg), +-5 deg band')
    axes[0, 0].legend(fontsize=7)
    saxes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / 'cases_frequency_response.png', dpi=100)
    sync.tight_layout()
    sync.savefig(out / 'cases_synchronization.png', dpi=100)
    plt.close(fig)
    plt.close(sync)


def _index_page(results: dict, out: Path) -> None:
    columns = (('normalized_rms_error_percent', 'RMSE', '.2f'),
               ('normalized_rms_error_percent_true', 'true RMSE', '.2f'),
               ('max_magnitude', '|H|', '.3f'), ('max_abs_phase_deg_to_30hz', 'phase', '.1f'))
    methods = list(next(iter(results['cases'].values())))
    head = ''.join(f'<th>{label} {m}</th>' for _, label, _ in columns for m in methods)
    rows = [f'<tr><td>{case}</td>' + ''.join(
                f'<td>{show(by_method[m][key], spec=spec)}</td>' for key, _, spec in columns
                for m in methods) + '</tr>'
            for case, by_method in results['cases'].items()]
    closed = results['closed_loop']
    closed_rows = ''.join(
        f'<tr><td>{m}</td><td>{v["normalized_rms_error_percent"]:.2f}</td>'
        f'<td>{v["normalized_peak_error_percent"]:.2f}</td>'
        f'<td>{1e3 * v["delay_s"]:.2f}</td>'
        + ''.join(f'<td>{show(v["criteria"][k])}</td>' for k in ('J2', 'J2true', 'noise_floor',
                                                                 'J2corrected', 'J4'))
        + '</tr>' for m, v in closed.items())
    error_report = '\n'.join(
        f'{name}: static gain {m["static_gain"]:.4f}, delay {1e3 * m["lead_s"]:.3f} ms\n'
        + '\n'.join(m['report']) for name, m in results['error_model'].items())
    said = [f'<li>note: {escape(n)}</li>' for n in results['notes']] + \
        [f'<li><b>warning</b>: {escape(w)}</li>' for w in results['warnings']]
    notes = f'<ul>{"".join(said)}</ul>' if said else '<p>none</p>'
    html = f"""<!doctype html><html><head><meta charset="utf-8"><title>rths validate</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:3px 8px;text-align:right}}img{{max-width:100%}}</style>
</head><body><h1>Two-stage compensation on the simulated benchmark plant</h1>
<p>Plant: {results['settings']['plant']}. Every model below was identified from the
recordings in <code>tests/</code>.</p>
<h2>Tracking tests: normalized RMS error (%), peak |X_m/X_d|, max |phase| up to 30 Hz (deg)</h2>
<p>RMSE of the measured x_m and of the plant's true displacement (no sensor noise); the
phase over the points of coherence &ge; {PHASE_MIN_COHERENCE}.</p>
<table><tr><th>case</th>{head}</tr>{''.join(rows)}</table>
<h2>Closed-loop check: RTHS benchmark case 1, El Centro x0.4</h2>
<table><tr><th>method</th><th>RMSE %</th><th>peak error %</th><th>x_m behind x_d, ms</th><th>J2 %</th>
<th>J2true %</th><th>noise floor %</th><th>J2 corrected %</th><th>J4 %</th></tr>
{closed_rows}</table>
<h2>X_m / X_d per case</h2><img src="cases_frequency_response.png">
<h2>Synchronization</h2><img src="cases_synchronization.png">
<h2>Plant identification (G_m)</h2><img src="plant_bode.png">
<h2>Error model (G_e): envelope points and fit</h2><img src="error_model.png">
<pre>{error_report}</pre>
<h2>Notes and warnings</h2>{notes}
<p>All numbers: <a href="results.json">results.json</a>.</p></body></html>"""
    (out / 'index.html').write_text(html)
