"""Offline batch runs: one run configuration on many plants and with many compensators, all
stepped together as rows of the same vectorized algorithm objects.

A batch is the set of single runs that differ from ``cfg`` only in the compensator
(algorithm and its parameters) and the plant's perturbation seed; row (a, p) equals
:func:`rths_bringup.offline.run_offline` of that single run (and so the ROS lock-step run) to
rounding, because every object computes each row with the row's own state. What a batch
adds is speed (one numpy operation per step for all rows) and instability handling: a row
whose tracking error exceeds the reference interface motion's peak (plus
:data:`DIVERGENCE_MARGIN`, for records that start at rest), or that turns
non-finite, is declared unstable at that step and stopped (command and fed-back force zero
from then on), so the others run on.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from rths_actuator_sim.actuator import ActuatorBank
from rths_actuator_sim.factory import actuator_configs, with_perturbation_seed
from rths_msgs_py.limits import LIMIT_KINDS, ActuatorLimits, CommandLimiter
from rths_compensator.registry import make_compensator
from rths_msgs_py.signals import InterfaceMotion, Measurement
from rths_numerical.factory import substructure_from_parameters

from rths_bringup.config import RunConfig, node_parameters
from rths_bringup.evaluation import reference_responses
from rths_bringup.metrics import benchmark_criteria


@dataclass
class RunResult:
    """One row of a batch: its criteria, limit counts and, if it went unstable, where."""

    algorithm: str
    perturbation_seed: int | None
    criteria: dict[str, dict[str, float | None]]   # per actuator, J1..J9
    limits: dict[str, int]
    unstable_step: int | None = None
    unstable_reason: str = ''
    desired: np.ndarray | None = field(default=None, repr=False)   # (steps, actuators)
    measured: np.ndarray | None = field(default=None, repr=False)
    true_position: np.ndarray | None = field(default=None, repr=False)
    command: np.ndarray | None = field(default=None, repr=False)
    structure: np.ndarray | None = field(default=None, repr=False)  # (steps, DOFs)

    @property
    def stable(self) -> bool:
        return self.unstable_step is None


def replicate_parameters(params: Mapping[str, object], names: Sequence[str],
                         channels: Sequence[str]) -> dict[str, object]:
    """Compensator parameters for ``channels`` (channel i takes actuator ``names[i % m]``'s):
    every key with an actuator name as a segment is copied under each channel's name."""
    out: dict[str, object] = {}
    for key, value in params.items():
        parts = key.split('.')
        hits = [i for i, part in enumerate(parts) if part in names]
        if not hits:
            out[key] = value
            continue
        for c, channel in enumerate(channels):
            if parts[hits[0]] == names[c % len(names)]:
                out['.'.join(parts[:hits[0]] + [channel] + parts[hits[0] + 1:])] = value
    return out


#: m added to the reference interface peak: an error beyond both marks a run unstable
DIVERGENCE_MARGIN = 1.0e-3
#: steps between divergence checks (each checks every step since the last one); a row is
#: stopped at most this many steps after it diverged
CHECK_EVERY = 16


def run_batch(cfg: RunConfig, compensators: Mapping[str, Mapping[str, object]],
              perturbation_seeds: Sequence[int | None], keep_signals: bool = False,
              progress: bool = True, label: str = '') -> list[RunResult]:
    """Run ``cfg`` with every compensator on every plant (perturbation seed, None: nominal).
    ``compensators`` maps a name to flat parameters holding 'algorithm' and that algorithm's
    parameters. Returns one :class:`RunResult` per (compensator, plant), in that order."""
    params = node_parameters(cfg)
    dt, names = cfg['dt'], list(cfg['actuators'])
    m, n_plants, n_comp = len(names), len(perturbation_seeds), len(compensators)
    rows = n_comp * n_plants
    ns = substructure_from_parameters(params['numerical_substructure'], dt, batch=rows,
                                      store_velocity=False)
    configs = []
    for _ in compensators:
        for seed in perturbation_seeds:
            configs += actuator_configs(with_perturbation_seed(params['actuator'], seed), m)
    bank = ActuatorBank(configs, dt)
    # the compensator node's safety stage, per row (offline.run_offline's, in batch)
    safety = CommandLimiter(ActuatorLimits.from_parameters(params['compensator']), dt, rows * m)
    measured_force = np.zeros(rows * m)
    channels = [f'run{p}_{j}' for p in range(n_plants) for j in range(m)]
    comps = [make_compensator(str(spec['algorithm']),
                              replicate_parameters(spec, names, channels), channels, dt)
             for spec in compensators.values()]
    # the reference of each plant (its actual specimen) gives the divergence bound
    references = reference_responses(cfg, perturbation_seeds)
    bound = np.array([references[p].interface_peak for _ in compensators
                      for p in range(n_plants)]) + DIVERGENCE_MARGIN  # (rows, actuators)
    n = ns.n_steps + 1
    xd = np.empty((n, rows, m))
    xm = np.empty((n, rows, m))
    xt = np.empty((n, rows, m))  # the plant's true displacement: J2true, J3true
    cmd = np.empty((n, rows, m)) if keep_signals else None
    stopped = np.zeros(rows, dtype=bool)
    unstable_step = np.full(rows, -1)
    reasons = [''] * rows
    motion = ns.start()
    every, t0 = max(1, n // 10), time.monotonic()
    with np.errstate(all='ignore'):
        for k in range(n):
            u = np.empty((rows, m))
            for a, comp in enumerate(comps):
                sl = slice(a * n_plants, (a + 1) * n_plants)
                u[sl] = comp.step(InterfaceMotion(
                    k, motion.position[sl].ravel(), motion.velocity[sl].ravel(),
                    motion.acceleration[sl].ravel())).reshape(n_plants, m)
            u, acted = safety.apply(k, u.ravel(), measured_force)
            u = u.reshape(rows, m)
            if np.count_nonzero(acted):
                changed = acted.reshape(rows, m, -1).any(axis=2)
                for a, comp in enumerate(comps):
                    mine = changed[a * n_plants:(a + 1) * n_plants]
                    if mine.any():
                        comp.limited(mine.ravel())
            u[stopped] = 0.0
            result = bank.step(k, u.ravel())
            measured_force = result.force
            meas, force = result.displacement.reshape(rows, m), result.force.reshape(rows, m)
            for a, comp in enumerate(comps):
                if comp.uses_measurement:
                    sl = slice(a * n_plants, (a + 1) * n_plants)
                    comp.observe(Measurement(k, meas[sl].ravel(), force[sl].ravel()))
            xd[k], xm[k], xt[k] = motion.position, meas, result.true_displacement.reshape(rows, m)
            if cmd is not None:
                cmd[k] = u
            if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
                window = slice(k + 1 - ((k % CHECK_EVERY) + 1), k + 1)
                error = np.abs(xm[window] - xd[window])           # (steps, rows, actuators)
                bad = ~np.isfinite(error).all(axis=2)
                far = (error > bound).any(axis=2)
                hit = (bad | far) & ~stopped
                for row in np.flatnonzero(hit.any(axis=0)):
                    first = int(np.argmax(hit[:, row]))
                    unstable_step[row] = window.start + first
                    reasons[row] = 'non-finite response' if bad[first, row] else \
                        'tracking error beyond the reference interface peak'
                    stopped[row] = True
            if progress and k % every == 0 and k:
                rate = k / (time.monotonic() - t0)
                print(f'  {label} step {k}/{n - 1} ({100 * k // (n - 1)} %), {rate:.0f} steps/s '
                      f'x {rows} runs, {int(stopped.sum())} stopped', file=sys.stderr,
                      flush=True)
            if k < n - 1:
                force[stopped] = 0.0
                motion = ns.advance(force)
    floors = ns.displacement  # (n, rows, DOFs)
    dof_names = list(ns.structure.dof_names)
    # per channel (row * m + actuator): what either stage clipped (with equal limits the
    # safety stage clips and the plant's own finds nothing, but on a stopped row)
    counts = {kind: np.maximum(bank.limiter.events.counts[kind], safety.events.counts[kind])
              for kind in LIMIT_KINDS}
    results = []
    for a, name in enumerate(compensators):
        for p, seed in enumerate(perturbation_seeds):
            row = a * n_plants + p
            ref = references[p]
            floor_map = {d: floors[:, row, i] for i, d in enumerate(dof_names)}
            ref_map = {d: ref.floor(d) for d in dof_names if d in ref.dof_names}
            crit = {names[j]: benchmark_criteria(xd[:, row, j], xm[:, row, j], dt, floor_map,
                                                 ref_map, truth=xt[:, row, j])
                    for j in range(m)}
            limits = {f'{names[j]}.{kind}_limited_steps': int(counts[kind][row * m + j])
                      for j in range(m) for kind in LIMIT_KINDS}
            results.append(RunResult(
                name, seed, crit, limits,
                None if unstable_step[row] < 0 else int(unstable_step[row]), reasons[row],
                xd[:, row].copy() if keep_signals else None,
                xm[:, row].copy() if keep_signals else None,
                xt[:, row].copy() if keep_signals else None,
                cmd[:, row].copy() if keep_signals else None,
                floors[:, row].copy() if keep_signals else None))
    return results
