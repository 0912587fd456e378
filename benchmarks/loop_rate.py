"""Lock-step steps per second of the three-process RTHS graph, against the raw round rate of a
bare three-node rclpy publisher/subscriber ring measured in the same run.

    source env.sh && python benchmarks/loop_rate.py [--steps 3000] [--repeat 9]

The ring passes one sensor_msgs/JointState around three processes (same QoS and the same
spin loop as the RTHS nodes, rclpy's own SingleThreadedExecutor: plain rclpy), as message
objects; the graph is numerical_substructure -> compensator -> actuator in lock-step,
without the recorder (and, for the recorder's cost, ``--recorder-pairs`` alternating pairs
without and with it, their ratio's median). Rates exclude start-up: they
are taken between 10 % and 100 % of the rounds. On a shared two-core machine either rate
drifts by 30 % within a minute, so the two are measured in many short alternating pairs and
the ratio is the median of the pairs'.

The RTHS nodes publish and take serialized messages (rths_msgs_py.fixed_layout) and spin the
LoopExecutor (rths_msgs_py.loop_executor): that is where their lead over plain rclpy comes
from. For information, the ring is measured once more forwarding serialized messages on the
LoopExecutor, the fastest these parts pass a message around; the graph's rate is given as a
fraction of that too. Last, a real-time run of the default graph (1024 Hz, recorder on) is
measured against the wall clock: the share of its periods the NS ticked, and how many steps
older than in lock step its measurements were. Then, for the loop nodes in separate
processes and composed in one, the highest of 256, 512, 1024 and 2048 Hz at which the NS
misses fewer than 0.1 % of its periods over 20 s with the recorder, and the measurement
lag there (``--rates 0`` skips it). Before that, each layout's CPU per step and thread at
1024 Hz in real time with the recorder (``benchmarks/cpu_budget.py``; ``--budget 0`` skips
it).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RING = ['ring_a', 'ring_b', 'ring_c']


def ring_node(index: int, rounds: int, raw: bool) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.node import Node
    from rclpy.task import Future
    from rths_msgs_py.loop_executor import LoopExecutor
    from rths_msgs_py.node_support import spin_until_done
    from rths_msgs_py.qos import control_loop_qos
    from sensor_msgs.msg import JointState

    RCLError = rclpy_implementation.RCLError  # raised if the signal lands inside a spin
    rclpy.init()
    node = Node(RING[index])
    qos = control_loop_qos()
    pub = node.create_publisher(JointState, f'/bench/{RING[(index + 1) % 3]}', qos)
    done = Future()
    msg = JointState(name=['actuator_1'], position=[0.0], effort=[0.0])
    state = {'n': 0, 't10': None}

    def on_message(m: JointState | bytes) -> None:
        if index != 0:
            pub.publish(m)
            return
        state['n'] += 1
        if state['n'] == rounds // 10:
            state['t10'] = time.perf_counter()
        if state['n'] >= rounds:
            rate = (rounds - rounds // 10) / (time.perf_counter() - state['t10'])
            print(f'RING_RATE {rate:.1f}', flush=True)
            done.set_result(True)
            return
        pub.publish(m)

    node.create_subscription(JointState, f'/bench/{RING[index]}', on_message, qos, raw=raw)

    def start() -> None:
        if pub.get_subscription_count() and node.count_publishers(f'/bench/{RING[0]}') and \
                node.count_subscribers(f'/bench/{RING[2]}'):
            timer.cancel()
            pub.publish(msg)
    timer = node.create_timer(0.05, start) if index == 0 else None
    executor = LoopExecutor() if raw else SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if index == 0:
            spin_until_done(executor, done)  # as the RTHS nodes spin (a hang: see the parent)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException, RCLError):  # terminated by the parent
        pass
    finally:
        rclpy.try_shutdown()


def measure_ring(rounds: int, env: dict, raw: bool = False) -> float:
    procs = [subprocess.Popen([sys.executable, __file__, '--ring-node', str(i), '--steps',
                               str(rounds)] + ['--raw'] * raw, env=env, stdout=subprocess.PIPE,
                              text=True)
             for i in (2, 1, 0)]
    out, _ = procs[-1].communicate(timeout=600)
    for p in procs[:-1]:
        p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:  # rclpy's signal handling can miss one: seen once
            p.kill()
            p.wait()
    return float(re.search(r'RING_RATE ([0-9.]+)', out).group(1))


def graph_rate(log: Path) -> float:
    """Steps per second between the NS's 10 % and 100 % progress lines."""
    stamps = {}
    for line in log.read_text().splitlines():
        m = re.search(r'\[(\d+\.\d+)\].*step (\d+)/(\d+) \((\d+) %\)', line)
        if m:
            stamps[int(m.group(4))] = (float(m.group(1)), int(m.group(2)))
    (t10, s10), (t100, s100) = stamps[10], stamps[100]
    return (s100 - s10) / (t100 - t10)


