"""No silent gaps: a recording split in segments, one of them missing or damaged, or with steps
a loop topic has no message of, is an error naming the gap, or, asked for, a partial
evaluation with a warning on every output."""
import dataclasses
import json
import shutil
import sqlite3
import subprocess

import numpy as np
import pytest
import yaml
from conftest import short_config
from rths_bringup.health import run_warnings
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import CUSTOM_RUN_CONFIG, RecordingError, read_recording, \
    write_recording

ARRAYS = ('desired_position', 'desired_velocity', 'desired_acceleration', 'command',
          'measured_position', 'measured_force', 'structure_position', 'structure_velocity',
          'true_position', 'true_force')


def rows_of(rec, keep, last):
    """``rec`` with only the rows ``keep`` (a mask), the run's end status only if ``last``."""
    parts = {name: getattr(rec, name)[keep] for name in ARRAYS if getattr(rec, name) is not None}
    return dataclasses.replace(rec, steps=rec.steps[keep], **parts,
                               diagnostics=rec.diagnostics if last else [])


def split_recording(rec, folder, cuts=(500, 1000)):
    """``rec`` as segment_0000.. of ``folder``, cut at ``cuts`` (the recorder's layout)."""
    edges = [0, *cuts, len(rec.steps)]
    for i, (a, b) in enumerate(zip(edges, edges[1:])):
        keep = (rec.steps >= a) & (rec.steps < b)
        write_recording(rows_of(rec, keep, b == edges[-1]), folder / f'part{i}')
        (folder / f'part{i}' / 'segment_0000').rename(folder / f'segment_{i:04d}')
        (folder / f'part{i}').rmdir()
    return folder


@pytest.fixture(scope='module')
def run():
    cfg = short_config(duration=1.5)
    return cfg, run_offline(cfg, progress=False)


def test_a_whole_split_recording_reads_as_one(tmp_path, run):
    _, rec = run
    back = read_recording(split_recording(rec, tmp_path / 'rec'))
    assert back.gaps == [] and back.complete_rows().all()
    np.testing.assert_array_equal(back.measured_position, rec.measured_position)


@pytest.mark.parametrize('lost, steps', [(1, '500-999'), (0, '0-499')])
def test_a_missing_segment_is_an_error_naming_it_and_the_steps(tmp_path, run, lost, steps):
    _, rec = run
    folder = split_recording(rec, tmp_path / 'rec')
    shutil.rmtree(folder / f'segment_{lost:04d}')
    with pytest.raises(RecordingError) as err:
        read_recording(folder)
    assert f'segment_{lost:04d} is missing' in str(err.value)
    assert f'desired: steps {steps} missing (500 steps)' in str(err.value)
    assert '--partial' in str(err.value)
    partial = read_recording(folder, partial=True)
    assert any(f'steps {steps}' in gap for gap in partial.gaps)
    a, b = (int(v) for v in steps.split('-'))
    assert np.isnan(partial.measured_position[a:b + 1]).all()
    assert partial.steps[0] == 0 and partial.steps[-1] == rec.steps[-1]
    warnings = run_warnings(partial)
    assert any(w.startswith('partial evaluation: ') and f'steps {steps}' in w for w in warnings)


def test_a_damaged_segment_is_named(tmp_path, run):
    _, rec = run
    folder = split_recording(rec, tmp_path / 'rec')
    db = next((folder / 'segment_0001').glob('*.db3'))
    db.write_bytes(db.read_bytes()[:2000])  # a disk that filled up mid-write
    with pytest.raises(RecordingError, match='segment_0001 cannot be read'):
        read_recording(folder)
    partial = read_recording(folder, partial=True)
    assert any('segment_0001 cannot be read' in gap for gap in partial.gaps)
    assert np.isnan(partial.command[500:1000]).all() and not np.isnan(partial.command[:500]).any()


