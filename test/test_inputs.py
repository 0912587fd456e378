"""Bad run configurations and bad ground-motion files get errors that name what is wrong."""
import numpy as np
import pytest
from rths_bringup.config import ConfigError, load_config, validate
from rths_numerical.ground_motion import GroundMotionError, read_at2, read_two_column

AT2_HEADER = ('PEER NGA STRONG MOTION DATABASE RECORD\nTEST, 1/1/2000, STATION, 0\n'
              'ACCELERATION TIME SERIES IN UNITS OF G\n')


def test_at2_file_is_read_in_si_units(tmp_path):
    path = tmp_path / 'rec.AT2'
    path.write_text(AT2_HEADER + 'NPTS=    5, DT=   .0100 SEC\n 0.1 0.2 -0.1\n 0.0 .05\n')
    gm = read_at2(path)
    np.testing.assert_allclose(gm.acceleration, np.array([0.1, 0.2, -0.1, 0.0, 0.05]) * 9.80665)
    np.testing.assert_allclose(gm.time, [0, 0.01, 0.02, 0.03, 0.04])


@pytest.mark.parametrize('body, message', [
    ('NPTS=    6, DT=   .0100 SEC\n 0.1 0.2 -0.1\n', 'NPTS=6 but the file has 3'),
    ('NPTS=    3, DT=   .0100 SEC\n 0.1 zz -0.1\n', "line 5: 'zz' is not a number"),
    ('NPTS=3\n 0.1 0.2 -0.1\n', 'line 4 must give NPTS= and DT='),
])
def test_bad_at2_files_are_refused_with_the_reason(tmp_path, body, message):
    path = tmp_path / 'bad.AT2'
    path.write_text(AT2_HEADER + body)
    with pytest.raises(GroundMotionError, match=message) as info:
        read_at2(path)
    assert 'bad.AT2' in str(info.value)


def test_two_column_file_with_decreasing_time_is_refused(tmp_path):
    path = tmp_path / 'rec.txt'
    path.write_text('0 0\n0.02 1\n0.01 2\n')
    with pytest.raises(GroundMotionError, match='time'):
        read_two_column(path)


@pytest.mark.parametrize('values, message', [
    ({'dt': 'fast'}, 'dt must be float'),
    ({'plant': {'specimn': 'x'}}, 'unknown key plant.specimn'),
    ({'mode': 'sometimes'}, 'mode must be one of lockstep, realtime'),
    ({'limits': {'stroke': -1.0}}, 'limits.stroke must be positive'),
    ({'compensator': {'algorithm': 'feedforward'}}, 'compensator.parameters must name'),
    ({'compensator': {'algorithm': 'feedforward', 'parameters': 'nope.yaml'}},
     "no built-in compensator parameter file 'nope.yaml'"),
    ({'actuators': []}, 'actuators must be a non-empty list'),
    ({'plant': 3}, 'plant must be a mapping'),
])
def test_bad_config_names_the_key(values, message):
    with pytest.raises(ConfigError, match=message):
        validate(values, 'user.yaml')


def test_bad_yaml_file_is_named(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('dt: [1,\n')
    with pytest.raises(ConfigError, match='broken.yaml: not valid YAML'):
        load_config(str(path))


def test_builtin_configs_are_valid():
    from rths_bringup.config import BUILTIN_CONFIGS
    assert len(BUILTIN_CONFIGS) >= 3
    for name in BUILTIN_CONFIGS:
        cfg = load_config(name)
        assert cfg.n_steps > 0


def test_relative_paths_are_relative_to_the_configuration_file(tmp_path, monkeypatch):
    """A configuration names its files next to it and runs from anywhere; the copy a run
    keeps (config.yaml, the recording's) has them absolute. The working directory is still
    looked in second, and a missing file's error says where relative paths are looked up."""
    import shutil
    from pathlib import Path
    example = Path(__file__).parents[1] / 'docs' / 'examples' / 'two_pier_bridge'
    study = tmp_path / 'study'
    shutil.copytree(example, study)
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = load_config(str(study / 'run.yaml'))
    assert cfg['numerical.structure'] == str((study / 'structure.yaml').resolve())
    assert cfg['compensator.parameters'] == str((study / 'feedforward.yaml').resolve())
    kept = tmp_path / 'kept.yaml'  # what a run folder holds, read from another folder
    kept.write_text(cfg.to_yaml())
    assert load_config(str(kept)).values == cfg.values

    (study / 'run.yaml').rename(elsewhere / 'run.yaml')  # the files now only from the cwd
    monkeypatch.chdir(study)
    assert load_config(str(elsewhere / 'run.yaml')).values == cfg.values

    monkeypatch.chdir(elsewhere)
    with pytest.raises(ConfigError, match=r"compensator.parameters: .*'feedforward.yaml'.*"
                                          r"looked up in the configuration file's folder"):
        load_config('run.yaml')
    (elsewhere / 'feedforward.yaml').write_text((study / 'feedforward.yaml').read_text())
    with pytest.raises(ConfigError, match=r"numerical.structure: .*structure.yaml.*looked up "
                                          r"in the configuration file's folder"):
        load_config('run.yaml')


def test_an_output_folder_that_holds_a_recording_is_left_alone(tmp_path, capsys):
    """rths run --output into an earlier run's folder: refused before anything in it changes
    (its configuration, logs and report belong to its recording), whatever the backend."""
    from rths_bringup.cli import main
    config = tmp_path / 'short.yaml'
    config.write_text('name: short\nduration: 0.1\n')
    run = tmp_path / 'run'
    with pytest.raises(SystemExit) as done:
        main(['run', str(config), '--backend', 'offline', '--output', str(run)])
    assert done.value.code == 0
    before = {p: p.read_bytes() for p in run.rglob('*') if p.is_file()}
    config.write_text('name: other\nduration: 0.2\n')
    for backend in ('offline', 'ros'):
        with pytest.raises(SystemExit) as done:
            main(['run', str(config), '--backend', backend, '--output', str(run)])
        assert done.value.code == 2
        assert f'--output {run} holds the run recorded in {run / "recording"}' in \
            capsys.readouterr().err
        assert {p: p.read_bytes() for p in run.rglob('*') if p.is_file()} == before


@pytest.mark.parametrize('argv, code, message', [
    (['run', '--domain-id', '300'], 2, "a ROS domain id is 0-232, got '300'"),
    (['run', '--domain-id', 'lab'], 2, "a ROS domain id is 0-232, got 'lab'"),
    (['evaluate', 'no/such/recording'], 1, 'rths: error: recording no/such/recording does '
                                           'not exist'),
    (['identify', 'no/such/recording'], 1, 'rths: error: recording no/such/recording does '
                                           'not exist'),
])
def test_bad_command_lines_are_named_without_a_traceback(argv, code, message, capsys):
    from rths_bringup.cli import main
    with pytest.raises(SystemExit) as done:
        main(argv)
    err = capsys.readouterr().err
    assert done.value.code == code and message in err and 'Traceback' not in err, err
