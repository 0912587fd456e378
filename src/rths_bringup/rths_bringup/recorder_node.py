"""Recorder node: writes the loop topics to rosbag2 segments with ``rosbags``.

The serialized CDR that rclpy receives (``raw=True``) is written as is. A segment is closed
every ``segment_messages`` messages, so a crash loses at most the open one; SIGINT and
SIGTERM close the open segment cleanly. The recorder ends by itself shortly after the
numerical substructure reports the end of the run on diagnostics; in lock-step it first
waits (at most ``end_timeout``) until it holds every step of every loop topic, because DDS
may deliver a late-matched topic's history (transient local) after the run has ended.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rths_msgs_py.bag import CUSTOM_RIG, CUSTOM_RUN_CONFIG, open_segment
from rths_msgs_py.conversions import OK, diagnostic_array
from rths_msgs_py.node_support import LOOP_DEFAULTS, NODE_OPTIONS, LoopSettings, \
    read_parameters, run_end, run_node
from rths_msgs_py.qos import CONTROL_LOOP_DEPTH, RECORDER_BACKLOG, control_loop_qos, \
    diagnostics_qos
from rths_msgs_py.topics import DIAGNOSTICS, LOOP_TOPICS, RECORDED_TOPICS, SIDE_TOPICS

NODE_DEFAULTS: dict[str, object] = {
    **LOOP_DEFAULTS,
    'output': 'recording',      # folder of the recording (segments inside)
    'storage': 'sqlite3',       # sqlite3 | mcap
    'segment_messages': 30000,  # messages per segment
    'end_grace': 0.5,           # s of silence after the run's end before closing
    'end_timeout': 15.0,        # s after the run's end to wait for missing loop messages
    # s between the recorder's spins: each takes what arrived meanwhile (its reader queues
    # RECORDER_BACKLOG s); woken per message, its spinning thread took 200-240 us a step
    'spin_batch': 0.01,
    'run_config': '',           # the run configuration (YAML), stored in every segment
    'rig': '',                  # the rig's name (config.rig_name), stored in every segment
}


class RecorderNode(Node):
    def __init__(self, **kwargs: object) -> None:
        super().__init__('recorder', **NODE_OPTIONS, **kwargs)
        params = read_parameters(self, NODE_DEFAULTS)
        self.loop = LoopSettings.from_parameters(params)
        self.output = Path(str(params['output']))
        self.storage = str(params['storage'])
        self.segment_messages = int(params['segment_messages'])
        self.end_grace = float(params['end_grace'])
        self.end_timeout = float(params['end_timeout'])
        self.spin_batch = float(params['spin_batch'])
        if not 0.0 <= self.spin_batch <= 0.1:
            raise ValueError(f'spin_batch must be in [0, 0.1] s, got {self.spin_batch}')
        self.last_step: int | None = None
        self.custom = {key: str(params[name]) for key, name in
                       ((CUSTOM_RUN_CONFIG, 'run_config'), (CUSTOM_RIG, 'rig')) if params[name]}
        if self.segment_messages < 1:
            raise ValueError(f'segment_messages must be >= 1, got {self.segment_messages}')
        if self.output.exists() and any(self.output.iterdir()):
            raise ValueError(f'output {self.output} exists and is not empty; '
                             'a recording never overwrites another')
        self.output.mkdir(parents=True, exist_ok=True)
        self.topics = [(self.resolve_topic_name(t.relative_name), t.msgtype)
                       for t in RECORDED_TOPICS]
        self.diagnostics_topic = self.resolve_topic_name(DIAGNOSTICS.relative_name)
        self.done = Future()
        self.writer = None
        self.segment = -1
        self.in_segment = 0
        self.written = 0
        self.per_topic = {name: 0 for name, _ in self.topics}
        self.failed_writes = 0
        self.ended_at: float | None = None
        self.last_message = time.monotonic()
        self._open_next_segment()
        self._loop_subscriptions = []
        backlog = max(CONTROL_LOOP_DEPTH, int(RECORDER_BACKLOG / self.loop.dt))
        for topic, (name, _) in zip(RECORDED_TOPICS, self.topics):
            qos = diagnostics_qos() if topic is DIAGNOSTICS else control_loop_qos(backlog)
            sub = self.create_subscription(_message_class(topic.msgtype), name,
                                           self._callback(name), qos, raw=True)
            if topic in LOOP_TOPICS:
                self._loop_subscriptions.append(sub)
        self.diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS.relative_name,
                                          diagnostics_qos())
        self._ready_timer = self.create_timer(0.1, self._announce_ready)
        self.create_timer(0.1, self._check_end)
        self.get_logger().info(f'recording {[n for n, _ in self.topics]} to {self.output} '
                               f'({self.storage})')

    def _open_next_segment(self) -> None:
        self._close_segment()
        self.segment += 1
        path = self.output / f'segment_{self.segment:04d}'
        self.writer, self.connections = open_segment(path, self.storage, self.loop.dt,
                                                     self.loop.names, self.topics,
                                                     self.custom)
        self.in_segment = 0

    def _close_segment(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def _callback(self, topic: str):
        def write(raw: bytes, info: dict) -> None:
            self.last_message = time.monotonic()
            try:
                # the middleware's reception time, not this callback's: a recorder whose
                # executor is behind takes each topic's queue at once, and the times of its
                # callbacks would put an answer before what it answers
                self.writer.write(self.connections[topic],
                                  info.get('received_timestamp') or time.time_ns(), raw)
            except Exception as exc:  # one bad message must not abort the bag
                self.failed_writes += 1
                self.get_logger().error(f'could not write a message of {topic}: {exc}')
                return
            self.written += 1
            self.per_topic[topic] += 1
            self.in_segment += 1
            if topic == self.diagnostics_topic:
                self._check_run_status(raw)
            if self.in_segment >= self.segment_messages:
                self._open_next_segment()
        return write

    def _check_run_status(self, raw: bytes) -> None:
        end = run_end(deserialize_message(raw, DiagnosticArray))
        if end is None:
            return
        self.ended_at = time.monotonic()
        if end['state'] == 'finished':  # a failed run's last step is incomplete
            self.last_step = int(end.get('last_step', -1))

    def missing_messages(self) -> dict[str, int]:
        """Loop messages not yet received of the steps the run took (lock-step: one per step
        on each loop topic, on the structure and truth topics only if they have any)."""
        if self.last_step is None:
            return {}
        loop = {name for (name, _), t in zip(self.topics, RECORDED_TOPICS)
                if t in LOOP_TOPICS or (t in SIDE_TOPICS and self.per_topic[name])}
        return {name: self.last_step + 1 - self.per_topic[name] for name in loop
                if self.per_topic[name] < self.last_step + 1}

    def _announce_ready(self) -> None:
        """Until the run starts, say on diagnostics whether this recorder is matched with a
        publisher on every loop topic: the NS waits for it before step 0. (Graph discovery
        seen from the NS does not mean the actuator's writer and this reader have matched;
        Fast DDS may take one announcement period, seconds, to match a pair.)"""
        if self.per_topic[self.topics[0][0]]:  # desired is flowing: the run has started
            self._ready_timer.cancel()
            return
        ready = all(sub.get_publisher_count() > 0 for sub in self._loop_subscriptions)
        self.diag.publish(diagnostic_array(self.get_fully_qualified_name(), OK,
                                           'ready' if ready else 'waiting for publishers',
                                           {'ready': str(ready).lower()}, 0, self.loop.dt))

    def _check_end(self) -> None:
        if self.ended_at is None or self.done.done():
            return
        now = time.monotonic()
        # The loop topics fall silent at the end (every node acts on arrival, in both modes):
        # wait for each step's messages up to end_timeout, then a quiet grace period.
        if now - self.ended_at < self.end_timeout and self.missing_messages():
            return
        if now - self.ended_at > self.end_grace and (
                now - self.last_message > self.end_grace or now - self.ended_at > 4 * self.end_grace):
            missing = self.missing_messages()
            if missing:
                self.get_logger().error(f'closing without every step: missing {missing} '
                                        f'{self.end_timeout:g} s after the end of the run')
            self.done.set_result(0)

    def close(self) -> None:
        self._close_segment()
        counts = ', '.join(f'{name} {count}' for name, count in self.per_topic.items())
        self.get_logger().info(f'closed {self.output}: {self.written} messages ({counts}) in '
                               f'{self.segment + 1} segment(s), {self.failed_writes} failed')


def _message_class(msgtype: str):
    import importlib
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(RecorderNode, args))


if __name__ == '__main__':
    main()
