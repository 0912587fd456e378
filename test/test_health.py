"""A run's warnings: real-time deadlines missed and commands the safety limits clipped are
stated next to the metrics (console, metrics.json, the time-history figure)."""
import json

import pytest
from conftest import short_config
from rths_bringup.health import MAX_MISSED_FRACTION, run_warnings
from rths_bringup.offline import run_offline
from rths_bringup.report import write_report

GROUND = {'source': 'blwn', 'rms': 0.2, 'f_max': 20.0}


def late_status(node, ticks, misses):
    return {'name': f'/rths/{node}', 'level': 0, 'message': 'running',
            'values': {'ticks': str(ticks), 'deadline_misses': str(misses),
                       'mean_lateness_s': '0.012500', 'max_lateness_s': '0.040000'}}


def test_a_clean_run_has_no_warnings(tmp_path):
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    assert run_warnings(rec) == []
    metrics = write_report(rec, tmp_path, 'clean')
    assert json.loads((tmp_path / 'metrics.json').read_text())['warnings'] == [] == \
        metrics['warnings']


def test_clipped_commands_are_named_with_their_count_and_first_step(tmp_path):
    rec = run_offline(short_config(ground_motion=GROUND, limits__stroke=2e-5),
                      progress=False)
    limits = next(d['values'] for d in rec.diagnostics if d['name'].endswith('actuator'))
    steps, first = int(limits['actuator_1.stroke_limited_steps']), \
        int(limits['actuator_1.stroke_first_step'])
    assert steps > 0
    warnings = run_warnings(rec)
    assert warnings == [f'actuator_1: the stroke limit clipped the command on {steps} steps, '
                        f'the first at step {first} ({first * rec.dt:.3f} s); from there the '
                        'specimen did not get the motion the NS asked for']
    small = tmp_path / 'clean'
    write_report(run_offline(short_config(ground_motion=GROUND), progress=False), small, 'c')
    metrics = write_report(rec, tmp_path / 'clipped', 'clipped')
    assert metrics['warnings'] == warnings
    # the figure carries the sentences below its plots: it is taller than a clean run's
    from matplotlib.image import imread
    assert imread(tmp_path / 'clipped' / 'time_history.png').shape[0] > \
        imread(small / 'time_history.png').shape[0]


def test_a_real_time_loop_that_fell_behind_is_named_once_with_each_late_node():
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    on_time = int(MAX_MISSED_FRACTION * 1000)  # at the threshold: still on time
    rec.diagnostics += [late_status('numerical_substructure', 1000, 400),
                        late_status('compensator', 1000, on_time),
                        late_status('actuator', 1000, 999)]
    assert run_warnings(rec) == [
        'not real time: numerical_substructure missed 400 of 1000 deadlines (mean lateness '
        '12.5 ms, max 40.0 ms), actuator missed 999 of 1000 deadlines (mean lateness 12.5 ms, '
        'max 40.0 ms); the loop ran behind the wall clock, which adds delay a lab test would '
        'not have']
    rec.diagnostics[-3:] = [late_status('numerical_substructure', 1000, on_time)]
    assert run_warnings(rec) == []


@pytest.mark.parametrize('count', [0, 1])
def test_each_limit_kind_is_reported(count):
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    values = {'actuator_1.velocity_limited_steps': str(count),
              'actuator_1.velocity_first_step': '7', 'actuator_1.force_limited_steps': '0'}
    rec.diagnostics.append({'name': '/rths/actuator', 'level': 1, 'message': 'limits acted',
                            'values': values})
    assert len(run_warnings(rec)) == count
