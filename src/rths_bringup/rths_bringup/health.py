"""What a run's own diagnostics say about whether its result can be trusted: real-time
deadlines missed, and commands the actuator's safety limits clipped.

Both change what was tested without stopping the run (a real-time loop that falls behind
adds delay; a clipped command is not the NS's), so the report and the console state them
next to the metrics instead of leaving them in the recording.
"""
from __future__ import annotations

from rths_actuator_sim.limits import LIMIT_KINDS
from rths_msgs_py.bag import Recording

#: A real-time node that misses more than this fraction of its deadlines did not hold dt.
MAX_MISSED_FRACTION = 0.01


def _last_status(rec: Recording) -> dict[str, dict[str, str]]:
    """Each node's last diagnostics values, by node name (``/rths/actuator`` -> ``actuator``)."""
    last: dict[str, dict[str, str]] = {}
    for status in rec.diagnostics:
        last[status['name'].rsplit('/', 1)[-1]] = status['values']
    return last


def run_warnings(rec: Recording) -> list[str]:
    """Sentences a person must read before the metrics: one if a real-time node missed more
    than :data:`MAX_MISSED_FRACTION` of its deadlines (a tick later than its scheduled time
    by more than dt), one for each safety limit that clipped a command."""
    late, clipped = [], []
    status = _last_status(rec)
    for node in sorted(status, key=lambda n: n != 'numerical_substructure'):  # the NS first
        values = status[node]
        ticks, misses = int(values.get('ticks', 0)), int(values.get('deadline_misses', 0))
        if misses > MAX_MISSED_FRACTION * ticks:
            late.append(f'{node} missed {misses} of {ticks} deadlines (mean lateness '
                        f'{1e3 * float(values["mean_lateness_s"]):.1f} ms, max '
                        f'{1e3 * float(values["max_lateness_s"]):.1f} ms)')
        for name in rec.names:
            for kind in LIMIT_KINDS:
                steps = int(values.get(f'{name}.{kind}_limited_steps', 0))
                if steps:
                    first = int(values[f'{name}.{kind}_first_step'])
                    clipped.append(
                        f'{name}: the {kind} limit clipped the command on {steps} steps, the '
                        f'first at step {first} ({first * rec.dt:.3f} s); from there the '
                        'specimen did not get the motion the NS asked for')
    if late:
        late = ['not real time: ' + ', '.join(late) + '; the loop ran behind the wall clock, '
                'which adds delay a lab test would not have']
    return late + clipped