def measure_graph(steps: int, domain: int, with_recorder: bool) -> float:
    from rths_bringup import graph
    from rths_bringup.config import load_config, validate

    cfg = load_config('two_story_el_centro')
    values = dict(cfg.values, duration=steps * cfg['dt'])
    cfg = validate(values, 'benchmark')
    with tempfile.TemporaryDirectory() as tmp:
        result = graph.run_graph(cfg, Path(tmp), domain_id=domain, quiet=True,
                                 record=with_recorder)
        return graph_rate(result.logs['numerical_substructure'])


def measure_real_time(seconds: float, domain: int, rate: float = 1024.0,
                      processes: str = 'separate',
                      config: str = 'two_story_el_centro') -> dict[str, str]:
    """The NS's timing statistics of a real-time run of the default graph (or ``config``)
    at ``rate`` Hz, recorder on, its loop nodes in separate processes or ``composed`` in
    one; also how many steps the recording lacks."""
    from rths_bringup import graph
    from rths_bringup.config import load_config, validate
    from rths_bringup.health import real_time
    from rths_msgs_py.bag import read_recording

    cfg = load_config(config)
    cfg = validate(dict(cfg.values, duration=seconds, mode='realtime', dt=1.0 / rate,
                        processes=processes), 'benchmark')
    with tempfile.TemporaryDirectory() as tmp:
        result = graph.run_graph(cfg, Path(tmp), domain_id=domain, quiet=True)
        rec = read_recording(result.recording, partial=True)  # what the recorder lost counts
        ns = dict(real_time(rec).get('numerical_substructure', {}))
        ns['missing_steps'] = str(int((~rec.complete_rows()).sum()))
        ns['exit_code'] = str(result.exit_codes.get('numerical_substructure'))
        return ns


#: Hz: the loop rates tried, and the share of missed periods a rate may have to be held
RATES = (256.0, 512.0, 1024.0, 2048.0)
HELD = 0.001


