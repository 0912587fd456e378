"""The ``rths`` command line.

    rths run [CONFIG] [--backend ros|offline] [--output DIR] [--domain-id N]
    rths evaluate RECORDING [--config CONFIG] [--output DIR] [--noise-sigma M]  (alias: report)
    rths identify RECORDING [--output PARAMS.yaml] [--order 3] [--f-min HZ] [--f-max HZ] ...
    rths identify-error RECORDING --first-stage FF.yaml [--output TWO_STAGE.yaml] ...
    rths validate [SETTINGS.yaml] [--output DIR]
    rths compare [SETTINGS.yaml] [--output DIR]
    rths params [CONFIG] [--output DIR]   (parameter files for ros2 launch, no run)
    rths configs

CONFIG is a YAML file or a built-in configuration name (default: two_story_el_centro).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
from pathlib import Path

from rths_numerical.divergence import EXIT_DIVERGED

from rths_bringup.config import (BUILTIN_CONFIGS, ConfigError, RunConfig, builtin_config_path,
                                 config_notes, load_config, node_parameters)

DEFAULT_CONFIG = 'two_story_el_centro'
EXIT_INTERRUPTED = 130  # the shell's code for a command stopped by SIGINT
EXIT_STALLED = 3
EXIT_CODES = {0: 'finished', 2: 'configuration error', EXIT_STALLED: 'stalled',
              4: 'another graph in the ROS domain', 5: 'refused the measurements',
              EXIT_DIVERGED: 'diverged', EXIT_INTERRUPTED: 'interrupted'}


def _run_dir(base: Path | None, name: str) -> Path:
    stamp = _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    folder = (base or Path('runs')) / f'{name}_{stamp}'
    suffix = 1
    while folder.exists():
        folder = folder.with_name(f'{name}_{stamp}_{suffix}')
        suffix += 1
    folder.mkdir(parents=True)
    return folder


def _run_folder(args: argparse.Namespace) -> tuple[RunConfig, Path]:
    """The configuration of ``args.config`` and its run folder (``--output`` or a new one
    under runs/), holding the configuration as config.yaml. A folder that holds a recording
    is refused before anything in it changes: its configuration, logs and report belong to
    that recording."""
    cfg = load_config(args.config)
    if args.output:
        held = Path(args.output) / 'recording'
        if held.exists() and any(held.iterdir()):
            raise ConfigError(f'--output {args.output} holds the run recorded in {held}; '
                              'nothing in it was changed: choose a new folder')
    run_dir = Path(args.output) if args.output else _run_dir(None, cfg['name'])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / 'config.yaml').write_text(cfg.to_yaml())
    return cfg, run_dir


def cmd_run(args: argparse.Namespace) -> int:
    cfg, run_dir = _run_folder(args)
    print(f'[rths] {cfg["name"]}: {cfg.n_steps} steps of {cfg["dt"]:g} s, {cfg["mode"]}, '
          f'backend {args.backend}; output in {run_dir}', file=sys.stderr, flush=True)
    notes = config_notes(cfg)
    reference = None
    if cfg['trajectory.kind'] == 'none':  # simulated once: for the notes and the report
        from rths_bringup.evaluation import ground_motion_notes, reference_response
        reference = reference_response(cfg)
        notes += ground_motion_notes(cfg, reference)
    for note in notes:
        print(f'[rths] NOTE: {note}', file=sys.stderr, flush=True)
    extra: dict = {'backend': args.backend, 'config': cfg['name']}
    failure = None
    if args.backend == 'offline':
        from rths_msgs_py.bag import write_recording

        from rths_bringup.offline import run_offline
        rec = run_offline(cfg, reference=reference)
        extra['recording'] = str(write_recording(rec, run_dir / 'recording',
                                                 cfg['recording.storage']))
        code = EXIT_DIVERGED if rec.diagnostics[-1]['values']['state'] == 'failed' else 0
        extra['run_status'] = EXIT_CODES[code]
    else:
        from rths_msgs_py.bag import RecordingError, read_recording

        from rths_bringup.graph import run_graph
        result = run_graph(cfg, run_dir, domain_id=args.domain_id, reference=reference)
        # the NS's own code where it has one (a stall it diagnosed), else the failed node's
        # (an NS the graph had to kill while stopping after another node failed has none)
        ns_code = result.exit_codes.get('numerical_substructure')
        if result.failed and (ns_code is None or ns_code < 0):
            ns_code = None
        code = EXIT_INTERRUPTED if result.interrupted else \
            EXIT_STALLED if result.overrun else \
            ns_code or (result.exit_codes[result.failed] if result.failed else 0)
        status = f'{result.failed} failed' if result.failed else EXIT_CODES.get(code, code)
        extra.update({'exit_codes': result.exit_codes, 'wall_time_s': round(result.wall_time, 2),
                      'recording': str(result.recording), 'ros_domain_id': result.domain_id,
                      'run_status': status if result.failed else
                      EXIT_CODES.get(code, f'exit code {code}')})
        print(f'[rths] graph ran in {result.wall_time:.1f} s in ROS domain {result.domain_id}: '
              f'{status}; recording {result.recording}', file=sys.stderr)
        # a node that failed has the last word, after whatever report the recording allows
        failure = f'[rths] {result.failed} exited with code ' \
            f'{result.exit_codes.get(result.failed)}: {result.failure} ' \
            f'(log: {result.logs[result.failed]})' if result.failed else \
            f'[rths] {result.overrun}' if result.overrun else None
        if result.interrupted:
            print('[rths] interrupted: the nodes are stopped and the recording is kept; the '
                  'report covers the steps it holds', file=sys.stderr)
        elif result.exit_codes.get('numerical_substructure'):
            print('[rths] numerical substructure log:\n'
                  + result.logs['numerical_substructure'].read_text()[-2000:], file=sys.stderr)
        try:
            # the run's own recording, just made: reported whatever the recorder lost (a
            # recorder that fell behind in real time), each gap a warning on every output
            rec = read_recording(result.recording, partial=True)
        except RecordingError as exc:
            print(f'[rths] no report: {exc}', file=sys.stderr)
            if failure:
                print(failure, file=sys.stderr)
            return code or 1
        if failure and not len(rec.steps):
            print('[rths] no report: the recording holds no step', file=sys.stderr)
            print(failure, file=sys.stderr)
            return code
    extra['limits'] = rec.limit_counts()
    _evaluate(rec, cfg, run_dir / 'report', cfg['description'] or cfg['name'], extra,
              reference=reference)
    print(f'[rths] report: {run_dir / "report"}', file=sys.stderr)
    print(run_dir / 'report')
    if failure:
        print(failure, file=sys.stderr)
    return code


def _evaluate(rec, cfg, folder: Path, title: str, extra: dict | None = None,
              noise_sigma: float | None = None, reference=None) -> dict:
    """Report with J1-J9 against the reference structure (when the run has one: simulated
    here unless given), the truth-based and noise-corrected tracking errors, and the figures
    printed."""
    from rths_bringup.evaluation import feedback_report, ground_motion_notes, \
        reference_response
    from rths_bringup.health import miss_causes
    from rths_bringup.metrics import CRITERIA, show, show_delay
    from rths_bringup.report import write_report
    from rths_numerical.factory import structure_from_parameters

    if cfg is not None and not (math.isclose(rec.dt, cfg['dt'], rel_tol=1e-9)
                                and rec.steps[-1] <= cfg.n_steps):
        raise ConfigError(f'{cfg.source}: {cfg.n_steps} steps of {cfg["dt"]:g} s, but the '
                          f'recording has {rec.steps[-1]} steps of {rec.dt:g} s: not a run of '
                          'this configuration')
    if reference is None and cfg is not None and cfg['trajectory.kind'] == 'none':
        reference = reference_response(cfg)
    notes = (config_notes(cfg) if cfg is not None else []) + \
        (ground_motion_notes(cfg, reference) if reference is not None else [])
    # the NS's matrices, for a yielding built-in structure's story loops
    structure = structure_from_parameters(node_parameters(cfg)['numerical_substructure']) \
        if cfg is not None and cfg['trajectory.kind'] == 'none' and \
        cfg['numerical.engine'] == 'builtin' else None
    feedback = feedback_report(rec, cfg) if cfg is not None else {}
    if feedback:
        extra = {**(extra or {}), 'feedback': feedback}
    metrics = write_report(rec, folder, title, extra, reference, noise_sigma, notes, structure)
    for name, m in metrics['actuators'].items():
        print(f'[rths] {name}: normalized RMS error '
              f'{show(m["normalized_rms_error_percent"], spec=".3f")} %, peak error '
              f'{show(m["peak_error_m"], 1e3, ".3f")} mm, {show_delay(m["delay_s"])} '
              '(correlation peak, to a fraction of a step)',
              file=sys.stderr)
        j = metrics['criteria'][name]
        print('[rths]   ' + '  '.join(f'{k} n/a' if j[k] is None else f'{k} {show(j[k], 1e3)} ms'
                                      if k == 'J1' else f'{k} {show(j[k])} %'
                                      for k in CRITERIA), file=sys.stderr)
        print(f'[rths]   (J1 is the benchmark\'s delay: whole steps of 1-50, so never below '
              f'one step, {show(cfg["dt"] if cfg else rec.dt, 1e3)} ms)', file=sys.stderr)
        noise = metrics['sensor_noise'][name]
        truth = f'J2true {show(j["J2true"])} %, J3true {show(j["J3true"])} % (against the ' \
            'plant\'s true displacement)' if j['J2true'] is not None else \
            'no plant truth recorded (J2true n/a)'
        floor = f'sensor noise {show(noise["sigma_m"], 1e6, ".1f")} um ({noise["source"]}): ' \
            f'noise floor {show(j["noise_floor"])} %, J2 corrected {show(j["J2corrected"])} %' \
            if noise['sigma_m'] is not None else f'sensor noise unknown: {noise["source"]}'
        print(f'[rths]   {truth}; {floor}', file=sys.stderr)
    for name, f in feedback.items():
        if 'unavailable' in f:
            print(f'[rths] feedback on {name}: {f["unavailable"]}', file=sys.stderr)
            continue
        recorded = f' ({show(f["command_noise_rms_recorded_m"], 1e6, ".2f")} um with this ' \
            'run\'s recorded noise)' if 'command_noise_rms_recorded_m' in f else ''
        print(f'[rths] feedback {f["kind"]} on {name}: gain margin {f["gain_margin_db"]:.1f} '
              f'dB, phase margin {f["phase_margin_deg"]:.1f} deg, peak |S| '
              f'{f["peak_sensitivity"]:.2f}; sensor noise into the command '
              f'{show(f["command_noise_rms"], 1e6, ".2f")} um RMS by design{recorded}, none '
              'without feedback', file=sys.stderr)
    if metrics['structure']:
        print('[rths] NS against the reference structure (std / peak error): ' + ', '.join(
            f'{dof} {show(e["std_error_percent"])} / {show(e["peak_error_percent"])} %'
            for dof, e in metrics['structure'].items()), file=sys.stderr)
    for node, t in metrics['real_time'].items():
        lag = f'; measurements {t["mean_measurement_lag_steps"]} steps older than in lock ' \
              f'step on average, {t["max_measurement_lag_steps"]} at most' \
            if 'mean_measurement_lag_steps' in t else ''
        causes = miss_causes(t)
        print(f'[rths] real time, {node}: {t["deadline_misses"]} periods missed in '
              f'{t["ticks"]} ticks{lag}' + (f'; {causes}' if causes else ''), file=sys.stderr)
    for warning in metrics['warnings']:  # last: what to read before trusting the figures
        print(f'[rths] WARNING: {warning}', file=sys.stderr)
    return metrics


def cmd_evaluate(args: argparse.Namespace) -> int:
    from rths_msgs_py.bag import read_recording
    from rths_msgs_py.progress import progress_bar

    from rths_bringup.evaluation import recorded_config
    rec = read_recording(args.recording, progress=progress_bar(f'reading {args.recording}'),
                         partial=args.partial)
    if args.config:
        cfg = load_config(args.config)
    else:
        try:
            cfg = recorded_config(rec, str(args.recording))
        except ConfigError as exc:  # still report the tracking, without J4-J9
            print(f'[rths] {exc}; no reference structure', file=sys.stderr)
            cfg = None
    out = Path(args.output) if args.output else Path(args.recording).parent / 'report'
    title = (cfg['description'] or cfg['name']) if cfg is not None else str(args.recording)
    metrics = _evaluate(rec, cfg, out, title, noise_sigma=args.noise_sigma)
    print(json.dumps({'tracking': metrics['actuators'], 'criteria': metrics['criteria'],
                      **({'partial': rec.gaps} if rec.gaps else {})}, indent=2))
    print(out)
    return 0


def _refuse_overwrite(output: str, force: bool) -> None:
    if Path(output).exists() and not force:
        raise ConfigError(f'{output} exists: pass --force to overwrite it, or choose another '
                          '--output')


def cmd_identify(args: argparse.Namespace) -> int:
    from rths_compensator.identification import IdentificationSettings, amplitude_lines, \
        fit_warnings, identify_bag

    _refuse_overwrite(args.output, args.force)
    settings = IdentificationSettings(order=args.order, **_spectral(args))
    plants = identify_bag(args.recording, args.output, settings, _topics(args), args.dt,
                          log=_say_read, amplitude_bags=args.compare or ())
    for p in plants:
        print(f'{p.name}: G_m = {p.model.b0:.6g} / (s^{p.model.order} + ...), '
              f'a = {[float(f"{a:.6g}") for a in p.model.a]}', file=sys.stderr)
        for e in p.errors:
            print(f'  {e.f_min:4g}-{e.f_max:<4g} Hz: magnitude error {e.magnitude_percent:6.2f} %,'
                  f' phase error {e.phase_deg:6.2f} deg', file=sys.stderr)
        for line in amplitude_lines(p):
            print(f'  {line}', file=sys.stderr)
        for warning in fit_warnings(p, settings):
            print(f'[rths] WARNING: {warning}', file=sys.stderr)
    print(args.output)
    return 0


def _say_read(note: str) -> None:
    """What an identification read (identification.recording_note), on the console."""
    print(f'[rths] read {note}', file=sys.stderr)


def _topics(args: argparse.Namespace) -> dict[str, str] | None:
    """The topic names given for a bag recorded elsewhere, by contract key."""
    return {key: getattr(args, f'{key}_topic') for key in ('desired', 'command', 'measurement')
            if getattr(args, f'{key}_topic', None)} or None


def cmd_identify_error(args: argparse.Namespace) -> int:
    from rths_compensator.identification import ErrorModelSettings, band_report_lines, \
        gain_step_text, identify_error_bag

    _refuse_overwrite(args.output, args.force)
    settings = ErrorModelSettings(
        magnitude_envelope=args.magnitude_envelope, phase_envelope=args.phase_envelope,
        sections=args.sections, min_damping=args.min_damping,
        max_inverse_gain=args.max_inverse_gain, weighting=args.weighting,
        static_gain_range=args.static_gain_range, out_of_band_weight=args.out_of_band_weight,
        max_lead=args.max_lead, resonances=args.resonances,
        resonance_min_damping=args.resonance_min_damping, gain_step=args.gain_step,
        **_spectral(args))
    models = identify_error_bag(args.recording, args.first_stage, args.output, settings,
                                topic_names=_topics(args), dt=args.dt, log=_say_read)
    for m in models:
        peak, where = m.model.inverse_peak_gain()
        print(f'{m.name}: G_e static gain {m.model.static_gain:.4f} with '
              f'{len(m.model.sections)} section(s){gain_step_text(m.model.gain_step)}; inverse peak gain {peak:.3f} at '
              f'{where:.1f} Hz', file=sys.stderr)
        for line in band_report_lines(m):
            print(f'  {line}', file=sys.stderr)
    print(args.output)
    return 0


class _HelpWithSettings(argparse.Action):
    """``--help`` of a command that reads a settings file: the usage, then every settings key
    with its default (built only when asked: the settings' modules are slow to import)."""

    def __init__(self, option_strings: list[str], dest: str, command: str,
                 help: str | None = None) -> None:  # noqa: A002 - argparse's name
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)
        self.command = command

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        from rths_compensator.identification import ErrorModelSettings, IdentificationSettings

        from rths_bringup.config import settings_keys_text
        if self.command == 'validate':
            from rths_bringup.validate import ValidationSettings as settings
        else:
            from rths_bringup.compare import ComparisonSettings as settings
        parser.epilog = settings_keys_text(settings, {'identification': IdentificationSettings,
                                                      'error_model': ErrorModelSettings})
        parser.print_help()
        parser.exit()


