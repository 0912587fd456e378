"""Offline batch runs: one run configuration on many plants and with many compensators, all
stepped together as rows of the same vectorized algorithm objects.

A batch is a set of single runs (:class:`BatchRun`) that differ from ``cfg`` only in the
compensator (algorithm and its parameters: the runs of one algorithm may each have their
own, e.g. from another identification) and the plant's perturbation seed; each row equals
:func:`rths_bringup.offline.run_offline` of that single run (and so the ROS lock-step run) to
rounding, because every object computes each row with the row's own state. What a batch
adds is speed (one numpy operation per step for all rows) and instability handling: a row
that diverged (:mod:`rths_numerical.divergence`, the rule a live run's NS applies too) is
declared unstable at that step and stopped (command and fed-back force zero from then on),
so the others run on.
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
from rths_numerical.divergence import BEYOND_BOUND, NON_FINITE, UNSTABLE_REASONS, \
    divergence_bound
from rths_numerical.factory import substructure_from_parameters

from rths_bringup.batch_loop import BatchLoop, Divergence
from rths_bringup.config import RunConfig, node_parameters
from rths_bringup.evaluation import reference_responses
from rths_bringup.metrics import benchmark_criteria


@dataclass(frozen=True)
class BatchRun:
    """One run of a batch: a compensator (``label``, and flat parameters holding 'algorithm'
    and that algorithm's parameters) on a plant (perturbation seed; None: nominal). The runs
    of one algorithm, ``group`` and settings no actuator holds (:func:`shared_settings`)
    share one compensator object; other groups or settings of the same algorithm have their
    own."""

    label: str
    parameters: Mapping[str, object]
    perturbation_seed: int | None = None
    group: str = ''

    @property
    def algorithm(self) -> str:
        return str(self.parameters['algorithm'])


def batch_grid(compensators: Mapping[str, Mapping[str, object]],
               perturbation_seeds: Sequence[int | None]) -> list[BatchRun]:
    """Every compensator (name -> flat parameters with 'algorithm') on every plant, in that
    order: compensator-major."""
    return [BatchRun(name, params, seed) for name, params in compensators.items()
            for seed in perturbation_seeds]


@dataclass
class RunResult:
    """One row of a batch: its criteria, limit counts and, if it went unstable, where."""

    algorithm: str                 # the run's label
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
    #: the compensator's end-of-run diagnostics, keyed by actuator name as a single run's
    #: (``<actuator>.adaptive_frozen``: why an adaptive correction froze, ...)
    compensator: dict[str, object] = field(default_factory=dict)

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


def shared_settings(run: BatchRun, names: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """The parameters of ``run`` that no actuator holds (an adaptive window, the feedback's
    weights), as a key: runs whose keys differ cannot share one compensator object."""
    return tuple(sorted((key, repr(value)) for key, value in run.parameters.items()
                        if not any(part in names for part in key.split('.'))))


def merged_parameters(runs: Sequence[BatchRun], names: Sequence[str],
                      channels: Sequence[Sequence[str]]) -> dict[str, object]:
    """One compensator's parameters for the channels of several runs (``channels[i]``: run
    i's, one per actuator): each run's per-actuator values under its own channels; the
    values of no actuator (an adaptive window, say) must be the runs' common ones."""
    out: dict[str, object] = {}
    shared: dict[str, tuple[object, str]] = {}
    for run, mine in zip(runs, channels):
        for key, value in replicate_parameters(run.parameters, names, mine).items():
            if any(part in mine for part in key.split('.')):
                out[key] = value
            elif key in shared and shared[key][0] != value:
                raise ValueError(f'batch: runs {shared[key][1]!r} and {run.label!r} of '
                                 f'{run.algorithm} differ in {key} ({shared[key][0]!r} vs '
                                 f'{value!r}), which is not per actuator: run them in '
                                 'separate batches')
            else:
                shared[key] = (value, run.label)
                out[key] = value
    return out


#: steps between divergence checks (each checks every step since the last one); a row is
#: stopped at most this many steps after it diverged
CHECK_EVERY = 16


def rows_first(signals: np.ndarray, block: int = 512) -> np.ndarray:
    """(steps, *shape) -> (*shape, steps), C-contiguous, copied a block of steps at a time
    (each block's source read once, not once per column)."""
    out = np.empty(signals.shape[1:] + signals.shape[:1])
    order = tuple(range(1, signals.ndim)) + (0,)
    for start in range(0, len(signals), block):
        out[..., start:start + block] = signals[start:start + block].transpose(order)
    return out


def _step_objects(n: int, ns, motion: InterfaceMotion, comps: Sequence, channels: Sequence[slice],
                  safety: CommandLimiter, bank: ActuatorBank, xd: np.ndarray, xm: np.ndarray,
                  xt: np.ndarray, cmd: np.ndarray | None, stopped_channels: np.ndarray,
                  check, report, every: int) -> None:
    """run_batch's steps, each object stepped from Python (where :class:`BatchLoop` does
    not apply); ``check(k)`` after each check's stretch may stop rows (``stopped_channels``
    is updated in place)."""
    observers = [(comp, ch) for comp, ch in zip(comps, channels) if comp.uses_measurement]
    m_force = np.zeros(xd.shape[0])
    u = np.empty(xd.shape[0])
    for k in range(n):
        halted = bool(stopped_channels.any())
        x, v, a = (motion.position.reshape(-1), motion.velocity.reshape(-1),
                   motion.acceleration.reshape(-1))
        for comp, ch in zip(comps, channels):
            u[ch] = comp.step(InterfaceMotion(k, x[ch], v[ch], a[ch]))
        if halted:
            # a stopped row commands rest: its compensator's command, clipped against
            # the zero it holds, made every limit act on every step (and cost as much)
            u[stopped_channels] = 0.0
        applied, acted = safety.apply(k, u, m_force)
        if np.count_nonzero(acted):
            changed = acted.any(axis=1)
            for comp, ch in zip(comps, channels):
                mine = changed[ch]
                if mine.any():
                    comp.limited(mine)
        if halted:
            applied[stopped_channels] = 0.0
            safety.state.last[stopped_channels] = 0.0
        result = bank.step(k, applied)
        m_force = result.force
        for comp, ch in observers:
            comp.observe(Measurement(k, result.displacement[ch], result.force[ch]))
        xd[:, k], xm[:, k], xt[:, k] = x, result.displacement, result.true_displacement
        if cmd is not None:
            cmd[:, k] = applied
        if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
            check(k)
            halted = bool(stopped_channels.any())
        if report is not None and k % every == 0 and k:
            report(k)
        if k < n - 1:
            if halted:  # in place: the safety stage and the plant's limiter see it too
                result.force[stopped_channels] = 0.0
            motion = ns.advance(result.force.reshape(motion.position.shape))


def run_batch(cfg: RunConfig, runs: Sequence[BatchRun], keep_signals: bool = False,
              progress: bool = True, label: str = '',
              references: Mapping[int | None, object] | None = None) -> list[RunResult]:
    """Run ``cfg`` with each of ``runs`` (its compensator on its plant), all at once; an
    OpenSees structure's runs one after the other (openseespy holds one model per process:
    each run builds its own), each plant's reference simulated once. Returns one
    :class:`RunResult` per run, in the order given. ``references``: per perturbation seed,
    the reference responses already simulated."""
    seeds = list(dict.fromkeys(run.perturbation_seed for run in runs))
    references = dict(references or {})
    missing = [seed for seed in seeds if seed not in references]
    references.update(zip(missing, reference_responses(cfg, missing) if missing else []))
    if cfg['numerical.engine'] == 'opensees' and len(runs) > 1:
        return [result for i, run in enumerate(runs)
                for result in run_batch(cfg, [run], keep_signals, progress,
                                        f'{label} run {i + 1}/{len(runs)}', references)]
    params = node_parameters(cfg)
    dt, names = cfg['dt'], list(cfg['actuators'])
    m = len(names)
    # rows: the runs grouped by algorithm (and group) and by the settings they do not hold
    # per actuator (each identification's own sensor noise in feedback.*, say), one
    # compensator object per group
    groups: dict[tuple[str, str, tuple], list[int]] = {}
    for i, run in enumerate(runs):
        groups.setdefault((run.algorithm, run.group, shared_settings(run, names)),
                          []).append(i)
    order = [i for members in groups.values() for i in members]   # row -> run
    rows = len(order)
    ns = substructure_from_parameters(params['numerical_substructure'], dt, batch=rows,
                                      store_velocity=False)
    configs = []
    for i in order:
        configs += actuator_configs(
            with_perturbation_seed(params['actuator'], runs[i].perturbation_seed), m)
    bank = ActuatorBank(configs, dt)
    # the compensator node's safety stage, per row (offline.run_offline's, in batch)
    safety = CommandLimiter(ActuatorLimits.from_parameters(params['compensator']), dt, rows * m)
    comps, slices, start = [], [], 0
    for (algorithm, _, _), members in groups.items():
        channels = [[f'run{start + r}_{j}' for j in range(m)] for r in range(len(members))]
        comps.append(make_compensator(
            algorithm, merged_parameters([runs[i] for i in members], names, channels),
            [c for mine in channels for c in mine], dt))
        slices.append(slice(start, start + len(members)))
        start += len(members)
    # the reference of each plant (its actual specimen) gives the divergence bound
    bound = divergence_bound([references[runs[i].perturbation_seed].interface_peak
                              for i in order])  # (rows, actuators)
    n = ns.n_steps + 1
    # signals (rows * actuators, steps): each group's channels are one slice of them, each
    # channel's steps contiguous (the criteria's dot products over a column strided by the
    # batch's width were most of their time)
    xd = np.empty((rows * m, n))
    xm = np.empty((rows * m, n))
    xt = np.empty((rows * m, n))  # the plant's true displacement: J2true, J3true
    cmd = np.empty((rows * m, n)) if keep_signals else None
    channels = [slice(sl.start * m, sl.stop * m) for sl in slices]
    stopped = np.zeros(rows, dtype=bool)
    stopped_channels = np.zeros(rows * m, dtype=bool)
    unstable_step = np.full(rows, -1, dtype=np.int64)
    reasons = [''] * rows

    def check(k: int) -> None:
        """The divergence check of the steps since the last one, after step ``k``."""
        window = slice(k + 1 - ((k % CHECK_EVERY) + 1), k + 1)
        error = np.abs(xm[:, window] - xd[:, window]).reshape(rows, m, -1)
        bad = ~np.isfinite(error).all(axis=1)   # (rows, steps)
        far = (error > bound[:, :, None]).any(axis=1)
        hit = (bad | far) & ~stopped[:, None]
        for row in np.flatnonzero(hit.any(axis=1)):
            first = int(np.argmax(hit[row]))
            unstable_step[row] = window.start + first
            reasons[row] = UNSTABLE_REASONS[NON_FINITE if bad[row, first] else BEYOND_BOUND]
            stopped[row] = True
            stopped_channels[row * m:(row + 1) * m] = True

    motion = ns.start()
    every, t0 = max(1, n // 10), time.monotonic()

    def report(k: int) -> None:
        rate = k / (time.monotonic() - t0)
        print(f'  {label} step {k}/{n - 1} ({100 * k // (n - 1)} %), {rate:.0f} steps/s '
              f'x {rows} runs, {int(stopped.sum())} stopped', file=sys.stderr, flush=True)

    loop = BatchLoop.build(ns, comps, channels, safety, bank, motion,
                           (xd, xm, xt, cmd if cmd is not None else np.empty((rows * m, 1))),
                           cmd is not None, Divergence(bound, stopped, stopped_channels,
                                                       unstable_step, CHECK_EVERY))
    with np.errstate(all='ignore'):
        if loop is not None:  # compiled: a tenth of the steps per call, checks included
            for first in range(0, n, every):
                loop.run(first, min(n, first + every))
                if progress and first + every < n:
                    report(first + every)
            loop.finish()
            reasons = [UNSTABLE_REASONS.get(int(code), '') for code in loop.reason]
        else:
            _step_objects(n, ns, motion, comps, channels, safety, bank, xd, xm, xt, cmd,
                          stopped_channels, check, report if progress else None, every)
    xd, xm, xt = (s.reshape(rows, m, n) for s in (xd, xm, xt))
    cmd = cmd.reshape(rows, m, n) if cmd is not None else None
    displacement = ns.displacement   # (steps, rows, DOFs); an OpenSees one's (steps, DOFs)
    if displacement.ndim == 2:
        displacement = displacement[:, None, :]
    floors = loop.floors if loop is not None else rows_first(displacement)  # (rows, DOFs, n)
    dof_names = list(ns.structure.dof_names)
    # per channel (row * m + actuator): what either stage clipped (with equal limits the
    # safety stage clips and the plant's own finds nothing, but on a stopped row)
    counts = {kind: np.maximum(bank.limiter.events.counts[kind], safety.events.counts[kind])
              for kind in LIMIT_KINDS}
    # each group's diagnostics name its channels run<row>_<j>: back to the actuators' names
    ends = {}
    for comp, sl in zip(comps, slices):
        ends.update(comp.diagnostics([f'run{r}_{j}' for r in range(sl.start, sl.stop)
                                      for j in range(m)]))
    per_row: list[dict[str, object]] = [{} for _ in range(rows)]
    for key, value in ends.items():
        channel, _, what = key.partition('.')
        row, j = (int(v) for v in channel[len('run'):].split('_'))
        per_row[row][f'{names[j]}.{what}'] = value
    results: list[RunResult | None] = [None] * len(runs)
    for row, i in enumerate(order):
        run = runs[i]
        ref = references[run.perturbation_seed]
        floor_map = {d: floors[row, j] for j, d in enumerate(dof_names)}
        ref_map = {d: ref.floor(d) for d in dof_names if d in ref.dof_names}
        crit = {names[j]: benchmark_criteria(xd[row, j], xm[row, j], dt, floor_map, ref_map,
                                             truth=xt[row, j])
                for j in range(m)}
        limits = {f'{names[j]}.{kind}_limited_steps': int(counts[kind][row * m + j])
                  for j in range(m) for kind in LIMIT_KINDS}
        results[i] = RunResult(
            run.label, run.perturbation_seed, crit, limits,
            None if unstable_step[row] < 0 else int(unstable_step[row]), reasons[row],
            xd[row].T.copy() if keep_signals else None,
            xm[row].T.copy() if keep_signals else None,
            xt[row].T.copy() if keep_signals else None,
            cmd[row].T.copy() if keep_signals else None,
            floors[row].T.copy() if keep_signals else None, per_row[row])
    return results


def compile_batch_loop() -> bool:
    """Compile the batch loop's kernels now (numba caches them beside their modules; the
    caches of other versions are removed), on a few steps of every compensator on two
    plants: setup calls this, so that the first sweep after it does not spend half a minute
    per process compiling. False where the compiled loop is not used (kernels off)."""
    from rths_bringup import batch_loop
    from rths_bringup.config import builtin_config_path, validate
    from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
    from rths_bringup.compare import ALGORITHMS   # a comparison's composition
    from rths_msgs_py.compiled import remove_other_caches
    from rths_msgs_py.yaml_files import load_yaml

    remove_other_caches()
    values = load_yaml(builtin_config_path('benchmark_el_centro').read_text())
    values.update({'name': 'compile', 'duration': 0.01})
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    params['second_stage.actuator_1.sos'] = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    run_batch(validate(values, 'compile'), batch_grid(
        {a: {**params, 'algorithm': a} for a in ALGORITHMS}, [None, 1]), progress=False)
    return batch_loop.BatchLoop.enabled and bool(batch_loop.batch_steps.signatures)
