"""The settings files of `rths validate` and `rths compare` are checked whole before anything
runs: a typo in a nested section, a bad plant key, an unreadable record are one line naming
the key (and the known ones), never a traceback, and no output folder is made."""
import subprocess

import pytest
import yaml
from rths_bringup.compare import ComparisonSettings
from rths_bringup.config import ConfigError
from rths_bringup.validate import ValidationSettings

BAD_AT2 = """PEER STRONG MOTION DATABASE RECORD
A RECORD WITH A WRONG SAMPLE COUNT
ACCELERATION TIME SERIES IN UNITS OF G
NPTS=   9000, DT=   .0100 SEC
  .1E-02  .2E-02  .3E-02  .4E-02  .5E-02
"""


@pytest.mark.parametrize('command, settings, words', [
    ('validate', {'identification': {'ordr': 5}},
     ['validate: identification: unknown key(s)', "'ordr'", "'order'"]),
    ('validate', {'error_model': {'sectons': 3}},
     ['validate: error_model: unknown key(s)', "'sectons'", "'sections'"]),
    ('validate', {'error_model': 'three'}, ['validate: error_model must be a mapping']),
    ('validate', {'plant': {'specimn': 'x'}}, ['plant.specimn']),
    ('validate', {'cases': ['W50']}, ["unknown: ['W50']", 'W10']),
    ('validate', {'processes': 0}, ['validate: processes must be a whole number >= 1']),
    ('compare', {'identification': {'ordr': 5}},
     ['compare: identification: unknown key(s)', "'ordr'", "'order'"]),
    ('compare', {'error_model': {'sectons': 3}},
     ['compare: error_model: unknown key(s)', "'sectons'"]),
    ('compare', {'generated': {'rms': 0.5}}, ['compare: generated must give', "'f_max'"]),
    ('compare', {'records': ['BAD_AT2']}, ['NPTS']),
])
def test_a_bad_nested_setting_is_one_line_before_anything_runs(tmp_path, command, settings,
                                                               words):
    record = tmp_path / 'bad.AT2'
    record.write_text(BAD_AT2)
    if settings.get('records') == ['BAD_AT2']:
        settings = {'records': [str(record)]}
    path = tmp_path / 'settings.yaml'
    path.write_text(yaml.safe_dump(settings))
    out = tmp_path / 'out'
    run = subprocess.run(['rths', command, str(path), '--output', str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert 'Traceback' not in run.stderr, run.stderr
    assert str(path) in run.stderr, run.stderr
    for word in words:
        assert word in run.stderr, (word, run.stderr)
    assert not out.exists()


def test_the_settings_classes_refuse_what_their_files_refuse():
    with pytest.raises(ConfigError, match=r"validate: identification: unknown key\(s\) "
                                          r"\['ordr'\]; known: \[.*'order'"):
        ValidationSettings(identification={'ordr': 5})
    with pytest.raises(ConfigError, match='compare: error_model: f_min must be >= 0 and '
                                          'below f_max, got 60'):
        ComparisonSettings(cases=('two_story',), records=('el_centro',),
                           error_model={'f_min': 60.0})
    ValidationSettings(identification={'order': 4}, error_model={'sections': 2})


@pytest.mark.parametrize('command, keys', [
    ('validate', ['case_duration: 10.0', 'cases: [W10, W20', 'identification: {}, a mapping of:',
                  '      order: 3', 'plant: {}']),
    ('compare', ['perturbed_plants: 20', 'noise_realizations: 3', 'scheduler: null',
                 'error_model: {}, a mapping of:', '      sections: 2', 'plant: {}']),
])
def test_the_help_of_a_settings_command_names_every_key_with_its_default(capsys, command,
                                                                        keys):
    """rths validate --help and rths compare --help list their settings keys (issue 22, 4)."""
    import dataclasses

    from rths_bringup.cli import main
    with pytest.raises(SystemExit) as end:
        main([command, '--help'])
    assert end.value.code == 0
    text = capsys.readouterr().out
    for key in keys:
        assert key in text, key
    settings = ValidationSettings if command == 'validate' else ComparisonSettings
    for f in dataclasses.fields(settings):
        assert f'\n  {f.name}: ' in text, f.name
