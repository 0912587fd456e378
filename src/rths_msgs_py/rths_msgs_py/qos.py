"""QoS profiles of the RTHS graph.

Control loop (desired, command, measurement): RELIABLE, KEEP_LAST(1000), TRANSIENT_LOCAL.
    Lock-step mode cannot tolerate a lost step, and the recorder must see every step, so the
    loop is reliable. TRANSIENT_LOCAL with a deep history means a subscriber that matches a
    few milliseconds late (DDS discovery is asynchronous) still receives the first steps. A
    volatile subscriber (a user's ``ros2 topic echo``) is compatible with it.
Diagnostics: RELIABLE, KEEP_LAST(100), VOLATILE. Low rate, recorded, nobody needs history.
The recorder's readers: the loop's profile with RECORDER_BACKLOG seconds of steps of queue
(a reader's depth is its own, not matched against the writer's): a recorder that falls
behind a real-time loop (whose threads run at real-time priority on the same cores) for up
to that long catches up after it instead of losing the oldest messages.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL_LOOP_DEPTH = 1000
RECORDER_BACKLOG = 10.0  # s of steps a recorder's reader queues


def control_loop_qos(depth: int = CONTROL_LOOP_DEPTH) -> QoSProfile:
    """Profile for desired, command and measurement (``depth``: a reader's own queue)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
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
