"""The loop nodes in one process under one executor (``processes: composed``).

The ROS 2 component-container pattern for rclpy: the actuator, the compensator and the
numerical substructure, the same node classes with the same parameter files, topics and
names as their own executables, built in that order in one process and spun by one
:class:`~rths_msgs_py.loop_executor.LoopExecutor` until the NS ends the run (paced by its
deadlines in real time). The loop's messages go from node to node in the process
(:mod:`rths_msgs_py.in_process`: no process switch, no middleware hop, no executor wait per
hop) and through the middleware to the recorder, which stays a process of its own: its disk
writes are not to hold up the loop.

    ros2 run rths_bringup loop_container PARAMS_DIR [--external-actuator]

reads PARAMS_DIR/{actuator,compensator,numerical_substructure}.yaml (what ``rths params``
and ``rths run`` write). With ``--external-actuator`` (``actuator_node: external``) it holds
the compensator and the NS, and a lab's driver in its own process answers the commands:
only the desired motion goes from node to node in the process.
"""
from __future__ import annotations

import sys
from pathlib import Path

#: (node name, module, class), in build order: the NS last, it starts the run
LOOP_NODES = (
    ('actuator', 'rths_actuator_sim.node', 'ActuatorNode'),
    ('compensator', 'rths_compensator.node', 'CompensatorNode'),
    ('numerical_substructure', 'rths_numerical.node', 'NumericalSubstructureNode'),
)


#: the flag that leaves the simulated actuator out
EXTERNAL_ACTUATOR = '--external-actuator'


def factories(params_dir: Path, external_actuator: bool = False) -> list:
    import importlib

    out = []
    for name, module, cls in LOOP_NODES:
        if external_actuator and name == 'actuator':
            continue
        path = params_dir / f'{name}.yaml'
        if not path.is_file():
            raise SystemExit(f'[ERROR] loop_container: no parameter file {path}')
        node_class = getattr(importlib.import_module(module), cls)
        out.append(lambda node_class=node_class, path=path: node_class(
            cli_args=['--ros-args', '--params-file', str(path)]))
    return out


def main(args: list[str] | None = None) -> None:
    from rclpy.utilities import remove_ros_args

    from rths_msgs_py.node_support import run_nodes
    from rths_msgs_py.topics import DESIRED, LOOP_TOPICS

    argv = sys.argv if args is None else args
    plain = remove_ros_args(argv)[1:]
    external = EXTERNAL_ACTUATOR in plain
    plain = [a for a in plain if a != EXTERNAL_ACTUATOR]
    if len(plain) != 1:
        raise SystemExit(f'usage: loop_container PARAMS_DIR [{EXTERNAL_ACTUATOR}] '
                         '[--ros-args ...]')
    carried = [DESIRED] if external else LOOP_TOPICS  # the driver's topics cross processes
    sys.exit(run_nodes(factories(Path(plain[0]), external), argv,
                       in_process_topics=[t.relative_name for t in carried]))


if __name__ == '__main__':
    main()