def drop_messages(folder, topic, first, last, dt):
    """Delete the messages of ``topic`` of steps ``first``..``last`` from a sqlite3 bag: what
    a recorder that lost them leaves."""
    db = next((folder / 'segment_0000').glob('*.db3'))
    with sqlite3.connect(db) as con:
        con.execute('DELETE FROM messages WHERE topic_id = (SELECT id FROM topics WHERE '
                    'name = ?) AND timestamp BETWEEN ? AND ?',
                    (topic, round(first * dt * 1e9), round(last * dt * 1e9)))


def test_lost_messages_inside_a_segment_are_a_gap_in_lock_step_not_in_real_time(tmp_path, run):
    cfg, rec = run
    write_recording(rec, tmp_path / 'lockstep')
    drop_messages(tmp_path / 'lockstep', '/rths/command', 700, 709, rec.dt)
    with pytest.raises(RecordingError, match=r'command: steps 700-709 missing \(10 steps\)'):
        read_recording(tmp_path / 'lockstep')
    # in real time a step may lack a command by design (counted and warned of in the report)
    values = yaml.safe_load(rec.metadata[CUSTOM_RUN_CONFIG])
    values['mode'] = 'realtime'
    write_recording(dataclasses.replace(rec, metadata={CUSTOM_RUN_CONFIG: yaml.safe_dump(values)}),
                    tmp_path / 'realtime')
    drop_messages(tmp_path / 'realtime', '/rths/command', 700, 709, rec.dt)
    back = read_recording(tmp_path / 'realtime')
    assert back.gaps == [] and (~back.complete_rows()).sum() == 10
    drop_messages(tmp_path / 'realtime', '/rths/desired', 900, 900, rec.dt)
    with pytest.raises(RecordingError, match='desired: step 900 missing'):
        read_recording(tmp_path / 'realtime')  # the NS publishes every step, in both modes


def test_a_finished_run_whose_end_is_missing_is_a_gap(tmp_path, run):
    """The NS said where the run ended; the recording stops before that."""
    _, rec = run
    keep = rec.steps < 1200
    write_recording(rows_of(rec, keep, True), tmp_path / 'rec')
    with pytest.raises(RecordingError, match=f'steps 1200-{rec.steps[-1]} missing'):
        read_recording(tmp_path / 'rec')


@pytest.mark.parametrize('how', ['folder removed', 'metadata.yaml removed'])
def test_a_recording_that_lost_its_last_segment_is_refused_naming_the_steps(tmp_path, run, how):
    """The last segment holds the NS's end-of-run report too; the run configuration still
    says where the run ends (issue 22, part 1)."""
    _, rec = run
    folder = split_recording(rec, tmp_path / 'rec')
    if how == 'folder removed':
        shutil.rmtree(folder / 'segment_0002')
    else:
        (folder / 'segment_0002' / 'metadata.yaml').unlink()
    last = int(rec.steps[-1])
    with pytest.raises(RecordingError) as err:
        read_recording(folder)
    text = str(err.value)
    assert f'desired: steps 1000-{last} missing ({last - 999} steps)' in text
    assert 'ends at step 999 with no end-of-run report' in text and '--partial' in text
    assert ('segment_0002 has no metadata.yaml' in text) == (how != 'folder removed')
    partial = read_recording(folder, partial=True)
    assert partial.steps[-1] == last and np.isnan(partial.measured_position[1000:]).all()
    assert not np.isnan(partial.measured_position[:1000]).any()
    assert any(w.startswith('partial evaluation: ') and f'steps 1000-{last}' in w
               for w in run_warnings(partial))


