"""A parameter file knows the rig it was identified on (issue 22, part 2): rths identify
writes the recording's rig and actuators into it, and a run on another rig, or with other
actuators, refuses it naming both; a file without them is taken as it is."""
import shutil

import pytest
import yaml
from conftest import short_config, yaml_values
from rths_bringup.config import ConfigError, rig_name, validate
from rths_bringup.offline import run_offline
from rths_compensator.identification import ErrorModelSettings, IdentificationSettings, \
    identify_bag, identify_error_bag
from rths_compensator.model_fit import FitError
from rths_compensator.parameters import nest, read_parameter_file, resolve_parameter_file
from rths_msgs_py.bag import CUSTOM_RIG, write_recording


def actuator_test(base, algorithm='none', params=None, **plant):
    """A noise-free BLWN actuator test of the rig of the built-in ``base``."""
    return short_config(base, duration=16.0, trajectory__kind='blwn', trajectory__f_max=50.0,
                        trajectory__rms=8e-5, trajectory__seed=3, trajectory__ramp=1.0,
                        compensator__algorithm=algorithm, compensator__parameters=params,
                        plant={**yaml_values(base)['plant'], 'noise': False, **plant})


@pytest.fixture(scope='module')
def benchmark_files(tmp_path_factory):
    """A feedforward and a two_stage file identified on the benchmark rig's recordings."""
    out = tmp_path_factory.mktemp('rig')
    bag = write_recording(run_offline(actuator_test('benchmark_el_centro'), progress=False),
                          out / 'w50')
    ff = out / 'ff.yaml'
    identify_bag(bag, ff, IdentificationSettings(), progress=False)
    bag = write_recording(run_offline(actuator_test('benchmark_el_centro', 'feedforward',
                                                    str(ff)), progress=False), out / 'w40')
    ts = out / 'ts.yaml'
    identify_error_bag(bag, ff, ts, ErrorModelSettings(), progress=False)
    return out, ff, ts


def test_the_rig_of_a_run_is_its_name_or_its_simulated_specimen_or_external():
    assert rig_name(short_config('benchmark_el_centro')) == 'simulated spring_mass_damper'
    assert rig_name(short_config()) == 'simulated base_excited_story'
    assert rig_name(short_config(actuator_node='external', compensator__algorithm='none')) \
        == 'external'
    assert rig_name(short_config(rig='shake table 2', compensator__algorithm='none')) \
        == 'shake table 2'
    rec = run_offline(short_config(duration=0.1), progress=False)
    assert rec.metadata[CUSTOM_RIG] == 'simulated base_excited_story'


def test_identification_writes_the_recordings_rig_and_actuators(benchmark_files):
    _, ff, ts = benchmark_files
    for path in (ff, ts):
        params = read_parameter_file(path)
        assert params['rig.name'] == 'simulated spring_mass_damper', path
        assert params['rig.actuators'] == ['actuator_1'], path
    assert "(rig 'simulated spring_mass_damper')" in ff.read_text().splitlines()[0]


def run_values(base, algorithm, path, **top):
    """The unchecked values of a short run of the built-in ``base`` with a compensator file."""
    values = yaml_values(base)
    values.update({'duration': 0.5, 'compensator': {'algorithm': algorithm,
                                                     'parameters': str(path)}, **top})
    return values


@pytest.mark.parametrize('which', ['ff', 'ts'])
def test_a_file_identified_on_one_rig_is_refused_on_another_naming_both(benchmark_files, which):
    _, ff, ts = benchmark_files
    path = {'ff': ff, 'ts': ts}[which]
    algorithm = {'ff': 'feedforward', 'ts': 'two_stage'}[which]
    validate(run_values('benchmark_el_centro', algorithm, path), 'same rig')
    # at the benchmark's rate: the second stage is digital at the rate it was identified at
    two_story = run_values('two_story_el_centro', algorithm, path,
                           dt=yaml_values('benchmark_el_centro')['dt'])
    with pytest.raises(ConfigError) as err:
        validate(two_story, 'two-story run')
    text = str(err.value)
    assert "identified on rig 'simulated spring_mass_damper'" in text
    assert "this run is on rig 'simulated base_excited_story'" in text and str(path) in text
    # a lab's hardware is another rig than the simulated one
    with pytest.raises(ConfigError, match="this run is on rig 'external'"):
        validate(run_values('benchmark_el_centro', algorithm, path, actuator_node='external'),
                 'hardware run')
    # the user says it is the same rig: taken
    validate({**two_story, 'rig': 'simulated spring_mass_damper'}, 'named rig')


def test_the_built_in_files_know_their_rigs():
    for base, other in (('benchmark_el_centro', 'feedforward_two_story_nominal.yaml'),
                        ('two_story_el_centro', 'feedforward_benchmark_nominal.yaml')):
        validate(yaml_values(base), base)  # its own file
        with pytest.raises(ConfigError, match='identified on rig'):
            validate(run_values(base, 'feedforward', other), base)


def test_a_file_for_other_actuators_is_refused_and_one_without_a_rig_taken(tmp_path):
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    both = {k: v for k, v in params.items() if not k.startswith('rig.')}
    for key, value in list(both.items()):
        if '.actuator_1' in key:
            both[key.replace('actuator_1', 'actuator_2')] = value
    path = tmp_path / 'two.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(
        {**both, 'rig.actuators': ['actuator_1', 'actuator_2']})}}))
    values = run_values('benchmark_el_centro', 'feedforward', path)
    with pytest.raises(ConfigError, match=r"identified for actuators \['actuator_1', "
                                          r"'actuator_2'\].*this run has actuators "
                                          r"\['actuator_1'\]"):
        validate(values, 'one actuator')
    validate({**values, 'actuators': ['actuator_2', 'actuator_1'],  # an actuator test of both
              'trajectory': {'kind': 'blwn', 'rms': 1e-4}}, 'both, in another order')
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(both)}}))
    validate(values, 'a file without rig keys')  # written by hand: taken as it is


def test_an_error_model_test_on_another_rig_than_its_first_stage_is_refused(benchmark_files):
    out, ff, _ = benchmark_files
    bag = out / 'w40'   # recorded on the benchmark rig
    first = out / 'first_elsewhere.yaml'
    shutil.copy(ff, first)
    first.write_text(ff.read_text().replace('name: simulated spring_mass_damper',
                                            'name: shake table 2'))
    with pytest.raises(FitError, match="identified on rig 'shake table 2'.*recorded on rig "
                                       "'simulated spring_mass_damper'"):
        identify_error_bag(bag, first, out / 'never.yaml', ErrorModelSettings(), progress=False)
    assert not (out / 'never.yaml').exists()
