"""The loop nodes in one process under one executor (``processes: composed``).

The ROS 2 component-container pattern for rclpy: the actuator, the compensator and the
numerical substructure, the same node classes with the same parameter files, topics and
names as their own executables, built in that order in one process and spun by one
:class:`~rths_msgs_py.loop_executor.LoopExecutor` until the NS ends the run (paced by its
deadlines in real time). The loop's messages go from node to node in the process
(:mod:`rths_msgs_py.in_process`: no process switch, no middleware hop, no executor wait per
hop) and through the middleware to the recorder, which stays a process of its own: its disk
writes are not to hold up the loop.

    ros2 run rths_bringup loop_container PARAMS_DIR

reads PARAMS_DIR/{actuator,compensator,numerical_substructure}.yaml (what ``rths params``
and ``rths run`` write).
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


def factories(params_dir: Path) -> list:
    import importlib

    out = []
    for name, module, cls in LOOP_NODES:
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
    from rths_msgs_py.topics import LOOP_TOPICS

    argv = sys.argv if args is None else args
    plain = remove_ros_args(argv)[1:]
    if len(plain) != 1:
        raise SystemExit('usage: loop_container PARAMS_DIR [--ros-args ...]')
    sys.exit(run_nodes(factories(Path(plain[0])), argv,
                       in_process_topics=[t.relative_name for t in LOOP_TOPICS]))


if __name__ == '__main__':
    main()