def test_a_failed_run_ends_where_its_messages_do_and_another_labs_bag_where_it_stops(tmp_path,
                                                                                     run):
    """What the NS never reached is not a gap: a run it reported failed, and a bag without
    this toolkit's run configuration, are read to their last message."""
    _, rec = run
    keep = rec.steps < 800
    failed = rows_of(rec, keep, False)
    failed.diagnostics = [{'name': 'offline/numerical_substructure', 'level': 2,
                           'message': 'unstable', 'values': {'state': 'failed',
                                                             'last_step': '799'}}]
    back = read_recording(write_recording(failed, tmp_path / 'failed'))
    assert back.gaps == [] and back.steps[-1] == 799
    elsewhere = dataclasses.replace(rows_of(rec, keep, False), metadata={})
    back = read_recording(write_recording(elsewhere, tmp_path / 'elsewhere'))
    assert back.gaps == [] and back.steps[-1] == 799


def test_rths_evaluate_refuses_a_gap_and_scores_it_partially_when_asked(tmp_path, run):
    _, rec = run
    folder = split_recording(rec, tmp_path / 'rec')
    shutil.rmtree(folder / 'segment_0001')
    refused = subprocess.run(['rths', 'evaluate', str(folder)], capture_output=True, text=True)
    assert refused.returncode != 0 and 'segment_0001 is missing' in refused.stderr
    assert not (tmp_path / 'report').exists()
    done = subprocess.run(['rths', 'evaluate', str(folder), '--partial'], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    assert 'WARNING: partial evaluation: segment_0001 is missing' in done.stderr
    assert json.loads(done.stdout[:done.stdout.rindex('}') + 1])['partial']
    metrics = json.loads((tmp_path / 'report' / 'metrics.json').read_text())
    assert any(w.startswith('partial evaluation') for w in metrics['warnings'])


def restamp(folder, topic, offset_ns):
    """Add ``offset_ns`` to the header stamps of ``topic``'s JointState messages in a sqlite3
    recording: what a driver stamping with its own clock leaves."""
    from rths_msgs_py.bag import TYPESTORE
    db = next((folder / 'segment_0000').glob('*.db3'))
    with sqlite3.connect(db) as con:
        topic_id, = con.execute('SELECT id FROM topics WHERE name = ?', (topic,)).fetchone()
        for row, data in con.execute('SELECT id, data FROM messages WHERE topic_id = ?',
                                     (topic_id,)).fetchall():
            msg = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + offset_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            con.execute('UPDATE messages SET data = ? WHERE id = ?',
                        (bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__)), row))


def test_answers_stamped_by_another_clock_are_refused_not_a_memory_error(tmp_path, run):
    """A driver that stamps its measurements with its own (epoch) clock: the recording is
    refused naming the topic and where its stamps are, --partial too (nothing is scored),
    never an attempt to lay out 10^12 steps (issue 23, part 3)."""
    _, rec = run
    folder = write_recording(rec, tmp_path / 'rec')
    restamp(folder, '/rths/measurement', 1_765_000_000_000_000_000)
    last = int(rec.steps[-1])
    with pytest.raises(RecordingError) as err:
        read_recording(folder)
    assert (f'measurement: {last + 1} of {last + 1} messages stamped outside the run (steps '
            f'0-{last}), at steps 1807360000000-') in str(err.value)
    assert 'another clock' in str(err.value)
    with pytest.raises(RecordingError, match='nothing to score even in part'):
        read_recording(folder, partial=True)
    for flags in ([], ['--partial']):
        done = subprocess.run(['rths', 'evaluate', str(folder), *flags], capture_output=True,
                              text=True)
        assert done.returncode != 0 and 'Traceback' not in done.stderr, done.stderr
        assert 'messages stamped outside the run' in done.stderr


def test_a_few_answers_a_step_late_at_the_end_are_still_the_runs(tmp_path, run):
    """Another lab's clock may put its last answers a step or two past the last command:
    within the margin they are the run's, not stray."""
    _, rec = run
    folder = write_recording(dataclasses.replace(rec, metadata={}), tmp_path / 'rec')
    restamp(folder, '/rths/measurement', int(round(2 * rec.dt * 1e9)))
    back = read_recording(folder, partial=True)
    assert not any('outside the run' in gap for gap in back.gaps)
