"""A plant a lab can describe: every servo-hydraulic parameter, the specimen's properties and
the sensor noise in the run configuration (and as validate / compare overrides), refused
when unknown, documented in the README; a transport delay that is not whole steps is said."""
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import short_config, yaml_values
from rths_actuator_sim.factory import actuators_from_parameters
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.specimens import PROPERTY_UNITS, spring_mass_damper
from rths_bringup.compare import ComparisonSettings, case_config
from rths_bringup.config import SCHEMA, ConfigError, config_notes, load_config, \
    node_parameters, validate
from rths_bringup.validate import VALIDATION_PLANT, ValidationSettings, actuator_test_config

LAB = {'a1_beta0': 1.9e13, 'a2': 3.9e6, 'a3': 4.1, 'beta1': 470.0, 'beta2': 1.05e5,
       'gain': 1.0}


def test_the_configured_plant_is_the_simulated_one():
    cfg = short_config('benchmark_el_centro', plant={
        'servo_hydraulic': LAB, 'specimen_properties': {'stiffness': 1.5e6, 'mass': 31.0},
        'displacement_noise': 2.5e-5, 'force_noise': 3.0})
    bank = actuators_from_parameters(node_parameters(cfg)['actuator'], ['actuator_1'], cfg['dt'])
    expected = ServoHydraulicPlant(ServoHydraulicParameters(**LAB),
                                   spring_mass_damper(mass=31.0, stiffness=1.5e6), cfg['dt'])
    np.testing.assert_allclose(bank.plants[0].A, expected.A, rtol=1e-12)
    np.testing.assert_allclose(bank.plants[0].Ad, expected.Ad, rtol=1e-9, atol=1e-300)
    assert bank.configs[0].sensor_noise.displacement == 2.5e-5
    assert bank.configs[0].sensor_noise.force == 3.0
    nominal = actuators_from_parameters(node_parameters(short_config('benchmark_el_centro'))
                                        ['actuator'], ['actuator_1'], cfg['dt'])
    assert nominal.plants[0].params == ServoHydraulicParameters()


def test_perturbed_plants_scatter_around_the_configured_values():
    cfg = short_config('benchmark_el_centro', plant={'servo_hydraulic': LAB,
                                                     'perturbation_seed': 3})
    bank = actuators_from_parameters(node_parameters(cfg)['actuator'], ['actuator_1'], cfg['dt'])
    drawn = bank.plants[0].params
    assert drawn.a1_beta0 == LAB['a1_beta0'] and drawn.gain == LAB['gain']
    assert drawn.beta1 != LAB['beta1'] and abs(drawn.beta1 - LAB['beta1']) < 5 * 3.3


@pytest.mark.parametrize('plant, words', [
    ({'specimen_properties': {'stifness': 1.0e6}},
     ['plant.specimen_properties.stifness', 'stiffness (N/m, default 1.19e+06)']),
    ({'specimen': 'base_excited_story', 'specimen_properties': {'base_damping': 0.01}},
     ['base_damping', 'base_damping_ratio (-, default 0.0097)']),
    ({'specimen_properties': {'mass': -1.0}}, ['plant.specimen_properties.mass', 'positive']),
    ({'servo_hydraulic': {'a4': 1.0}}, ['unknown key plant.servo_hydraulic.a4', 'a3']),
    ({'servo_hydraulic': {'beta2': 0.0}}, ['plant.servo_hydraulic.beta2 must be positive']),
    ({'displacement_noise': -1e-6}, ['plant.displacement_noise must be >= 0']),
    ({'servo_hydraulic': {'a2': 4.2297e6, 'a3': 0.0, 'beta1': 1.0, 'beta2': 1.0}},
     ['plant:', 'unstable']),
])
def test_a_plant_that_cannot_be_is_refused_when_the_configuration_is_read(tmp_path, plant,
                                                                            words):
    values = yaml_values('benchmark_el_centro')
    values['plant'] = {**values['plant'], **plant}
    path = tmp_path / 'lab.yaml'
    path.write_text(yaml.safe_dump(values))
    with pytest.raises(ConfigError) as err:
        load_config(str(path))
    for word in words:
        assert word in str(err.value)


