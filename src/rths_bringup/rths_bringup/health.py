"""What a run's own diagnostics say about whether its result can be trusted: real-time
deadlines missed, commands the actuator's safety limits clipped, an adaptive compensator
that froze, steps the recording lacks.

Both change what was tested without stopping the run (a real-time loop that falls behind
adds delay; a clipped command is not the NS's), so the report and the console state them
next to the metrics instead of leaving them in the recording.
"""
from __future__ import annotations

import numpy as np
from rths_msgs_py.limits import LIMIT_KINDS
from rths_msgs_py.loop_schedule import MachineLoad
from rths_msgs_py.bag import CUSTOM_RUN_CONFIG, Recording, step_ranges
from rths_msgs_py.yaml_files import load_yaml

from rths_bringup.config import SCHEMA

#: A real-time node that misses more than this fraction of its periods did not hold dt.
MAX_MISSED_FRACTION = 0.01
#: the loop's hops, in order: (node, the topic it answers, the topic it publishes)
HOPS = (('compensator', 'desired', 'command'), ('actuator', 'command', 'measurement'))


def hop_delays(rec: Recording) -> dict[str, float]:
    """s: per loop node, the mean time from its input's arrival at the recorder to its
    answer's, over the steps that hold both (what names the node that answered late)."""
    out = {}
    for node, before, after in HOPS:
        if before in rec.received and after in rec.received:
            delay = rec.received[after] - rec.received[before]
            if np.isfinite(delay).any():
                out[node] = float(np.nanmean(delay))
    return out


def lag_warning(rec: Recording, values: dict[str, str]) -> str | None:
    """The sentence for a real-time NS whose measurements lagged (p99 beyond the run's
    ``watchdog.max_lag_steps``), naming the node and topic that answered late."""
    if 'p99_measurement_lag_steps' not in values:
        return None
    # the raw configuration: a recording's files (structure, parameters) need not be here
    config = load_yaml(rec.metadata.get(CUSTOM_RUN_CONFIG, '') or '{}') or {}
    limit = int((config.get('watchdog') or {}).get('max_lag_steps',
                                                   SCHEMA['watchdog']['max_lag_steps'][1]))
    p99 = int(values['p99_measurement_lag_steps'])
    if p99 <= limit:
        return None
    delays = hop_delays(rec)
    late = ''
    if delays:
        node = max(delays, key=delays.get)
        topic = dict((n, a) for n, _, a in HOPS)[node]
        others = ', '.join(f'the {n}\'s {1e3 * d:.2f} ms' for n, d in delays.items()
                           if n != node)
        late = (f'; the late node is the {node}: its {topic} reached the recorder '
                f'{1e3 * delays[node]:.2f} ms ({delays[node] / rec.dt:.1f} steps) after its '
                f'input on average' + (f', against {others}' if others else ''))
    return (f'measurements late: the NS\'s were {values["mean_measurement_lag_steps"]} steps '
            f'older than in lock step on average, {p99} at the 99th percentile and '
            f'{values.get("max_measurement_lag_steps", "?")} at most (watchdog.max_lag_steps '
            f'{limit}){late}; a loop that answers late adds delay a lab test would not have')


def miss_causes(values: dict[str, str]) -> str:
    """What a real-time NS's diagnostics (``MachineLoad``) say of the causes of its missed
    periods, as a clause ('' if they name none): seconds in which the hypervisor took the
    machine's CPUs (steal), seconds in which its CPUs were saturated."""
    misses = int(values.get('deadline_misses', 0))
    stolen = int(values.get('misses_with_steal', 0))
    saturated = int(values.get('misses_when_saturated', 0))
    if not misses or not (stolen or saturated):
        return ''
    parts = []
    if stolen:
        parts.append(f'{stolen} in seconds when the hypervisor gave this machine\'s CPUs to '
                     f'other guests (steal: {float(values["steal_s"]):.2f} s in all, up to '
                     f'{100 * float(values["max_steal_share"]):.0f} % of the machine in one '
                     'second; a cause outside the test, which no scheduling in it helps)')
    if saturated:
        parts.append(f'{saturated} in seconds when the machine\'s CPUs were '
                     f'{100 * MachineLoad.SATURATED:.0f} % busy or more (up to '
                     f'{100 * float(values["max_busy_share"]):.0f} %; the kernel throttles '
                     f'real-time threads beyond {values.get("rt_budget", "?")} of a CPU)')
    return f'{" and ".join(parts)}, of the {misses} missed'


