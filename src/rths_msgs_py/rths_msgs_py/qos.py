"""QoS profiles of the RTHS graph.

Control loop (desired, command, measurement): RELIABLE, KEEP_LAST(1000), TRANSIENT_LOCAL.
    Lock-step mode cannot tolerate a lost step, and the recorder must see every step, so the
    loop is reliable. TRANSIENT_LOCAL with a deep history means a subscriber that matches a
    few milliseconds late (DDS discovery is asynchronous) still receives the first steps. A
    volatile subscriber (a user's ``ros2 topic echo``) is compatible with it.
Diagnostics: RELIABLE, KEEP_LAST(100), VOLATILE. Low rate, recorded, nobody needs history.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL_LOOP_DEPTH = 1000


def control_loop_qos() -> QoSProfile:
    """Profile for desired, command and measurement."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=CONTROL_LOOP_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def diagnostics_qos() -> QoSProfile:
    """Profile for the diagnostics topic."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
