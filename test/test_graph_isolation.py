"""Runs on one machine do not meet: each holds a ROS domain of its own while it runs, two
``rths run`` at once both complete, a domain another run holds is refused; and a node that
fails at start-up ends the graph at once, with its message as the last word."""
import json
import os
import shutil
import subprocess
import time

import pytest
import yaml
from conftest import short_config
from rths_bringup import graph
from rths_bringup.domains import DomainInUse, lease_domain
from rths_bringup.graph import GraphError, run_graph
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import read_recording
from test_graph import assert_same_run


def test_a_domain_is_held_while_a_run_holds_it(tmp_path):
    with lease_domain(None, 'first run') as first:
        with lease_domain(None, 'second run') as second:
            assert second.domain_id != first.domain_id
            with pytest.raises(DomainInUse, match=f'domain {first.domain_id} .*first run'):
                lease_domain(first.domain_id, 'third run')
    with lease_domain(first.domain_id, 'again'):  # released with the first run
        pass


def test_a_run_asked_onto_a_held_domain_is_refused_before_it_starts(tmp_path, domain_id):
    with lease_domain(domain_id, str(tmp_path / 'the other run')):
        with pytest.raises(GraphError, match='the other run'):
            run_graph(short_config(), tmp_path / 'run', domain_id=domain_id, quiet=True)
    assert not (tmp_path / 'run' / 'logs').exists()  # nothing started


def test_two_runs_at_once_on_the_default_domain_both_complete(tmp_path):
    """Both with ROS_DOMAIN_ID unset (what the other run once recorded 1000 messages of):
    each finishes with its own complete recording, equal to its offline run."""
    configs = {name: short_config(name=name, duration=2.0, ground_motion__scale=s)
               for name, s in (('first', 1.0), ('second', 0.5))}
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    procs = {}
    for name, cfg in configs.items():
        (tmp_path / f'{name}.yaml').write_text(cfg.to_yaml())
        procs[name] = subprocess.Popen(
            [shutil.which('rths'), 'run', str(tmp_path / f'{name}.yaml'),
             '--output', str(tmp_path / name)], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
    outputs = {name: proc.communicate(timeout=240)[0] for name, proc in procs.items()}
    domains = set()
    for name, cfg in configs.items():
        assert procs[name].returncode == 0, outputs[name]
        metrics = json.loads((tmp_path / name / 'report' / 'metrics.json').read_text())
        assert metrics['missing_steps'] == 0
        domains.add(metrics['ros_domain_id'])
        assert_same_run(read_recording(tmp_path / name / 'recording'), run_offline(cfg, False))
    assert len(domains) == 2


def test_a_node_failing_at_start_up_ends_the_graph_at_once(tmp_path, monkeypatch, capsys):
    """A compensator that refuses its parameters exits at start-up: the graph ends within
    two seconds of it (not at the NS's start-up timeout), rths run exits non-zero, and the
    compensator's message is the last line."""
    write = graph.write_run_parameters

    def refused_by_the_compensator(cfg, run_dir, *args):
        files = write(cfg, run_dir, *args)
        params = yaml.safe_load(files['compensator'].read_text())
        params['/**/compensator']['ros__parameters']['algorithm'] = 'no_such_algorithm'
        files['compensator'].write_text(yaml.safe_dump(params))
        return files

    monkeypatch.setattr(graph, 'write_run_parameters', refused_by_the_compensator)
    cfg = short_config()
    assert cfg['watchdog.startup_timeout'] == 30
    (tmp_path / 'run.yaml').write_text(cfg.to_yaml())
    from rths_bringup.cli import main
    with pytest.raises(SystemExit) as stop:
        main(['run', str(tmp_path / 'run.yaml'), '--output', str(tmp_path / 'run')])
    ended = time.time()
    assert stop.value.code == 2
    log = tmp_path / 'run' / 'logs' / 'compensator.log'
    assert 'no_such_algorithm' in log.read_text()
    assert ended - log.stat().st_mtime < 3.0  # its last words to the end of rths run
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith('[rths] compensator exited with code 2:'), lines[-5:]
    assert 'no_such_algorithm' in lines[-1]
    ns_log = (tmp_path / 'run' / 'logs' / 'numerical_substructure.log').read_text()
    assert 'startup timed out' not in ns_log and 'stalled' not in ns_log


def test_a_node_whose_middleware_teardown_hung_keeps_the_code_it_meant():
    """The teardown watchdog (run_nodes: Fast DDS can deadlock destroying a participant)
    ends the process with 1 after faulthandler's timeout; the graph reads back the code the
    node printed before its teardown."""
    from rths_msgs_py.node_support import EXITING, exit_code_of
    hung = f'[ERROR] diverged at step 9\n{EXITING}6\nTimeout (0:00:10)!\nThread 0x1 ...\n'
    assert exit_code_of(1, hung) == 6
    assert exit_code_of(1, f'{EXITING}0\n[ERROR] crashed\n') == 1  # no timeout: its own 1
    assert exit_code_of(0, f'{EXITING}0\n') == 0 and exit_code_of(None, '') is None
