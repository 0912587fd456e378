"""A run's warnings: real-time deadlines missed and commands the safety limits clipped are
stated next to the metrics (console, metrics.json, the time-history figure)."""
import json

import pytest
from conftest import short_config
from rths_bringup.health import MAX_MISSED_FRACTION, real_time, run_warnings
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
    rec = run_offline(short_config(ground_motion=GROUND, limits__stroke=2e-4),
                      progress=False)
    # the compensator's safety stage clips; the simulated plant's own limits find nothing
    limits = next(d['values'] for d in rec.diagnostics if d['name'].endswith('compensator'))
    steps, first = int(limits['actuator_1.stroke_limited_steps']), \
        int(limits['actuator_1.stroke_first_step'])
    assert steps > 0 and abs(rec.command).max() <= 2e-4
    plant = next(d['values'] for d in rec.diagnostics if d['name'].endswith('actuator'))
    assert plant['actuator_1.stroke_limited_steps'] == '0'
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
    rec.diagnostics += [late_status('actuator', 500, 500),
                        late_status('compensator', 1000 - on_time, on_time),
                        late_status('numerical_substructure', 600, 400)]
    assert list(real_time(rec)) == ['numerical_substructure', 'actuator', 'compensator']
    assert run_warnings(rec) == [
        'not real time: numerical_substructure missed 400 of 1000 periods (40.0 %) and ended '
        '40 ms behind the wall clock, actuator missed 500 of 1000 periods (50.0 %) and ended '
        '40 ms behind the wall clock; a slower loop adds delay a lab test would not have']
    rec.diagnostics[-3:] = [late_status('numerical_substructure', 1000 - on_time, on_time)]
    assert run_warnings(rec) == []


def test_the_machine_s_load_attributes_misses_to_steal_and_saturation(monkeypatch):
    """MachineLoad, second by second: misses in a second with the hypervisor's steal count
    as its, misses in a second with the CPUs saturated (steal left out) as the machine's,
    others as neither; the warning names both."""
    import rths_msgs_py.loop_schedule as schedule
    cpus = 2
    monkeypatch.setattr(schedule.os, 'cpu_count', lambda: cpus)
    # (monotonic s, machine busy s, steal s, process CPU s), cumulative
    samples = iter([(0.0, 0.0, 0.0, 0.0),
                    (1.0, 0.8, 0.0, 0.4),    # 40 % busy, no steal: 3 misses of neither
                    (2.0, 1.4, 0.9, 0.8),    # 45 % of the machine stolen: 50 misses
                    (3.0, 3.3, 0.9, 1.3),    # 95 % busy, no steal: 7 misses
                    (3.01, 3.35, 0.9, 1.32)])  # the end's few ms: no share counts
    monkeypatch.setattr(schedule.MachineLoad, '_read', staticmethod(lambda: next(samples)))
    load = schedule.MachineLoad()
    for misses in (3, 53, 60, 60):
        load.sample(misses)
    values = load.as_dict()
    assert values['misses_with_steal'] == '50' and values['misses_when_saturated'] == '7'
    assert values['steal_s'] == '0.90' and values['max_steal_share'] == '0.450'
    assert values['max_busy_share'] == '0.950' and values['max_process_cores'] == '0.50'
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    status = late_status('numerical_substructure', 940, 60)
    status['values'].update(values)
    rec.diagnostics.append(status)
    warning, = run_warnings(rec)
    assert ('(50 in seconds when the hypervisor gave this machine\'s CPUs to other guests '
            '(steal: 0.90 s in all, up to 45 % of the machine in one second') in warning
    assert '7 in seconds when the machine\'s CPUs were 90 % busy or more (up to 95 %' in warning
    assert warning.count('of the 60 missed') == 1


def test_real_time_statistics_count_the_periods_without_a_tick(monkeypatch):
    """The pacer skips the periods an overrun missed: each is a missed deadline and puts the
    loop's clock one more dt behind the wall clock; the NS's measurement lag is summarized
    (mean, 99th percentile, maximum, steps with any)."""
    import rths_msgs_py.loop_schedule as schedule
    now = [100.0]
    monkeypatch.setattr(schedule.time, 'monotonic', lambda: now[0])
    stats = schedule.RealtimeStats(0.001)
    for t in (0.0, 0.001, 0.002, 0.0051, 0.0061, 0.0069):  # 2 periods lost after 0.002
        now[0] = 100.0 + t
        stats.tick()
    for steps in (2, 3, 7):
        stats.lag(steps)
    values = stats.as_dict()
    assert values['ticks'] == 6 and values['deadline_misses'] == 2
    assert float(values['max_lateness_s']) == pytest.approx(0.0021, abs=1e-6)
    assert values['mean_measurement_lag_steps'] == '4.00'
    assert values['max_measurement_lag_steps'] == 7
    assert values['p99_measurement_lag_steps'] == 7 and values['steps_with_lag'] == 3
    for _ in range(997):
        stats.lag(0)
    values = stats.as_dict()
    assert values['p99_measurement_lag_steps'] == 0 and values['steps_with_lag'] == 3
    assert values['mean_measurement_lag_steps'] == '0.01'


