"""Numbers as people write them (issue 12, part 3): 1e-3, 1.5e4 and 1.6e6 are floats in run
configurations, settings files and parameter files (PyYAML's YAML 1.1 loads them as strings,
which were refused as "must be float")."""
import pytest
import yaml
from rths_bringup.compare import ComparisonSettings
from rths_bringup.config import builtin_config_path, load_config
from rths_compensator.identification import ErrorModelSettings
from rths_compensator.parameters import read_parameter_file
from rths_msgs_py.yaml_files import load_yaml


@pytest.mark.parametrize('text, value', [('1e-3', 1e-3), ('1.5e4', 1.5e4), ('1.6e6', 1.6e6),
                                         ('-2E+3', -2e3), ('.5e-1', 0.05), ('12', 12),
                                         ('1.0', 1.0)])
def test_scientific_notation_is_a_number(text, value):
    loaded = load_yaml(f'x: {text}')['x']
    assert loaded == value and type(loaded) is type(value)


def test_strings_stay_strings():
    assert load_yaml('a: "1e-3"\nb: 1e3x\nc: e5\nd: el_centro') == \
        {'a': '1e-3', 'b': '1e3x', 'c': 'e5', 'd': 'el_centro'}
    assert yaml.safe_load('a: 1e-3')['a'] == '1e-3'  # PyYAML's own loader is untouched


def test_run_configuration_takes_scientific_notation(tmp_path):
    text = builtin_config_path('two_story_el_centro').read_text()
    text = text.replace('dt: 0.0009765625', 'dt: 9.765625e-4')
    text = text.replace('stroke: 0.025', 'stroke: 2.5e-2').replace('force: 8900.0', 'force: 8.9e3')
    assert '9.765625e-4' in text and '2.5e-2' in text and '8.9e3' in text
    path = tmp_path / 'run.yaml'
    path.write_text(text)
    cfg = load_config(str(path))
    assert cfg['dt'] == 9.765625e-4 and cfg['limits.stroke'] == 0.025
    assert cfg['limits.force'] == 8900.0


def test_settings_and_parameter_files_take_scientific_notation(tmp_path):
    settings = tmp_path / 'compare.yaml'
    settings.write_text('perturbed_plants: 2\nerror_model:\n  max_lead: 5e-3\n'
                        '  resonance_min_damping: 5e-3\n')
    s = ComparisonSettings.from_yaml(settings)
    assert ErrorModelSettings(**s.error_model).max_lead == 0.005
    params = tmp_path / 'ff.yaml'
    params.write_text('/**:\n  ros__parameters:\n    algorithm: feedforward\n    model:\n'
                      '      actuator_1:\n        b0: 3.7e6\n        a: [3.68e6, 8.8e4, 284.4]\n')
    flat = read_parameter_file(params)
    assert flat['model.actuator_1.b0'] == 3.7e6 and flat['model.actuator_1.a'] == [3.68e6, 8.8e4,
                                                                                   284.4]
