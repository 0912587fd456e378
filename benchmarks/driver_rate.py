"""A lab's driver on the driver kit, in real time: the example bridge
(docs/examples/hardware_bridge/bridge.py, rths_msgs_py.driver) as the actuator of the
default two-story frame at 1024 Hz with the recorder, started as the README's hardware path
says, against the same bridge in lock step in the same run (the baseline of J2 and J4).

    source env.sh && python benchmarks/driver_rate.py [--seconds 10] [--repeat 3] [--plain]
                                                      [--processes separate|composed]

The J4 of these runs compares the frame with a spring the bridge is not (the reference
holds the configured specimen): only its ratio to lock step means anything. Per run: the
NS's missed periods, the measurement lag (mean, p99, max steps older than in
lock step), the steps the recording lacks, and J2, J4 as ratios to lock step's. A run holds
real time when it misses fewer than 0.1 % of its periods, lacks no step, lags 0.1 steps or
less on average and 1 or less at p99, and its J2 and J4 are within 10 % of lock step's
(issue 23's figures). ``--plain`` adds, for information, one real-time run of the plain
rclpy bridge beside it (plain_rclpy_bridge.py: rclpy.spin_once at the default priority).
The bridge runs uncompensated (it is no rig the built-in compensator was identified on),
the simulated actuator with the built-in compensator: the figures compared are each one's
real time against its own lock step.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / 'docs' / 'examples' / 'hardware_bridge'
HELD = {'missed': 0.001, 'lag_mean': 0.1, 'lag_p99': 1, 'criteria': 0.10}


def run_once(seconds: float, mode: str, domain: int, bridge: str | None = 'bridge.py',
             processes: str = 'separate') -> dict:
    """One run of the frame with ``bridge`` as its actuator (None: the simulated actuator,
    the same kit with the plant behind it): the NS's timing, the steps the recording lacks,
    J2 and J4 (%)."""
    from rths_bringup.config import load_config, validate
    from rths_bringup.graph import run_graph, write_run_parameters
    from rths_bringup.health import real_time
    from rths_bringup.report import write_report
    from rths_bringup.evaluation import reference_response
    from rths_msgs_py.bag import read_recording

    base = load_config('two_story_el_centro')
    # the bridge is no rig the built-in compensator was identified on: uncompensated; the
    # simulated actuator keeps it (uncompensated, the frame's stiff story diverges)
    external = {'actuator_node': 'external', 'compensator': {
        **base.values.get('compensator', {}), 'algorithm': 'none'}} if bridge else {}
    cfg = validate(dict(base.values, duration=seconds, mode=mode, processes=processes,
                        **external),
                   'driver benchmark')
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        reference = reference_response(cfg)
        params = write_run_parameters(cfg, run_dir, reference=reference)['actuator']
        args = ['--ros-args', '-r', '__ns:=/rths', '--params-file', str(params)] \
            if bridge == 'bridge.py' else []
        proc = subprocess.Popen([sys.executable, str(EXAMPLES / bridge), *args],
                                env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) \
            if bridge is not None else None
        try:
            result = run_graph(cfg, run_dir, domain_id=domain, quiet=True, reference=reference)
        finally:
            if proc is not None and proc.poll() is None:
                proc.terminate()
            if proc is not None:
                proc.wait(timeout=10)
        rec = read_recording(result.recording, partial=True)
        ns = dict(real_time(rec).get('numerical_substructure', {}))
        metrics = write_report(rec, run_dir / 'report', 'driver benchmark', None, reference)
        j = metrics['criteria'][cfg['actuators'][0]]
        return {**ns, 'missing_steps': int((~rec.complete_rows()).sum()),
                'exit_code': result.exit_codes.get('numerical_substructure'),
                'J2': j['J2'], 'J4': j['J4']}


def verdict(run: dict, lock: dict) -> tuple[bool, str]:
    ticks, misses = int(run.get('ticks', 0)), int(run.get('deadline_misses', 0))
    share = misses / max(ticks + misses, 1)
    mean = float(run.get('mean_measurement_lag_steps', 'nan'))
    p99 = int(run.get('p99_measurement_lag_steps', 10 ** 6))
    r2, r4 = run['J2'] / lock['J2'], run['J4'] / lock['J4']
    held = (run['exit_code'] == 0 and share < HELD['missed'] and run['missing_steps'] == 0
            and mean <= HELD['lag_mean'] and p99 <= HELD['lag_p99']
            and abs(r2 - 1) <= HELD['criteria'] and abs(r4 - 1) <= HELD['criteria'])
    return held, (f'missed {misses} of {ticks + misses} periods ({100 * share:.3f} %), lag '
                  f'mean {mean:.2f} / p99 {p99} / max {run.get("max_measurement_lag_steps")} '
                  f'steps, {run["missing_steps"]} steps missing, J2 {run["J2"]:.3f} % '
                  f'(x{r2:.3f} lock step), J4 {run["J4"]:.3f} % (x{r4:.3f}), exit code '
                  f'{run["exit_code"]}; steal {run.get("steal_s", "?")} s, '
                  f'{run.get("misses_with_steal", "?")} misses in seconds with steal; '
                  f'{run.get("scheduling", "")}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--domain', type=int, default=61)
    parser.add_argument('--plain', action='store_true')
    parser.add_argument('--processes', default='separate', choices=('separate', 'composed'),
                        help='the compensator and the NS in processes of their own, or '
                             'composed in one (the driver is always its own)')
    args = parser.parse_args()
    locks = {name: run_once(args.seconds, 'lockstep', args.domain, bridge, args.processes)
             for name, bridge in (('kit driver', 'bridge.py'), ('simulated actuator', None))}
    for name, lock in locks.items():
        print(f'{name}, lock step (baseline): J2 {lock["J2"]:.3f} %, J4 {lock["J4"]:.3f} %, '
              f'{lock["missing_steps"]} steps missing, exit code {lock["exit_code"]}',
              flush=True)
    held = {name: 0 for name in locks}
    for k in range(args.repeat):  # alternating: the machine's drift hits both alike
        for name, bridge in (('kit driver', 'bridge.py'), ('simulated actuator', None)):
            ok, line = verdict(run_once(args.seconds, 'realtime', args.domain, bridge,
                                        args.processes), locks[name])
            held[name] += ok
            print(f'{name}, real time, run {k + 1}: {line}{"  held" if ok else ""}',
                  flush=True)
    for name, count in held.items():
        print(f'{name}: real time held in {count} of {args.repeat} runs at 1024 Hz '
              f'({args.seconds:g} s, recorder on, {args.processes})')
    lock = locks['kit driver']
    if args.plain:
        ok, line = verdict(run_once(args.seconds, 'realtime', args.domain,
                                    'plain_rclpy_bridge.py'), lock)
        print(f'plain rclpy driver, real time: {line}{"  held" if ok else ""}')


if __name__ == '__main__':
    main()