@pytest.mark.parametrize('count', [0, 1])
def test_each_limit_kind_is_reported(count):
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    values = {'actuator_1.velocity_limited_steps': str(count),
              'actuator_1.velocity_first_step': '7', 'actuator_1.force_limited_steps': '0'}
    rec.diagnostics.append({'name': '/rths/actuator', 'level': 1, 'message': 'limits acted',
                            'values': values})
    assert len(run_warnings(rec)) == count


def test_over_dds_the_warnings_quote_the_final_counts(tmp_path, domain_id):
    """The actuator sends its last limit counts when the NS ends the run (its periodic report
    is once a second): a lock-step run over DDS warns exactly as its offline twin."""
    from rths_bringup.graph import run_graph
    from rths_msgs_py.bag import read_recording
    # 2 s: DDS has matched the actuator's diagnostics reader with the NS's writer by the end;
    # the stroke clips the peaks near its end (most steps clipped would stop the run)
    cfg = short_config(ground_motion=GROUND, limits__stroke=2.6e-2, duration=2.0)
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0
    offline = run_warnings(run_offline(cfg, progress=False))
    assert offline and run_warnings(read_recording(result.recording)) == offline


def test_steps_a_recording_lacks_are_a_warning():
    """Every step the NS took must hold its desired motion, command and measurement; a step
    that lacks one is counted and named (issue 11, part 1)."""
    from conftest import short_config
    import numpy as np
    from rths_bringup.health import run_warnings
    from rths_msgs_py.bag import step_ranges
    from rths_bringup.offline import run_offline
    rec = run_offline(short_config(duration=0.2), progress=False)
    assert not [w for w in run_warnings(rec) if 'lack' in w]
    rec.command[10:20] = np.nan
    rec.measured_position[50] = np.nan
    lacking, = [w for w in run_warnings(rec) if 'lack' in w]
    assert lacking.startswith(f'11 of {len(rec.steps)} steps lack') and 'steps 10-19, 50)' in lacking
    # which topic lacks them (issue 23, part 2)
    assert '(10 without a command, 1 without a measurement; steps' in lacking
    assert step_ranges([1, 2, 3, 7, 9, 10]) == [(1, 3), (7, 7), (9, 10)]


def lag_status(mean, p99, maximum):
    return {'name': '/rths/numerical_substructure', 'level': 0, 'message': 'running',
            'values': {'ticks': '1000', 'deadline_misses': '0', 'mean_lateness_s': '0.0',
                       'max_lateness_s': '0.0', 'mean_measurement_lag_steps': mean,
                       'p99_measurement_lag_steps': str(p99),
                       'max_measurement_lag_steps': str(maximum), 'steps_with_lag': '9'}}


def test_measurements_that_lag_are_a_warning_naming_the_late_node():
    """A driver 0.9 s behind missed few periods but lagged: a warning of its own, naming the
    node whose answers reached the recorder late (issue 23, part 2)."""
    import yaml
    from rths_bringup.health import lag_warning
    rec = run_offline(short_config(ground_motion=GROUND), progress=False)
    t = rec.steps * rec.dt
    rec.received = {'desired': t, 'command': t + 4e-5, 'measurement': t + 0.9}
    rec.diagnostics.append(lag_status('921.40', 931, 940))
    lagged, = [w for w in run_warnings(rec) if w.startswith('measurements late')]
    assert lagged.startswith("measurements late: the NS's were 921.40 steps older than in lock "
                             'step on average, 931 at the 99th percentile and 940 at most '
                             '(watchdog.max_lag_steps 1); the late node is the actuator: its '
                             'measurement reached the recorder 899.96 ms (921.6 steps) after '
                             "its input on average, against the compensator's 0.04 ms"), lagged
    # within the run's own bound, or within a step: no warning
    rec.metadata['rths.run_config'] = yaml.safe_dump({'watchdog': {'max_lag_steps': 1000}})
    assert lag_warning(rec, lag_status('921.40', 931, 940)['values']) is None
    del rec.metadata['rths.run_config']
    assert lag_warning(rec, lag_status('0.03', 1, 2)['values']) is None
    rec.received = {}  # an offline recording: no receive times, the lag still said
    assert lag_warning(rec, lag_status('2.00', 5, 9)['values']).endswith(
        '(watchdog.max_lag_steps 1); a loop that answers late adds delay a lab test would '
        'not have')
