"""Ground motions (issue 12, part 6): a relative record path is resolved like the other files
(the configuration's folder, then the working directory) and checked before a run folder
exists; a run longer than its record, and a motion below the sensor noise within the run,
are said."""
import numpy as np
import pytest
import yaml
from conftest import yaml_values
from rths_bringup.cli import main
from rths_bringup.config import ConfigError, load_config
from rths_bringup.evaluation import ground_motion_notes, reference_response


def write_record(path, duration=1.0, dt=0.005, amplitude=2.0):
    t = np.arange(0.0, duration + dt / 2, dt)
    np.savetxt(path, np.column_stack([t, amplitude * np.sin(2 * np.pi * 2.0 * t)]),
               header='time s, acceleration m/s^2')
    return path


def write_config(folder, **ground):
    values = yaml_values('two_story_el_centro')
    values.update({'duration': 2.0, 'name': 'gm'})
    values['ground_motion'] = {**values['ground_motion'], **ground}
    path = folder / 'run.yaml'
    path.write_text(yaml.safe_dump(values))
    return path


def test_a_relative_record_is_found_beside_the_configuration(tmp_path, monkeypatch):
    folder = tmp_path / 'lab'
    folder.mkdir()
    write_record(folder / 'motion.txt')
    cfg_path = write_config(folder, source='motion.txt')
    monkeypatch.chdir(tmp_path)  # elsewhere: the record is beside the configuration only
    cfg = load_config(str(cfg_path))
    assert cfg['ground_motion.source'] == str((folder / 'motion.txt').resolve())


def test_a_missing_record_is_refused_before_a_run_folder_exists(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg_path = write_config(tmp_path, source='no_such_motion.AT2')
    with pytest.raises(ConfigError, match=r"ground_motion.source: .*no_such_motion.AT2.*"
                                          r"configuration file's folder"):
        load_config(str(cfg_path))
    out = tmp_path / 'run_out'
    with pytest.raises(SystemExit):
        main(['run', str(cfg_path), '--backend', 'offline', '--output', str(out)])
    assert not out.exists()


def test_an_unreadable_record_names_the_file(tmp_path):
    (tmp_path / 'bad.txt').write_text('0 1 2\n3 4 5\n')
    with pytest.raises(ConfigError, match=r'ground_motion.source: .*bad.txt: expected at least '
                                          r'2 rows of 2 columns'):
        load_config(str(write_config(tmp_path, source='bad.txt')))


def test_a_run_longer_than_its_record_says_so(tmp_path):
    write_record(tmp_path / 'short.txt', duration=1.0)
    cfg = load_config(str(write_config(tmp_path, source='short.txt', scale=1.0)))
    notes = ground_motion_notes(cfg, reference_response(cfg))
    assert any('its ground motion' in n and 'the last 1 s' in n for n in notes), notes


def test_a_motion_below_the_sensor_noise_says_so(tmp_path):
    cfg = load_config(str(write_config(tmp_path, scale=1e-4)))
    notes = ground_motion_notes(cfg, reference_response(cfg))
    assert any('below three times the sensor noise' in n for n in notes), notes
    # El Centro's first 2 s at the two-story rig's scale are well above it: no note
    assert ground_motion_notes(load_config(str(write_config(tmp_path))),
                               reference_response(load_config(str(write_config(tmp_path))))) == []
