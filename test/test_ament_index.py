"""Every executable sits where ``ros2 run`` looks for it, found through the ament index."""
import os
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory, \
    get_resource
from rths_bringup.graph import CONTAINER, NODES, executable

PACKAGES = ['rths_msgs_py', 'rths_numerical', 'rths_actuator_sim', 'rths_compensator',
            'rths_bringup']


@pytest.mark.parametrize('package', PACKAGES)
def test_package_is_registered_in_the_ament_index(package):
    content, prefix = get_resource('packages', package)
    assert Path(prefix) == Path(get_package_prefix(package))
    assert (Path(get_package_share_directory(package)) / 'package.xml').is_file()


@pytest.mark.parametrize('node', sorted(NODES) + ['loop_container'])
def test_ros2_run_resolves_each_node_executable(node):
    package, name = NODES[node] if node in NODES else CONTAINER
    # what ros2run does: <prefix>/lib/<package>/<executable>, executable bit set
    path = Path(get_package_prefix(package)) / 'lib' / package / name
    assert path.is_file() and os.access(path, os.X_OK)
    assert executable(package, name) == path


def test_rths_command_is_installed():
    path = Path(get_package_prefix('rths_bringup')) / 'lib' / 'rths_bringup' / 'rths'
    assert os.access(path, os.X_OK)


def test_the_launch_file_starts_every_node_with_the_files_rths_params_writes(tmp_path):
    """What ``ros2 launch rths_bringup rths.launch.xml params_dir:=...`` would start (the
    launch package is not on PyPI: the file is checked, not launched)."""
    import xml.etree.ElementTree as ET

    from conftest import short_config
    from rths_bringup.cli import main

    launch = Path(get_package_share_directory('rths_bringup')) / 'launch' / 'rths.launch.xml'
    root = ET.parse(launch).getroot()
    assert [a.get('name') for a in root.iter('arg')] == ['params_dir', 'simulated_actuator']
    assert [n.get('namespace') for n in root.iter('push_ros_namespace')] == ['rths']
    cfg_file = tmp_path / 'short.yaml'
    cfg_file.write_text(short_config().to_yaml())
    with pytest.raises(SystemExit) as done:
        main(['params', str(cfg_file), '--output', str(tmp_path / 'run')])
    assert done.value.code == 0
    started = {}
    for node in root.iter('node'):
        assert executable(node.get('pkg'), node.get('exec')).is_file()
        (param,) = node.iter('param')
        started[node.get('name')] = param.get('from').replace('$(var params_dir)',
                                                              str(tmp_path / 'run' / 'params'))
    assert set(started) == set(NODES)
    for name, path in started.items():
        assert NODES[name] == next((n.get('pkg'), n.get('exec')) for n in root.iter('node')
                                   if n.get('name') == name)
        text = Path(path).read_text()
        assert f'/**/{name}:' in text and 'ros__parameters' in text
    assert str(tmp_path / 'run' / 'recording') in Path(started['recorder']).read_text()


def test_an_external_actuator_is_started_by_no_file_rths_params_writes(tmp_path, capsys):
    """actuator_node: external: ros2_run.txt lists no simulated actuator and says what the lab
    starts; the launch file leaves it out when told, and rths params says how (issue 23,
    part 5)."""
    import xml.etree.ElementTree as ET

    from conftest import short_config
    from rths_bringup.cli import main

    cfg_file = tmp_path / 'external.yaml'
    cfg_file.write_text(short_config(actuator_node='external',
                                     compensator__algorithm='none').to_yaml())
    with pytest.raises(SystemExit) as done:
        main(['params', str(cfg_file), '--output', str(tmp_path / 'run')])
    assert done.value.code == 0
    lines = (tmp_path / 'run' / 'ros2_run.txt').read_text().splitlines()
    assert not any('rths_actuator_sim' in line for line in lines)
    assert sum(line.startswith('ros2 run ') for line in lines) == 3
    assert lines[-1].startswith("# actuator_node: external: no simulated actuator; start the "
                                "lab's driver")
    # the driver's parameter file: the loop's settings, none of the simulated plant's
    driver_params = tmp_path / 'run' / 'params' / 'actuator.yaml'
    assert f'--params-file {driver_params}' in lines[-1]
    values = yaml.safe_load(driver_params.read_text())['/**/actuator']['ros__parameters']
    assert values['dt'] == pytest.approx(1 / 1024) and values['actuator_names'] == ['actuator_1']
    assert 'plant' not in values and 'limits' not in values and values['mode'] == 'lockstep'
    said = capsys.readouterr().err
    assert 'simulated_actuator:=false' in said and "start the lab's driver" in said
    launch = Path(get_package_share_directory('rths_bringup')) / 'launch' / 'rths.launch.xml'
    actuator, = [n for n in ET.parse(launch).getroot().iter('node') if n.get('name') == 'actuator']
    assert actuator.get('if') == '$(var simulated_actuator)'
