"""The offline backend: the same algorithm objects and the same step order as the ROS graph,
in one Python loop with no ROS at all."""
from __future__ import annotations

import sys
import time

import numpy as np
from rths_actuator_sim.factory import actuators_from_parameters, limit_report
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter, limit_values
from rths_compensator.registry import make_compensator
from rths_msgs_py.bag import CUSTOM_RIG, CUSTOM_RUN_CONFIG, Recording
from rths_msgs_py.signals import Measurement
from rths_numerical.divergence import CLIPPING_WINDOW, EXIT_DIVERGED, ClippingWatch, \
    divergence_code, divergence_message
from rths_numerical.factory import substructure_from_parameters
from rths_numerical.trajectory import TrajectorySource

from rths_bringup.config import RunConfig, node_parameters, rig_name
from rths_bringup.evaluation import ReferenceResponse, divergence_parameters


def run_offline(cfg: RunConfig, progress: bool = True,
                reference: ReferenceResponse | None = None) -> Recording:
    """Run ``cfg`` to its end, or to the step it diverged at (:mod:`rths_numerical.divergence`
    by ``cfg``'s reference response, given or simulated here, as the ROS graph's NS stops
    it: its end is then ``failed``, with the message); rows of the result are steps 0..the
    last."""
    params = node_parameters(cfg)
    dt, names = cfg['dt'], list(cfg['actuators'])
    bound = divergence_parameters(cfg, reference).get('divergence_bound')
    clipping = ClippingWatch(names, dt) if bound is not None else None
    look_every = max(1, int(np.ceil(CLIPPING_WINDOW / dt)))  # steps
    ns = substructure_from_parameters(params['numerical_substructure'], dt)
    compensator = make_compensator(cfg['compensator.algorithm'], params['compensator'], names, dt)
    bank = actuators_from_parameters(params['actuator'], names, dt)
    n, m = ns.n_steps + 1, len(names)
    # the compensator node's safety stage: no command beyond the limits leaves it
    safety = CommandLimiter(ActuatorLimits.from_parameters(params['compensator']), dt, m)
    force = np.zeros(m)
    out = {key: np.empty((n, m)) for key in ('xd', 'vd', 'ad', 'u', 'xm', 'fm', 'xt', 'ft')}
    motion = ns.start()
    every = max(1, n // 10)
    t0 = time.monotonic()
    end = {'state': 'finished', 'last_step': str(n - 1)}, 'finished'
    for k in range(n):
        u, acted = safety.apply(k, compensator.step(motion), force)
        if np.count_nonzero(acted):
            compensator.limited(acted.any(axis=1))
        result = bank.step(k, u)
        force = result.force
        compensator.observe(Measurement(k, result.displacement, force))
        for key, value in (('xd', motion.position), ('vd', motion.velocity),
                           ('ad', motion.acceleration), ('u', u),
                           ('xm', result.displacement), ('fm', force),
                           ('xt', result.true_displacement), ('ft', result.true_force)):
            out[key][k] = value
        stopped = None
        if bound is not None:  # the NS node's divergence stop
            if divergence_code(motion.position, result.displacement, bound):
                stopped = divergence_message(k, dt, names, motion.position,
                                             result.displacement, bound)
            elif k % look_every == 0:
                stopped = clipping.update('compensator', k, limit_values(safety.events, names))
        if stopped:
            end = {'state': 'failed', 'last_step': str(k), 'exit_code': str(EXIT_DIVERGED)}, \
                stopped
            n = k + 1
            out = {key: value[:n] for key, value in out.items()}
            break
        if progress and k % every == 0 and k:
            print(f'  offline step {k}/{n - 1} ({100 * k // (n - 1)} %), '
                  f'{k / (time.monotonic() - t0):.0f} steps/s', file=sys.stderr, flush=True)
        if k < n - 1:
            motion = ns.advance(force)
    limits = {key: str(value) for key, value in limit_report(bank, names).items()}
    safety_limits = {key: str(value) for key, value in
                     limit_values(safety.events, names).items()}
    state = {**safety_limits, **{k: str(v) for k, v in compensator.diagnostics(names).items()}}
    compensator_diagnostics = [{'name': 'offline/compensator', 'level': 0,
                                'message': 'running', 'values': state}]
    structure = {}
    if not isinstance(ns, TrajectorySource):
        structure = {'structure_names': list(ns.structure.dof_names),
                     'structure_position': ns.displacement[:n].copy(),
                     'structure_velocity': ns.velocity[:n].copy()}
    return Recording(dt=dt, names=names, steps=np.arange(n), desired_position=out['xd'],
                     desired_velocity=out['vd'], desired_acceleration=out['ad'],
                     command=out['u'], measured_position=out['xm'], measured_force=out['fm'],
                     true_position=out['xt'], true_force=out['ft'],
                     diagnostics=[{'name': 'offline/actuator', 'level': 0, 'message': 'limits',
                                   'values': limits}] + compensator_diagnostics + [
                         {'name': 'offline/numerical_substructure',
                          'level': 0 if end[0]['state'] == 'finished' else 2,
                          'message': end[1], 'values': end[0]}],
                     metadata={CUSTOM_RUN_CONFIG: cfg.to_yaml(), CUSTOM_RIG: rig_name(cfg)},
                     **structure)