def cmd_validate(args: argparse.Namespace) -> int:
    from rths_bringup.validate import ValidationSettings, run_validation

    settings = ValidationSettings.from_yaml(args.config)
    out = Path(args.output) if args.output else _run_dir(None, 'validate')
    run_validation(settings, out)
    print(out / 'index.html')
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from rths_bringup.compare import ComparisonSettings, run_comparison

    settings = ComparisonSettings.from_yaml(args.config)
    out = Path(args.output) if args.output else _run_dir(None, 'compare')
    results = run_comparison(settings, out)
    from rths_bringup.compare import overview_table
    print('J2 (%), mean over the records and the perturbed plants:\n'
          + overview_table(results['summary'], 'J2')
          + '\nJ2true (%), against the plant\'s true displacement:\n'
          + overview_table(results['summary'], 'J2true'), file=sys.stderr)
    for note in results['notes']:
        print(f'note: {note}', file=sys.stderr)
    for warning in results['warnings']:
        print(f'WARNING: {warning}', file=sys.stderr)
    print(out / 'results.md')
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    from rths_bringup.graph import external_actuator_line, launch_line, started_nodes, \
        write_run_parameters

    cfg, run_dir = _run_folder(args)
    write_run_parameters(cfg, run_dir)
    external = '' if 'actuator' in started_nodes(cfg) else \
        f'\n{external_actuator_line(run_dir)[2:]}'
    print(f'[rths] parameter files of {cfg["name"]} in {run_dir / "params"}; on a full ROS 2 '
          f'install:\n  {launch_line(cfg, run_dir)}\nor the ros2 run lines in '
          f'{run_dir / "ros2_run.txt"}{external}; then rths evaluate {run_dir / "recording"}',
          file=sys.stderr)
    print(run_dir / 'params')
    return 0


