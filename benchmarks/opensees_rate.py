"""The OpenSees numerical substructure's cost per step beside the built-in one's, and the
highest real-time rate the nonlinear OpenSees frame holds (issue 26, part 6).

    source env.sh && python benchmarks/opensees_rate.py [--steps 8192] [--seconds 12]

Per step: the NS alone (no ROS), stepped ``--steps`` times under El Centro with a 2.5 Hz
force, its wall time per step; the built-in two-story frame (matrices, CR) is the baseline
measured in the same run, and each OpenSees example is given as a multiple of it:
docs/examples/opensees_two_story (the same frame, one DOF) and docs/examples/opensees_frame
(18 DOFs, six Steel01 fiber-section columns). Then the frame's run configuration in real
time with the recorder, its loop nodes in separate processes, at 256-2048 Hz for
``--seconds`` (the record's quiet first 5 s included), and the highest rate at which the
NS missed fewer than 0.1 % of its periods (``--seconds 0`` skips it).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / 'docs' / 'examples'


def cost_per_step(make, steps: int, dt: float) -> float:
    """Seconds per step of the substructure ``make(ground)`` builds."""
    from rths_numerical.factory import DEFAULTS, ground_acceleration
    from rths_numerical.substructure import GroundInput

    ag = ground_acceleration({**DEFAULTS, 'ground_motion.source': 'el_centro',
                              'ground_motion.scale': 0.4}, dt, steps)
    ns = make(GroundInput.from_acceleration(ag, dt))
    ns.start()
    force = 300.0 * np.sin(2 * np.pi * 2.5 * dt * np.arange(steps))
    start = time.perf_counter()
    for k in range(steps):
        ns.advance(force[k:k + 1])
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--steps', type=int, default=8192)
    parser.add_argument('--seconds', type=float, default=12.0)
    parser.add_argument('--domain', type=int, default=57)
    args = parser.parse_args()
    from rths_numerical.opensees import OpenSeesSubstructure
    from rths_numerical.structure import two_story_frame
    from rths_numerical.substructure import NumericalSubstructure

    dt = 1.0 / 1024
    cases = {
        'built-in two-story (CR)': lambda g: NumericalSubstructure(two_story_frame(), 'cr', dt, g),
        'OpenSees two-story': lambda g: OpenSeesSubstructure(
            EXAMPLES / 'opensees_two_story' / 'model.py', ['actuator_1'], dt, g),
        'OpenSees nonlinear frame': lambda g: OpenSeesSubstructure(
            EXAMPLES / 'opensees_frame' / 'model.py', ['actuator_1'], dt, g),
    }
    baseline = None
    for name, make in cases.items():
        cost = cost_per_step(make, args.steps, dt)
        baseline = baseline or cost
        print(f'{name:26s} {cost * 1e6:8.1f} us per step  ({cost / baseline:5.1f} x the '
              f'built-in; {100 * cost / dt:.1f} % of a 1024 Hz period)', flush=True)
    if args.seconds > 0:
        sys.path.insert(0, str(Path(__file__).parent))
        from loop_rate import held_rates
        print(f'real time, {EXAMPLES / "opensees_frame" / "run.yaml"}, with the recorder:',
              flush=True)
        held_rates(args.seconds, args.domain, str(EXAMPLES / 'opensees_frame' / 'run.yaml'),
                   ('separate',))


if __name__ == '__main__':
    main()
