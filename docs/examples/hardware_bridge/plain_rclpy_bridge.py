#!/usr/bin/env python3
"""A lab's actuator node written only from the README's hardware contract ("The hardware
path"): plain rclpy and the standard message types, no rths package imported: what a driver
in another language or framework must do. A Python driver is simpler and faster on the kit
(``bridge.py`` beside this file, on rths_msgs_py.driver).

It stands in for a servo-controller driver: each command is "applied" by a first-order lag
of time constant TAU (s) towards it (the lab's hardware would move the rod), and answered
with the displacement and the specimen's force (a spring of STIFFNESS N/m) at once, stamped
with the command's stamp. It exits when the NS announces the end of the run.

    python3 plain_rclpy_bridge.py [--ros-args -r __ns:=/rths]

The tests also run it with a lab's classic mistakes, each of which the NS names:
``--volatile`` (a driver's default durability), ``--own-clock`` (stamps from the hardware's
clock), ``--clock-from-zero`` (a controller's clock started with the test, which falls
among the run's steps), ``--name NAME`` (another joint name).
"""
import math
import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

NAMES = ['actuator_1']    # the run's `actuators`, in order
DT = 1.0 / 1024.0         # the run's dt (s)
TAU = 0.002               # s
STIFFNESS = 9.47e4        # N/m

LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)


class Bridge(Node):
    def __init__(self, volatile=False, own_clock=False, names=None, from_zero=False):
        super().__init__('actuator', namespace='/rths')
        self.own_clock = own_clock
        self.from_zero = from_zero
        self.t0 = None
        self.names = names or NAMES
        self.x = [0.0] * len(NAMES)
        self.alpha = 1.0 - math.exp(-DT / TAU)
        qos = QoSProfile(depth=10) if volatile else LOOP_QOS  # rclpy's default: volatile
        self.pub = self.create_publisher(JointState, 'measurement', qos)
        self.create_subscription(JointState, 'command', self.on_command, LOOP_QOS)
        self.create_subscription(DiagnosticArray, 'diagnostics', self.on_diagnostics,
                                 DIAGNOSTICS_QOS)
        self.ended = False

    def on_command(self, msg):
        if list(msg.name) != NAMES:
            self.get_logger().error(f'command for {list(msg.name)}, expected {NAMES}')
            return
        for i, u in enumerate(msg.position):
            self.x[i] += self.alpha * (u - self.x[i])
        out = JointState()
        out.header.stamp = msg.header.stamp          # the step it answers
        if self.own_clock:
            out.header.stamp = self.get_clock().now().to_msg()
        elif self.from_zero:  # a controller's clock, from its first command
            now = self.get_clock().now().nanoseconds
            self.t0 = now if self.t0 is None else self.t0
            out.header.stamp.sec, out.header.stamp.nanosec = divmod(now - self.t0, 10 ** 9)
        out.name = self.names
        out.position = list(self.x)
        out.effort = [STIFFNESS * x for x in self.x]
        self.pub.publish(out)

    def on_diagnostics(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith('numerical_substructure') and \
                    values.get('state') in ('finished', 'failed'):
                self.ended = True


def main():
    from rclpy.utilities import remove_ros_args
    plain = remove_ros_args(sys.argv)[1:]
    names = [plain[plain.index('--name') + 1]] if '--name' in plain else None
    rclpy.init(args=sys.argv)
    node = Bridge('--volatile' in plain, '--own-clock' in plain, names,
                  '--clock-from-zero' in plain)
    try:
        while rclpy.ok() and not node.ended:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
