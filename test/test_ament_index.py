"""Every executable sits where ``ros2 run`` looks for it, found through the ament index."""
import os
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory, \
    get_resource
from rths_bringup.graph import NODES, executable

PACKAGES = ['rths_msgs_py', 'rths_numerical', 'rths_actuator_sim', 'rths_compensator',
            'rths_bringup']


@pytest.mark.parametrize('package', PACKAGES)
def test_package_is_registered_in_the_ament_index(package):
    content, prefix = get_resource('packages', package)
    assert Path(prefix) == Path(get_package_prefix(package))
    assert (Path(get_package_share_directory(package)) / 'package.xml').is_file()


@pytest.mark.parametrize('node', sorted(NODES))
def test_ros2_run_resolves_each_node_executable(node):
    package, name = NODES[node]
    # what ros2run does: <prefix>/lib/<package>/<executable>, executable bit set
    path = Path(get_package_prefix(package)) / 'lib' / package / name
    assert path.is_file() and os.access(path, os.X_OK)
    assert executable(package, name) == path


def test_rths_command_is_installed():
    path = Path(get_package_prefix('rths_bringup')) / 'lib' / 'rths_bringup' / 'rths'
    assert os.access(path, os.X_OK)