def held_rates(seconds: float, domain: int, config: str = 'two_story_el_centro',
               layouts: tuple[str, ...] = ('separate', 'composed')) -> None:
    """Per process layout, every rate of :data:`RATES` for ``seconds`` with the recorder,
    and the highest at which the NS missed fewer than 0.1 % of its periods."""
    for processes in layouts:
        best = None
        for rate in RATES:
            ns = measure_real_time(seconds, domain, rate, processes, config)
            if 'ticks' not in ns:
                print(f'  {processes:9s} {rate:6.0f} Hz: no timing (exit code '
                      f'{ns["exit_code"]})', flush=True)
                continue
            ticks, misses = int(ns['ticks']), int(ns['deadline_misses'])
            share = misses / (ticks + misses)
            held = share < HELD and ns['exit_code'] == '0'
            best = (rate, ns) if held else best
            print(f'  {processes:9s} {rate:6.0f} Hz: missed {misses} of {ticks + misses} '
                  f'periods ({100 * share:.2f} %), measurement lag mean '
                  f'{ns.get("mean_measurement_lag_steps", "n/a")} / p99 '
                  f'{ns.get("p99_measurement_lag_steps", "n/a")} / max '
                  f'{ns.get("max_measurement_lag_steps", "n/a")} steps, '
                  f'{ns["missing_steps"]} steps missing; steal {ns.get("steal_s", "?")} s, '
                  f'{ns.get("misses_with_steal", "?")} misses in seconds with steal'
                  f'{"  held" if held else ""}', flush=True)
        if best is None:
            print(f'{processes}: no rate of {RATES} held below {100 * HELD:g} % missed periods')
        else:
            rate, ns = best
            print(f'{processes}: highest rate held over {seconds:g} s with the recorder: '
                  f'{rate:.0f} Hz (lag mean {ns.get("mean_measurement_lag_steps")}, p99 '
                  f'{ns.get("p99_measurement_lag_steps")}, max '
                  f'{ns.get("max_measurement_lag_steps")} steps; {ns.get("scheduling")})')


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--steps', type=int, default=3000)
    parser.add_argument('--repeat', type=int, default=9,
                        help='ring/graph pairs, run alternately; the ratio is their median')
    parser.add_argument('--recorder-pairs', type=int, default=3,
                        help='graph pairs without and with the recorder; its ratio is their '
                             'median')
    parser.add_argument('--ring-node', type=int)
    parser.add_argument('--raw', action='store_true',
                        help='(ring node) serialized messages, on the LoopExecutor')
    parser.add_argument('--real-time', type=float, default=5.0,
                        help='seconds of the real-time run (0: none)')
    parser.add_argument('--budget', type=float, default=10.0,
                        help='seconds of each real-time run whose CPU per thread is measured '
                        '(0: none)')
    parser.add_argument('--rates', type=float, default=20.0,
                        help='seconds of each real-time run of the rate sweep (0: none)')
    args = parser.parse_args()
    if args.ring_node is not None:
        ring_node(args.ring_node, args.steps, args.raw)
        return
    domain = 90 + os.getpid() % 9
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    # Alternating the two, pair by pair, keeps a slow spell of a shared machine from
    # landing on one side of the ratio only.
    rings, graphs = [], []
    for i in range(args.repeat):
        rings.append(measure_ring(args.steps, env))
        graphs.append(measure_graph(args.steps, domain, with_recorder=False))
        print(f'pair {i + 1}/{args.repeat}: ring {rings[-1]:7.1f} rounds/s, graph '
              f'{graphs[-1]:7.1f} steps/s, ratio {graphs[-1] / rings[-1]:.2f}', flush=True)
    # the recorder's cost, as the ratio of alternating pairs with and without it (one run
    # against the median of others mixed the machine's drift into it: 0.66 against pairs'
    # 0.74-0.83 the same hour)
    recorded = []
    for i in range(args.recorder_pairs):
        alone = measure_graph(args.steps, domain, with_recorder=False)
        recorded.append((measure_graph(args.steps, domain, with_recorder=True), alone))
    graph_rec = statistics.median(r for r, _ in recorded)
    recorder_ratio = statistics.median(r / a for r, a in recorded)
    ring_raw = measure_ring(args.steps, env, raw=True)
    ring, graph = statistics.median(rings), statistics.median(graphs)
    ratios = [g / r for g, r in zip(graphs, rings)]
    ratio = statistics.median(ratios)
    print(f'bare 3-process rclpy ring:             {ring:8.1f} rounds/s (median)')
    print(f'RTHS lock-step graph (3 processes):    {graph:8.1f} steps/s  (median)  '
          f'ratio {ratio:.2f} (median of {len(ratios)} pairs, range {min(ratios):.2f}-'
          f'{max(ratios):.2f}; target >= 0.80)')
    print(f'RTHS lock-step graph + recorder:       {graph_rec:8.1f} steps/s  '
          f'ratio {graph_rec / ring:.2f}; against the graph without it {recorder_ratio:.2f} '
          f'(median of {len(recorded)} pairs, range '
          f'{min(r / a for r, a in recorded):.2f}-{max(r / a for r, a in recorded):.2f}; '
          'issue 27 asks >= 0.80)')
    print(f'ring of serialized messages on the LoopExecutor (info): {ring_raw:8.1f} '
          f'rounds/s  graph / this {graph / ring_raw:.2f}')
    if args.real_time > 0:
        ns = measure_real_time(args.real_time, domain)
        ticks, misses = int(ns['ticks']), int(ns['deadline_misses'])
        print(f'real time, {args.real_time:g} s at 1024 Hz with the recorder: the NS ticked '
              f'{ticks / (ticks + misses):.3f} of the wall clock\'s periods ({misses} missed '
              f'of {ticks + misses}); its measurements were {ns["mean_measurement_lag_steps"]}'
              f' steps older than in lock step on average, {ns["max_measurement_lag_steps"]} '
              'at most')
    if args.budget > 0:
        import cpu_budget  # beside this script
        for processes in ('separate', 'composed'):
            b = cpu_budget.measure(1024.0, args.budget, processes, domain)
            print(f'CPU per step (benchmarks/cpu_budget.py), {processes}, real time at 1024 '
                  f'Hz with the recorder ({b.steps} steps in {b.wall:.1f} s):', flush=True)
            print('\n'.join(b.lines()), flush=True)
    if args.rates > 0:
        print(f'real-time rates held (fewer than {100 * HELD:g} % of periods missed over '
              f'{args.rates:g} s, recorder on):', flush=True)
        held_rates(args.rates, domain)


if __name__ == '__main__':
    main()