def real_time(rec: Recording) -> dict[str, dict[str, str]]:
    """Each real-time node's last timing statistics (``RealtimeStats``), by node name, the
    NS first; empty for a lock-step or offline run."""
    last: dict[str, dict[str, str]] = {}
    for status in rec.diagnostics:
        if 'deadline_misses' in status['values']:
            last[status['name'].rsplit('/', 1)[-1]] = status['values']
    return dict(sorted(last.items(), key=lambda item: item[0] != 'numerical_substructure'))


def frozen_reasons(values: dict[str, object]) -> dict[str, str]:
    """Per actuator, why its adaptive correction froze, from a compensator's diagnostics
    values (``<actuator>.adaptive_frozen``)."""
    suffix = '.adaptive_frozen'
    return {key[:-len(suffix)]: str(value) for key, value in values.items()
            if key.endswith(suffix)}


def run_warnings(rec: Recording) -> list[str]:
    """Sentences a person must read before the metrics: why the NS stopped a run it did not
    finish (diverged, stalled, refused), one if a real-time node missed more than
    :data:`MAX_MISSED_FRACTION` of its periods, one for each safety limit that clipped a
    command, ..."""
    late = []
    for node, values in real_time(rec).items():
        misses = int(values['deadline_misses'])
        periods = int(values['ticks']) + misses
        if misses > MAX_MISSED_FRACTION * periods:
            causes = miss_causes(values)
            late.append(f'{node} missed {misses} of {periods} periods '
                        f'({100 * misses / periods:.1f} %) and ended '
                        f'{1e3 * float(values["max_lateness_s"]):.0f} ms behind the wall clock'
                        + (f' ({causes})' if causes else ''))
    warnings = [f'the run was stopped: {end["message"]}' for end in rec.diagnostics
                if end['name'].endswith('numerical_substructure')
                and end['values'].get('state') == 'failed'][-1:]
    warnings += ['not real time: ' + ', '.join(late) + '; a slower loop adds delay a lab test '
                 'would not have'] if late else []
    ns = real_time(rec).get('numerical_substructure')
    lagged = lag_warning(rec, ns) if ns else None
    warnings += [lagged] if lagged else []
    limits = rec.limit_counts()
    for name in rec.names:
        for kind in LIMIT_KINDS:
            steps = int(limits.get(f'{name}.{kind}_limited_steps', 0))
            if steps:
                first = int(limits[f'{name}.{kind}_first_step'])
                warnings.append(
                    f'{name}: the {kind} limit clipped the command on {steps} steps, the '
                    f'first at step {first} ({first * rec.dt:.3f} s); from there the '
                    'specimen did not get the motion the NS asked for')
    frozen: dict[str, str] = {}
    for status in rec.diagnostics:  # an adaptive compensator that stopped adapting
        frozen.update(frozen_reasons(status['values']))
    warnings += [f'{name}: the adaptive correction froze ({reason}); from there it returned '
                 'to the fixed stages alone' for name, reason in frozen.items()]
    warnings += [f'partial evaluation: {gap}; the scores cover only what was read'
                 for gap in rec.gaps]
    incomplete = ~rec.complete_rows()
    if incomplete.any():
        ranges = step_ranges(rec.steps[incomplete])
        shown = ', '.join(f'{a}-{b}' if b > a else f'{a}' for a, b in ranges[:3])
        # which topic, so the late node is found: the NS's, the compensator's or the actuator's
        topics = ', '.join(f'{int(lost.sum())} without a {topic}' for topic, lost in (
            ('desired motion', np.isnan(rec.desired_position).any(axis=1)),
            ('command', np.isnan(rec.command).any(axis=1)),
            ('measurement', np.isnan(rec.measured_position).any(axis=1))) if lost.any())
        warnings.append(f'{int(incomplete.sum())} of {len(rec.steps)} steps lack a desired '
                        f'motion, a command or a measurement ({topics}; steps {shown}'
                        f'{", ..." if len(ranges) > 3 else ""}): the scores leave them out')
    return warnings


