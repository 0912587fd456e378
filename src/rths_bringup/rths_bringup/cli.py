"""The ``rths`` command line.

    rths run [CONFIG] [--backend ros|offline] [--output DIR] [--domain-id N]
    rths report RECORDING [--output DIR]
    rths configs

CONFIG is a YAML file or a built-in configuration name (default: two_story_el_centro).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from pathlib import Path

from rths_bringup.config import BUILTIN_CONFIGS, ConfigError, builtin_config_path, load_config

DEFAULT_CONFIG = 'two_story_el_centro'
EXIT_CODES = {0: 'finished', 2: 'configuration error', 3: 'stalled'}


def _run_dir(base: Path | None, name: str) -> Path:
    stamp = _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    folder = (base or Path('runs')) / f'{name}_{stamp}'
    suffix = 1
    while folder.exists():
        folder = folder.with_name(f'{name}_{stamp}_{suffix}')
        suffix += 1
    folder.mkdir(parents=True)
    return folder


def cmd_run(args: argparse.Namespace) -> int:
    from rths_bringup.report import write_report

    cfg = load_config(args.config)
    run_dir = Path(args.output) if args.output else _run_dir(None, cfg['name'])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / 'config.yaml').write_text(cfg.to_yaml())
    print(f'[rths] {cfg["name"]}: {cfg.n_steps} steps of {cfg["dt"]:g} s, {cfg["mode"]}, '
          f'backend {args.backend}; output in {run_dir}', file=sys.stderr, flush=True)
    extra: dict = {'backend': args.backend, 'config': cfg['name']}
    if args.backend == 'offline':
        from rths_bringup.offline import run_offline
        rec = run_offline(cfg)
        code = 0
    else:
        from rths_msgs_py.bag import RecordingError, read_recording

        from rths_bringup.graph import run_graph
        result = run_graph(cfg, run_dir, domain_id=args.domain_id)
        code = result.exit_codes.get('numerical_substructure') or 0
        extra.update({'exit_codes': result.exit_codes, 'wall_time_s': round(result.wall_time, 2),
                      'recording': str(result.recording),
                      'run_status': EXIT_CODES.get(code, f'exit code {code}')})
        print(f'[rths] graph ran in {result.wall_time:.1f} s: '
              f'{EXIT_CODES.get(code, code)}; recording {result.recording}', file=sys.stderr)
        if code != 0:
            print(f'[rths] numerical substructure log:\n'
                  + result.logs['numerical_substructure'].read_text()[-2000:], file=sys.stderr)
        try:
            rec = read_recording(result.recording)
        except RecordingError as exc:
            print(f'[rths] no report: {exc}', file=sys.stderr)
            return code or 1
        extra['limits'] = [d['values'] for d in rec.diagnostics
                           if d['name'].endswith('actuator')][-1:] or {}
    metrics = write_report(rec, run_dir / 'report', cfg['description'] or cfg['name'], extra)
    for name, m in metrics['actuators'].items():
        print(f'[rths] {name}: normalized RMS error {m["normalized_rms_error_percent"]:.3f} %, '
              f'peak error {1e3 * m["peak_error_m"]:.3f} mm, delay {1e3 * m["delay_s"]:.2f} ms',
              file=sys.stderr)
    print(f'[rths] report: {run_dir / "report"}', file=sys.stderr)
    print(run_dir / 'report')
    return code


def cmd_report(args: argparse.Namespace) -> int:
    from rths_msgs_py.bag import read_recording

    from rths_bringup.report import write_report
    rec = read_recording(args.recording)
    out = Path(args.output) if args.output else Path(args.recording).parent / 'report'
    metrics = write_report(rec, out, Path(args.recording).name)
    print(json.dumps(metrics['actuators'], indent=2))
    print(out)
    return 0


def cmd_configs(_: argparse.Namespace) -> int:
    for name in BUILTIN_CONFIGS:
        print(f'{name}: {builtin_config_path(name)}')
    return 0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog='rths', description='Virtual real-time hybrid '
                                     'simulation with ROS 2.')
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run one configured test to its end and write a report')
    run.add_argument('config', nargs='?', default=DEFAULT_CONFIG,
                     help=f'YAML file or built-in name ({", ".join(BUILTIN_CONFIGS)})')
    run.add_argument('--backend', choices=('ros', 'offline'), default='ros')
    run.add_argument('--output', help='run folder (default runs/<name>_<time>)')
    run.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID for the graph')
    run.set_defaults(func=cmd_run)
    rep = sub.add_parser('report', help='report on a recording')
    rep.add_argument('recording')
    rep.add_argument('--output')
    rep.set_defaults(func=cmd_report)
    cfgs = sub.add_parser('configs', help='list the built-in configurations')
    cfgs.set_defaults(func=cmd_configs)
    args = parser.parse_args(argv)
    try:
        sys.exit(args.func(args))
    except (ConfigError, ValueError) as exc:
        print(f'rths: error: {exc}', file=sys.stderr)
        sys.exit(2)


if __name__ == '__main__':
    main()
