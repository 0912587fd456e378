"""A user's own numerical substructure from a YAML file: the shipped two-actuator example,
errors that name the file and the key, and a two-actuator RTHS over DDS equal to offline."""
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import yaml
from rths_bringup.config import ConfigError, validate
from rths_bringup.graph import run_graph
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import read_recording
from rths_numerical.structure import StructureFileError, load_structure, structure_from_file

EXAMPLE = Path(__file__).parents[1] / 'docs' / 'examples' / 'two_pier_bridge'


def example_config(**changes) -> object:
    values = yaml.safe_load((EXAMPLE / 'run.yaml').read_text())
    values.update(changes)
    return validate(values, 'two-pier example', base=EXAMPLE)


def test_the_example_structure_loads_with_its_modal_damping():
    s = load_structure(str(EXAMPLE / 'structure.yaml'))
    assert s.name == 'two_pier_bridge_deck' and s.dof_names == ('pier_1_top', 'pier_2_top')
    assert s.interface_dofs == (0, 1) and s.interface_motion == 'relative'
    np.testing.assert_array_equal(s.M, np.diag([4000.0, 6000.0]))
    np.testing.assert_array_equal(s.iota, np.ones(2))
    w2, phi = scipy.linalg.eigh(s.K, s.M)  # mass-normalized modes
    modal = phi.T @ s.C @ phi
    np.testing.assert_allclose(modal, np.diag(2 * 0.02 * np.sqrt(w2)), atol=1e-9 * modal.max())


def write(tmp_path, **values) -> Path:
    base = {'M': [1.0, 2.0], 'K': [[3.0, -1.0], [-1.0, 2.0]], 'damping_ratios': [0.05, 0.05],
            'interface_dofs': [1]}
    base.update(values)
    path = tmp_path / 'structure.yaml'
    path.write_text(yaml.safe_dump({k: v for k, v in base.items() if v is not None}))
    return path


@pytest.mark.parametrize('values, message', [
    ({'K': None}, r'K is missing'),
    ({'C': [[1.0, 0.0], [0.0, 1.0]]}, r'give either C or damping_ratios, not both'),
    ({'damping_ratios': None}, r'give either C or damping_ratios, not neither'),
    ({'stifness': 1.0}, r"unknown key\(s\) \['stifness'\]"),
    ({'K': [[1.0, 0.0, 0.0]]}, r'K must be a finite square matrix of 2x2'),
    ({'K': [[3.0, -1.0], [-0.5, 2.0]]}, r'K must be symmetric'),
    ({'interface_dofs': ['roof']}, r"interface_dofs: 'roof' is neither a DOF name"),
    ({'interface_dofs': [1, 1]}, r'interface_dofs name a DOF twice'),
    ({'damping_ratios': [0.05]}, r'damping_ratios must be a list of 2 numbers'),
    ({'interface_motion': 'sideways'}, r'interface_motion must be one of'),
])
def test_a_bad_structure_file_names_the_file_and_the_key(tmp_path, values, message):
    path = write(tmp_path, **values)
    with pytest.raises(StructureFileError, match=message) as err:
        structure_from_file(path)
    assert str(path) in str(err.value)


def test_a_structure_file_that_is_not_yaml_is_named(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('M: [1, 2\n')
    with pytest.raises(StructureFileError, match='broken.yaml: cannot read the structure file'):
        load_structure(str(path))


def test_the_run_configuration_checks_the_structure_against_the_actuators():
    cfg = example_config()
    assert Path(cfg['numerical.structure']).is_absolute()
    with pytest.raises(ConfigError, match=r"has 2 interface DOF\(s\) \['pier_1_top', "
                                          r"'pier_2_top'\] but actuators lists 1"):
        example_config(actuators=['actuator_1'])
    with pytest.raises(ConfigError, match='numerical.structure: unknown structure'):
        validate({'numerical': {'structure': 'no_such_frame'}}, 'cfg')


def test_two_actuators_over_dds_equal_offline(tmp_path, domain_id):
    """Adding an actuator is a configuration change: both channels are tracked, over DDS as
    offline, and the NS state names the structure file's DOFs."""
    from test_graph import assert_same_run
    cfg = example_config(duration=0.4, ground_motion={'source': 'blwn', 'rms': 1.0,
                                                      'f_max': 20.0})  # El Centro starts late
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    recorded = read_recording(result.recording)
    offline = run_offline(cfg, progress=False)
    assert_same_run(recorded, offline)
    assert recorded.names == ['actuator_1', 'actuator_2']
    assert recorded.structure_names == ['pier_1_top', 'pier_2_top']
    # the two piers move differently (unequal deck masses and abutments)
    x = recorded.desired_position
    assert np.max(np.abs(x)) > 1e-4
    assert np.max(np.abs(x[:, 0] - x[:, 1])) > 0.05 * np.max(np.abs(x))


def test_the_example_rths_matches_its_reference_structure():
    """The whole structure (deck and both piers) simulated exactly against the hybrid
    result: 6 % here; dropping the second pier's measured force in the NS makes it 120 %."""
    from rths_bringup.evaluation import reference_response, structure_errors
    cfg = example_config()
    errors = structure_errors(run_offline(cfg, progress=False), reference_response(cfg))
    assert set(errors) == {'pier_1_top', 'pier_2_top'}
    for e in errors.values():
        assert 0 < e['std_error_percent'] < 10 and 0 < e['peak_error_percent'] < 10, errors
