"""Offline identification as a ROS 2 executable:

    ros2 run rths_compensator identify --ros-args -p bag:=RECORDING -p output:=params.yaml

Parameters: ``bag``, ``output``, the fields of IdentificationSettings (``order``, ``f_min`` /
``f_max`` (Hz), ``segment`` (s), ``window``, ``overlap``, ``min_coherence``,
``static_gain_band`` (Hz)), ``dt`` (s, only for bags without it),
``topics.command`` / ``topics.measurement`` (names in a bag recorded elsewhere). It reads
the bag, writes the compensator parameter file and a Bode plot, and exits.
"""
from __future__ import annotations

import dataclasses
import sys

import rclpy
from rclpy.node import Node

from rths_compensator.identification import IdentificationSettings, identify_bag

#: The settings' defaults are IdentificationSettings' own (one place for them).
DEFAULTS: dict[str, object] = {
    'bag': '', 'output': 'compensator_params.yaml',
    **{f.name: f.default for f in dataclasses.fields(IdentificationSettings)},
    'dt': 0.0, 'topics.command': '', 'topics.measurement': '', 'topics.desired': '',
}


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = Node('identify')
    try:
        p = {k: node.declare_parameter(k, v).value for k, v in DEFAULTS.items()}
        if not p['bag']:
            raise ValueError('parameter bag is required: -p bag:=PATH_TO_RECORDING')
        settings = IdentificationSettings(**{
            f.name: type(f.default)(p[f.name]) for f in dataclasses.fields(IdentificationSettings)})
        topics = {k: p[f'topics.{k}'] for k in ('command', 'measurement', 'desired')
                  if p[f'topics.{k}']}
        plants = identify_bag(p['bag'], p['output'], settings, topics or None,
                              float(p['dt']) or None, log=node.get_logger().info)
        for plant in plants:
            node.get_logger().info(f'{plant.name}: b0 = {plant.model.b0:.6g}, '
                                   f'a = {[round(a, 6) for a in plant.model.a]}')
        node.get_logger().info(f'wrote {p["output"]}')
        code = 0
    except (ValueError, RuntimeError) as exc:
        node.get_logger().error(str(exc))
        code = 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