def cmd_configs(_: argparse.Namespace) -> int:
    for name in BUILTIN_CONFIGS:
        print(f'{name}: {builtin_config_path(name)}')
    return 0


def _spectral(args: argparse.Namespace) -> dict:
    """The SpectralSettings fields from the options _add_spectral_options made."""
    return {'f_min': args.f_min, 'f_max': args.f_max, 'segment': args.segment,
            'window': args.window, 'overlap': args.overlap, 'min_coherence': args.min_coherence}


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}')
    return value


def _domain_id(text: str) -> int:
    """A ROS_DOMAIN_ID: Fast DDS derives its ports from it and refuses above 232."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError(f'a ROS domain id is 0-232, got {text!r}')
    return value


def _add_run_folder_arguments(parser: argparse.ArgumentParser) -> None:
    """CONFIG and --output, as _run_folder reads them (run, params)."""
    parser.add_argument('config', nargs='?', default=DEFAULT_CONFIG,
                        help=f'YAML file or built-in name ({", ".join(BUILTIN_CONFIGS)})')
    parser.add_argument('--output', help='run folder (default runs/<name>_<time>)')


def _add_spectral_options(parser: argparse.ArgumentParser, defaults: type) -> None:
    """Band and Welch options shared by identify and identify-error; defaults from the
    settings dataclass so there is one place for them."""
    parser.add_argument('--f-min', type=float, default=defaults.f_min, help='Hz')
    parser.add_argument('--f-max', type=float, default=defaults.f_max, help='Hz')
    parser.add_argument('--segment', type=float, default=defaults.segment,
                        help='Welch segment, s')
    parser.add_argument('--window', default=defaults.window, help='Welch window')
    parser.add_argument('--overlap', type=float, default=defaults.overlap,
                        help='Welch segment overlap, fraction')
    parser.add_argument('--min-coherence', type=float, default=defaults.min_coherence,
                        help='refuse a band whose median coherence is below this')


def _add_bag_options(parser: argparse.ArgumentParser, keys: tuple[str, ...]) -> None:
    """--dt and a --<key>-topic per contract key: reading a bag recorded elsewhere."""
    parser.add_argument('--dt', type=float, help='s: the loop period (None: the bag\'s rths.dt, '
                        'else the median spacing of the stamps; a dt they contradict is '
                        'refused)')
    for key in keys:
        parser.add_argument(f'--{key}-topic', help=f'{key} topic in a bag recorded elsewhere '
                            f'(None: /rths/{key})')


def main(argv: list[str] | None = None) -> None:
    from rths_compensator.error_model import TARGET_ENVELOPES, WEIGHTINGS
    from rths_compensator.identification import ErrorModelSettings, IdentificationSettings

    parser = argparse.ArgumentParser(prog='rths', description='Virtual real-time hybrid '
                                     'simulation with ROS 2.')
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run one configured test to its end and write a report')
    _add_run_folder_arguments(run)
    run.add_argument('--backend', choices=('ros', 'offline'), default='ros')
    run.add_argument('--domain-id', type=_domain_id, help='ROS_DOMAIN_ID for the graph '
                     '(0-232)')
    run.set_defaults(func=cmd_run)
    for name in ('evaluate', 'report'):
        ev = sub.add_parser(name, help='tracking metrics and J1-J9 of a recording against the '
                            'reference structure, with plots' + (' (= evaluate)' if
                                                               name == 'report' else ''))
        ev.add_argument('recording')
        ev.add_argument('--config', help='run configuration (default: the one the recording '
                        'carries)')
        ev.add_argument('--output', help='report folder (default: next to the recording)')
        ev.add_argument('--noise-sigma', type=_positive_float, metavar='M',
                        help='displacement-sensor noise sigma, m, for the noise-corrected J2 '
                        '(default: estimated where x_d is still for 0.5 s or more)')
        ev.add_argument('--partial', action='store_true',
                        help='score a recording with gaps (a segment missing or damaged, '
                        'steps without messages, the end of the run lost or never reached: '
                        'an interrupted run) on the steps it holds, with a warning on '
                        'every output (default: such a recording is an error naming the gap)')
        ev.set_defaults(func=cmd_evaluate)
    ident = sub.add_parser('identify', help='identify G_m from a recording and write the '
                           'compensator parameter file, a Bode plot and the response as CSV',
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ident.add_argument('recording', help='a recording folder or a rosbag2 bag')
    ident.add_argument('--output', default='compensator_params.yaml',
                       help='the parameter file (the plot and the CSV go beside it)')
    ident.add_argument('--force', action='store_true', help='overwrite an existing output')
    ident.add_argument('--order', type=int, default=IdentificationSettings.order,
                       help='order of the all-pole G_m')
    ident.add_argument('--compare', action='append', metavar='RECORDING',
                       help='a recording of the same rig at another amplitude (or band), '
                       'repeatable: its response is compared with the fitted one per band, '
                       'and a rig whose response changes with the amplitude beyond 1 %% or 1 '
                       'deg (and the estimates\' random error) is warned of')
    _add_spectral_options(ident, IdentificationSettings)
    _add_bag_options(ident, ('command', 'measurement'))
    ident.set_defaults(func=cmd_identify)
    err = sub.add_parser('identify-error', help='identify the error model G_e from a test run '
                         'with the first stage and write a two_stage parameter file',
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    err.add_argument('recording', help='a recording of a test run with the first stage')
    err.add_argument('--first-stage', required=True, help='the feedforward parameter file used')
    err.add_argument('--output', default='two_stage_params.yaml',
                     help='the parameter file (the plot goes beside it)')
    err.add_argument('--force', action='store_true', help='overwrite an existing output')
    _add_bag_options(err, ('desired', 'command', 'measurement'))
    _add_spectral_options(err, ErrorModelSettings)
    err.add_argument('--magnitude-envelope', choices=TARGET_ENVELOPES,
                     default=ErrorModelSettings.magnitude_envelope,
                     help="the fit's target: none = the measured |H_e| (default), lower = the "
                     "paper's lower envelope")
    err.add_argument('--phase-envelope', choices=TARGET_ENVELOPES,
                     default=ErrorModelSettings.phase_envelope,
                     help="none = the measured phase (default), upper = the paper's upper "
                     'envelope')
    err.add_argument('--sections', type=int, default=ErrorModelSettings.sections,
                     help='smooth second-order sections of G_e')
    err.add_argument('--min-damping', type=float, default=ErrorModelSettings.min_damping,
                     help='damping floor of those sections')
    err.add_argument('--max-inverse-gain', type=float,
                     default=ErrorModelSettings.max_inverse_gain,
                     help='refuse an inverse with more gain at any frequency')
    err.add_argument('--weighting', choices=WEIGHTINGS, default=ErrorModelSettings.weighting,
                     help='weights per frequency: log = coherence / f (every decade alike), '
                     'linear = coherence (every hertz alike, the paper\'s)')
    err.add_argument('--static-gain-range', type=float,
                     default=ErrorModelSettings.static_gain_range,
                     help='G_e(0) free within 1 +- this (0: fixed to 1)')
    err.add_argument('--out-of-band-weight', type=float,
                     default=ErrorModelSettings.out_of_band_weight,
                     help='weight of |G_e| = 1 above the band, relative to the in-band mean')
    err.add_argument('--max-lead', type=float, default=ErrorModelSettings.max_lead,
                     help='s: the largest delay G_e may hold, which the first stage absorbs '
                     '(0: none)')
    err.add_argument('--resonances', type=int, default=ErrorModelSettings.resonances,
                     help='lightly damped sections for a specimen mode that loads the actuator, '
                     'kept where they lower the fit cost by a tenth')
    err.add_argument('--resonance-min-damping', type=float,
                     default=ErrorModelSettings.resonance_min_damping,
                     help='damping floor of those sections')
    err.add_argument('--gain-step', action='store_true',
                     help='a lag-lead that lets the gain of the band\'s lower half differ from '
                     'the gain above it, kept where it lowers the fit cost by a hundredth (a '
                     'linear rig whose first stage has a static gain error; README, "The '
                     'two-stage on the two-story frame")')
    err.set_defaults(func=cmd_identify_error)
    val = sub.add_parser('validate', help="the paper's workflow on the simulated plant: "
                         'identify, build both stages, run the eight cases and a closed-loop '
                         'check', add_help=False,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    val.add_argument('-h', '--help', action=_HelpWithSettings, command='validate',
                     help='show this help, with every settings key and its default, and exit')
    val.add_argument('config', nargs='?', help='YAML with ValidationSettings keys (optional)')
    val.add_argument('--output', help='report folder (default runs/validate_<time>)')
    val.set_defaults(func=cmd_validate)
    cmp_ = sub.add_parser('compare', help='every compensator on the two-story frame, the '
                          'benchmark partitions, the MR damper frame and the yielding frame, '
                          'the benchmark records and perturbed plants: J1-J9 table',
                          add_help=False, formatter_class=argparse.RawDescriptionHelpFormatter)
    cmp_.add_argument('-h', '--help', action=_HelpWithSettings, command='compare',
                      help='show this help, with every settings key and its default, and exit')
    cmp_.add_argument('config', nargs='?', help='YAML with ComparisonSettings keys (optional)')
    cmp_.add_argument('--output', help='report folder (default runs/compare_<time>)')
    cmp_.set_defaults(func=cmd_compare)
    prm = sub.add_parser('params', help='write the nodes\' parameter files of a configuration '
                         'for ros2 launch / ros2 run on a full ROS 2 install, without running')
    _add_run_folder_arguments(prm)
    prm.set_defaults(func=cmd_params)
    cfgs = sub.add_parser('configs', help='list the built-in configurations')
    cfgs.set_defaults(func=cmd_configs)
    args = parser.parse_args(argv)
    from rths_msgs_py.bag import RecordingError

    from rths_bringup.graph import GraphError
    from rths_bringup.sweep import SweepError
    try:
        sys.exit(args.func(args))
    except (ConfigError, ValueError) as exc:
        print(f'rths: error: {exc}', file=sys.stderr)
        sys.exit(2)
    except (GraphError, RecordingError, SweepError) as exc:  # what a study kept stays
        print(f'rths: error: {exc}', file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print('rths: interrupted', file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)


if __name__ == '__main__':
    main()