def test_a_transport_delay_of_a_fraction_of_a_step_says_what_is_used(tmp_path):
    cfg = short_config(plant__transport_delay=0.0015)
    assert config_notes(cfg) == ['plant.transport_delay 1.5 ms is 1.536 steps of 0.9766 ms; the '
                                 'simulated plant delays by whole steps: 2 steps = 1.953 ms']
    assert config_notes(short_config(plant__transport_delay=2 / 1024)) == []
    (tmp_path / 'run.yaml').write_text(cfg.to_yaml())
    out = subprocess.run(['rths', 'run', str(tmp_path / 'run.yaml'), '--backend', 'offline',
                          '--output', str(tmp_path / 'run')], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert 'NOTE: plant.transport_delay 1.5 ms is 1.536 steps' in out.stderr
    metrics = yaml.safe_load((tmp_path / 'run' / 'report' / 'metrics.json').read_text())
    assert any('1.536 steps' in w for w in metrics['warnings'])


def test_validate_and_compare_settings_carry_the_plant():
    compare = ComparisonSettings(cases=('benchmark_case_1',), records=('el_centro',),
                                 plant={'servo_hydraulic': {'a3': 4.0}, 'noise_seed': 9})
    cfg = case_config(compare, 'benchmark_case_1', 'el_centro', Path('unused'))
    assert cfg['plant.servo_hydraulic.a3'] == 4.0 and cfg['plant.noise_seed'] == 9
    assert cfg['plant.servo_hydraulic.beta1'] == ServoHydraulicParameters.beta1
    with pytest.raises(ValueError, match='perturbation_seed'):
        ComparisonSettings(plant={'perturbation_seed': 2})
    with pytest.raises(ConfigError, match='plant.servo_hydraulic.b1'):
        ComparisonSettings(plant={'servo_hydraulic': {'b1': 2.0}})
    settings = ValidationSettings(plant={'specimen': 'spring_mass_damper',
                                         'servo_hydraulic': {'gain': 1.0}})
    test = actuator_test_config(settings.dt, settings.plant, {}, 'w50', 1.0, 'blwn', 50.0, 1e-4,
                                'none', None, 3)
    assert test['plant.servo_hydraulic.gain'] == 1.0
    # one meaning of plant in both (issue 22, part 5): keys over validate's own plant, as
    # compare's are over each case's; the README's example keeps the noise seed 2
    # compare says how the override is realized, per case, before it runs
    from rths_bringup.compare import plant_notes
    notes = plant_notes(ComparisonSettings(cases=('two_story', 'benchmark_case_1'),
                                           records=('el_centro',),
                                           plant={'transport_delay': 0.0015}))
    assert notes == ['two_story: plant.transport_delay 1.5 ms is 1.536 steps of 0.9766 ms; the '
                     'simulated plant delays by whole steps: 2 steps = 1.953 ms',
                     'benchmark_case_1: plant.transport_delay 1.5 ms is 6.144 steps of 0.2441 '
                     'ms; the simulated plant delays by whole steps: 6 steps = 1.465 ms']
    merged = ValidationSettings(plant={'servo_hydraulic': {'a3': 4.0}}).plant
    assert merged == {**VALIDATION_PLANT, 'servo_hydraulic': {'a3': 4.0}}
    assert merged['noise_seed'] == 2 and merged['noise'] is True
    assert ValidationSettings().plant == VALIDATION_PLANT


def test_the_readme_documents_every_plant_key_with_its_unit():
    readme = (Path(__file__).parents[1] / 'README.md').read_text()
    rows = dict(re.findall(r'^\| `([a-z_0-9.]+)` \|([^|]*)\|', readme, re.M))
    keys = [k for k, spec in SCHEMA['plant'].items() if not isinstance(spec, dict)
            and k != 'specimen_properties']
    keys += [f'servo_hydraulic.{k}' for k in SCHEMA['plant']['servo_hydraulic']]
    keys += [f'specimen_properties.{k}' for k in PROPERTY_UNITS]
    for key in keys:
        assert key in rows, f'README: plant key {key} undocumented'
    for name, unit in PROPERTY_UNITS.items():
        assert rows[f'specimen_properties.{name}'].strip() == unit
    assert validate(yaml_values('two_story_el_centro'))['plant.servo_hydraulic.a3'] == 3.3


def test_the_servo_controller_gain_scales_the_static_gain_as_the_readme_says():
    """plant.servo_hydraulic.gain acts on the command (e = gain u - x): the plant's x/u at rest
    is proportional to it and its bandwidth is not; the README said "the controller gain of
    the inner displacement loop" (issue 22, part 7)."""
    import scipy.signal
    responses = {}
    for gain in (1.0261, 2 * 1.0261):
        num, den = ServoHydraulicPlant(ServoHydraulicParameters(gain=gain),
                                       spring_mass_damper(), 1 / 4096).transfer_function()
        f = np.array([0.0, 20.0])
        responses[gain] = scipy.signal.freqs(num, den, worN=2 * np.pi * f)[1]
    low, high = responses.values()
    assert high[0] / low[0] == pytest.approx(2.0, rel=1e-9)   # static gain: proportional
    assert high[1] / low[1] == pytest.approx(2.0, rel=1e-9)   # the same shape at 20 Hz
    assert abs(low[0]) == pytest.approx(1.0075, abs=2e-4)
    readme = (Path(__file__).parents[1] / 'README.md').read_text()
    row, = [line for line in readme.splitlines() if line.startswith('| `servo_hydraulic.gain`')]
    assert 'e = gain u - x' in row and 'static gain' in row and '1.0075' in row
