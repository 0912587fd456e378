"""The recording schema of a run and a reader that returns aligned arrays per step.

A *recording* is a folder of rosbag2 bags (``segment_0000``, ``segment_0001``, ...), each a
complete bag that ``ros2 bag`` and ``rosbags`` open on their own. The recorder closes a
segment every few thousand steps, so a crash loses at most the open segment (rosbags writes a
sqlite3 bag in one transaction and an MCAP file's footer last; see ros-and-tools.md). A
single plain bag, recorded by anyone, reads the same way.

Every segment stores the loop ``dt`` and the actuator names as rosbag2 ``custom_data`` so the
reader can turn stamps back into steps, and a run's recording also stores its run
configuration (``rths.run_config``, YAML) so it can be evaluated from the bag alone, and its
rig (``rths.rig``) so a compensator identified from it is used on that rig only. This
module needs ``rosbags`` only, no ROS.

The loop messages of a bag are written and read in place (a
:class:`~rths_msgs_py.fixed_layout.FixedLayout` per topic, on rosbags' serializer): a
message of another layout (another lab's frame id, names or lengths) is deserialized field by
field, and both give the same arrays.
"""
from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from rths_msgs_py.fixed_layout import CdrCodec, FixedLayout
from rths_msgs_py.stamps import STAMP_TOLERANCE_NS, nanoseconds_to_steps, steps_to_nanoseconds
from rths_msgs_py.topics import (COMMAND, DEFAULT_NAMESPACE, DESIRED, DIAGNOSTICS, END_STATES,
                                 LOOP_TOPICS, MEASUREMENT, RECORDED_TOPICS, STRUCTURE, TRUTH,
                                 Topic)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
BAG_VERSION = 9
STORAGE_PLUGINS = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
CUSTOM_DT = 'rths.dt'
CUSTOM_NAMES = 'rths.actuator_names'
CUSTOM_RUN_CONFIG = 'rths.run_config'
#: the rig the run was made on (``rths_bringup.config.rig_name``): what a parameter file
#: identified from the recording is valid for
CUSTOM_RIG = 'rths.rig'


class RecordingError(RuntimeError):
    """A recording is missing, unreadable or does not hold what a run needs."""


#: rosbags' ROS 2 base types as ROS field types
_BASE_KINDS = {'float64': 'double', 'float32': 'float', 'bool': 'boolean', 'byte': 'octet'}


def _rosbags_fields(msg: object) -> list[tuple[str, object]]:
    """(ROS field type, value) of a rosbags message, from the typestore's definition."""
    def kind(node: int, spec: object) -> str:
        if node == 1:    # base type: (name, string bound)
            return _BASE_KINDS.get(spec[0], spec[0]) if not spec[1] else 'bounded string'
        if node == 2:    # a message type
            return str(spec)
        if node == 4 and not spec[1]:   # unbounded sequence: ((node, spec), 0)
            return f'sequence<{kind(*spec[0])}>'
        return 'array or bounded sequence'   # not in a fixed layout: refused there
    _, fields = TYPESTORE.fielddefs[msg.__msgtype__]
    return [(kind(node, spec), getattr(msg, name)) for name, (node, spec) in fields]


def _rosbags_serialize(msg: object) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


ROSBAGS_CODEC = CdrCodec(
    _rosbags_serialize, lambda raw, like: TYPESTORE.deserialize_cdr(raw, like.__msgtype__),
    _rosbags_fields, lambda a, b: _rosbags_serialize(a) == _rosbags_serialize(b))

#: per recorded topic key: where its float64 arrays sit (the message, or its first point)
#: and their fields, in the order the reader returns them
_ARRAYS: dict[str, tuple[Callable[[object], object], tuple[str, ...]]] = {
    'desired': (lambda msg: msg.points[0], ('positions', 'velocities', 'accelerations')),
    'command': (lambda msg: msg, ('position',)),
    'measurement': (lambda msg: msg, ('position', 'effort')),
    'truth': (lambda msg: msg, ('position', 'effort')),
    'structure': (lambda msg: msg, ('position', 'velocity')),
}


def _arrays(msg: object, key: str) -> tuple:
    holder, names = _ARRAYS[key]
    return tuple(getattr(holder(msg), name) for name in names)


def _fill(msg: object, key: str, rows: np.ndarray) -> None:
    holder, names = _ARRAYS[key]
    for name, row in zip(names, rows):
        setattr(holder(msg), name, np.array(row, dtype=float))


def _layout(msg: object, key: str) -> FixedLayout | None:
    """The in-place layout of messages like ``msg`` (which it overwrites), or None if they
    have none (arrays of unequal lengths, a trajectory of several points ...)."""
    if key == 'desired' and len(msg.points) != 1:
        return None
    widths = {len(a) for a in _arrays(msg, key)}
    if len(widths) != 1 or not min(widths):
        return None
    try:
        return FixedLayout(msg, len(_ARRAYS[key][1]), widths.pop(),
                           lambda m, rows: _fill(m, key, rows), lambda m: _arrays(m, key),
                           ROSBAGS_CODEC)
    except ValueError:   # a serialization the layout does not support
        return None


def open_segment(path: Path, storage: str, dt: float, names: Sequence[str],
                 topics: Iterable[tuple[str, str]],
                 custom: dict[str, str] | None = None) -> tuple[Writer, dict[str, object]]:
    """Open a new bag at ``path`` with one connection per (topic name, msgtype) and
    ``custom`` as extra custom data.

    Returns the open writer and the connections by topic name.
    """
    if storage not in STORAGE_PLUGINS:
        raise ValueError(f'storage {storage!r} is not one of {sorted(STORAGE_PLUGINS)}')
    writer = Writer(path, version=BAG_VERSION, storage_plugin=STORAGE_PLUGINS[storage])
    writer.set_custom_data(CUSTOM_DT, repr(float(dt)))
    writer.set_custom_data(CUSTOM_NAMES, json.dumps(list(names)))
    for key, value in (custom or {}).items():
        writer.set_custom_data(key, value)
    writer.open()
    connections = {name: writer.add_connection(name, msgtype, typestore=TYPESTORE)
                   for name, msgtype in topics}
    return writer, connections


def bag_paths(path: Path | str) -> list[Path]:
    """The bag folders of a recording: the folder itself if it is a bag, else its segments."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f'recording {path} does not exist')
    if (path / 'metadata.yaml').is_file() or path.suffix == '.mcap' or path.suffix == '.db3':
        return [path]
    segments = sorted(p for p in path.iterdir() if (p / 'metadata.yaml').is_file())
    if not segments:
        raise RecordingError(f'{path} is neither a rosbag2 bag nor a folder of bags '
                             '(no metadata.yaml found)')
    return segments


def _custom_data(bag: Path) -> dict[str, str]:
    meta = bag / 'metadata.yaml'
    if not meta.is_file():
        return {}
    info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    return info.get('custom_data') or {}


@dataclass
class Recording:
    """Loop signals of one run, aligned by step: row i is step ``steps[i]``.

    Missing samples are NaN. Units: m, m/s, m/s^2, N; columns ordered as ``names``.
    ``structure_*`` hold the NS state per DOF (``structure_names``), relative to the ground,
    or None if the run had no structure; ``true_*`` the simulated plant's true displacement
    and force (the ``truth`` topic), or None (hardware has no truth); ``metadata`` is the
    bag's custom data.
    """

    dt: float
    names: list[str]
    steps: np.ndarray
    desired_position: np.ndarray
    desired_velocity: np.ndarray
    desired_acceleration: np.ndarray
    command: np.ndarray
    measured_position: np.ndarray
    measured_force: np.ndarray
    diagnostics: list[dict] = field(default_factory=list)
    structure_names: list[str] = field(default_factory=list)
    structure_position: np.ndarray | None = None
    structure_velocity: np.ndarray | None = None
    true_position: np.ndarray | None = None
    true_force: np.ndarray | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    #: what a partial read left out (:func:`read_recording` with ``partial``): one sentence
    #: per gap, naming the topic and the steps, or the segment that could not be read
    gaps: list[str] = field(default_factory=list)
    #: where ``dt`` came from: the bag's ``rths.dt``, the reader's caller, or the stamps
    dt_source: str = ''
    #: per loop topic (desired, command, measurement), when the recorder received each
    #: step's message (s, from the first loop message; NaN: none): the bag's own times,
    #: which show which node answered late (an offline recording's are the step stamps)
    received: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def time(self) -> np.ndarray:
        """Time of each row, s."""
        return self.steps * self.dt

    def limit_counts(self) -> dict[str, str]:
        """``<name>.<kind>_limited_steps`` (and ``_first_step``) from the diagnostics: the
        largest count of each limit among the stages that clip (the compensator's safety
        stage, the simulated actuator's own), over their reports, with that stage's first
        step."""
        limits: dict[str, str] = {}
        for status in self.diagnostics:
            for key, value in status['values'].items():
                if key.endswith('_limited_steps') and int(value) > int(limits.get(key, -1)):
                    limits[key] = value
                    first = key[:-len('_limited_steps')] + '_first_step'
                    if first in status['values']:
                        limits[first] = status['values'][first]
        return limits

    def complete_rows(self) -> np.ndarray:
        """Boolean mask of rows where desired, command and measurement are all present."""
        return ~(np.isnan(self.desired_position).any(axis=1) | np.isnan(self.command).any(axis=1)
                 | np.isnan(self.measured_position).any(axis=1))


def _segment_number(path: Path) -> int | None:
    head, _, number = path.name.rpartition('_')
    return int(number) if head == 'segment' and number.isdigit() else None


def _segment_gaps(path: Path | str, paths: list[Path]) -> list[str]:
    """The recorder's segments are numbered from 0: the numbers missing among them, and the
    segment folders without ``metadata.yaml`` (a bag never closed: the recorder was killed,
    or the file lost), which no reader opens."""
    path = Path(path)
    unclosed = sorted(p for p in path.iterdir() if p.is_dir() and _segment_number(p) is not None
                      and not (p / 'metadata.yaml').is_file()) if path.is_dir() else []
    numbers = [k for k in map(_segment_number, paths) if k is not None]
    if not numbers:
        return []
    unclosed_numbers = {_segment_number(p) for p in unclosed}
    missing = sorted(set(range(max(numbers) + 1)) - set(numbers) - unclosed_numbers)
    return ([f'segment_{k:04d} is missing' for k in missing]
            + [f'{p.name} has no metadata.yaml (its bag was never closed, or the file is '
               'lost): it cannot be read' for p in unclosed])


def _unreadable(paths: list[Path]) -> list[tuple[Path, str]]:
    """The segments that cannot be read on their own, with why."""
    bad = []
    for p in paths:
        try:
            with AnyReader([p], default_typestore=TYPESTORE) as reader:
                for _ in reader.messages():
                    pass
        except Exception as exc:  # noqa: BLE001 - rosbags raises several types for damage
            bad.append((p, str(exc) or type(exc).__name__))
    return bad


def step_ranges(steps: Iterable[int]) -> list[tuple[int, int]]:
    """Consecutive runs of sorted step numbers as (first, last) pairs."""
    out: list[tuple[int, int]] = []
    for k in (int(s) for s in steps):
        if out and k == out[-1][1] + 1:
            out[-1] = (out[-1][0], k)
        else:
            out.append((k, k))
    return out


def step_gaps(present: dict[str, Iterable[int]], first: int, end: int | None,
              keys: Sequence[str]) -> list[str]:
    """Per topic in ``keys``, the runs of steps it has no message of from ``first`` to its
    last message, or to ``end`` (the step a finished run ended on) where that is later, as
    sentences ('command: steps 19481-20480 missing (1000 steps)'). A run that failed ends
    where its messages do: what it never reached is not a gap."""
    out = []
    for key in keys:
        have = np.fromiter(present.get(key, ()), dtype=np.int64)
        last = max(int(have.max()) if len(have) else first - 1, -1 if end is None else end)
        held = np.zeros(max(0, last - first + 1), dtype=bool)
        held[have[(have >= first) & (have <= last)] - first] = True
        missing = np.flatnonzero(~held) + first
        for a, b in step_ranges(missing):
            out.append(f'{key}: step{"s" if b > a else ""} {a}{f"-{b}" if b > a else ""} '
                       f'missing ({b - a + 1} step{"s" if b > a else ""})')
    return out


def read_recording(path: Path | str, namespace: str = DEFAULT_NAMESPACE,
                   topic_names: dict[str, str] | None = None, dt: float | None = None,
                   progress: Callable[[float], None] | None = None,
                   required: Sequence[str] = ('desired', 'command', 'measurement'),
                   partial: bool = False) -> Recording:
    """Read a recording (or any bag with the contract's message types) into aligned arrays.

    ``topic_names`` maps the contract keys ('desired', 'command', 'measurement',
    'diagnostics') to the names used in that bag, for bags recorded elsewhere. ``dt`` is
    needed only if the bag does not carry it as custom data. ``progress`` is called with the
    fraction of messages read so far (for a progress bar on long bags). ``required`` are the
    contract keys that must have messages (identification needs only command and measurement).

    No silent gaps: a segment missing from the numbered sequence or unreadable, or a run of
    steps a loop topic has no message of (the desired motion is published every step; in
    lock step the command and the measurement too; a recording of this contract starts at
    step 0 and, where the NS reported its last step, ends there) is an error naming it,
    unless ``partial``: then what is readable is returned and ``gaps`` says what is not.
    Real-time runs may lack a step's command or measurement by design (counted and warned
    of in the report), so only their desired motion is checked for gaps.
    """
    paths = bag_paths(path)
    gaps = _segment_gaps(path, paths)
    try:
        return _read(path, paths, gaps, namespace, topic_names, dt, progress, required, partial)
    except _Damaged as exc:
        damaged = _unreadable(paths) if len(paths) > 1 else []
        if not damaged:
            raise RecordingError(f'cannot read {path}: {exc.__cause__}') from exc.__cause__
        gaps += [f'{p.name} cannot be read ({why})' for p, why in damaged]
        readable = [p for p in paths if p not in {d for d, _ in damaged}]
        if not partial or not readable:
            raise RecordingError(f'{path}: {"; ".join(gaps)}'
                                 + (PARTIAL_HINT if readable else '')) from exc.__cause__
        return _read(path, readable, gaps, namespace, topic_names, dt, progress, required,
                     partial)


class _Damaged(Exception):
    """A bag of the recording could not be read (the cause is rosbags' exception)."""


def _read(path: Path | str, paths: list[Path], gaps: list[str], namespace: str,
          topic_names: dict[str, str] | None, dt: float | None,
          progress: Callable[[float], None] | None, required: Sequence[str],
          partial: bool) -> Recording:
    custom = _custom_data(paths[0])
    given = dt
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise RecordingError(f'{path}: dt must be a positive number of seconds, got {dt}')
    names = json.loads(custom[CUSTOM_NAMES]) if CUSTOM_NAMES in custom else None
    wanted: dict[str, Topic] = {}
    for topic in RECORDED_TOPICS:
        name = (topic_names or {}).get(topic.key) or topic.name(namespace)
        wanted[name] = topic
    stamped: dict[str, list[tuple[int, tuple]]] = {t.key: [] for t in RECORDED_TOPICS}
    # what was read in place: per key, (stamps (N,), rows (N, arrays, width)) chunks
    laid: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {t.key: [] for t in RECORDED_TOPICS}
    structure_names: list[str] = []
    diagnostics: list[dict] = []
    # bag times (ns) of the messages, in the order of laid's chunks and stamped's entries
    laid_received: dict[str, list[np.ndarray]] = {t.key: [] for t in RECORDED_TOPICS}
    stamped_times: dict[str, list[int]] = {t.key: [] for t in RECORDED_TOPICS}
    try:
        with AnyReader(paths, default_typestore=TYPESTORE) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            for c in conns:
                if c.msgtype != wanted[c.topic].msgtype:
                    raise RecordingError(f'{path}: topic {c.topic} holds {c.msgtype}, expected '
                                         f'{wanted[c.topic].msgtype} (the {wanted[c.topic].key}'
                                         ' of the recording contract)')
            missing = set(required) - {wanted[c.topic].key for c in conns}
            if missing:
                named = ', '.join(f'the {t.key} topic {name}' for name, t in wanted.items()
                                  if t.key in missing)
                raise RecordingError(f'{path}: no messages on {named} (topics in the bag: '
                                     f'{sorted({c.topic for c in reader.connections})})')
            total = max(1, sum(c.msgcount for c in conns))
            every = max(1, total // 100)
            layouts: dict[int, FixedLayout | None] = {}
            laid_out: dict[int, list[bytes]] = {}   # the rest of a connection's messages
            laid_times: dict[int, list[int]] = {}   # and when they were received (bag ns)

            def decode(conn, raw: bytes, received: int) -> None:
                """One message, deserialized (a connection's first message learns its
                layout; the messages of no layout, and those not in it, come here)."""
                nonlocal names, structure_names
                topic = wanted[conn.topic]
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.id not in layouts and topic is not DIAGNOSTICS:
                    layouts[conn.id] = _layout(reader.deserialize(raw, conn.msgtype), topic.key)
                if topic is DIAGNOSTICS:
                    for st in msg.status:
                        diagnostics.append({'name': st.name, 'level': int(st.level),
                                            'message': st.message,
                                            'values': {kv.key: kv.value for kv in st.values}})
                    return
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                if topic is STRUCTURE:
                    structure_names = structure_names or list(msg.name)
                    stamped['structure'].append((stamp, _arrays(msg, 'structure')))
                    return
                msg_names = list(msg.joint_names if topic is DESIRED else msg.name)
                if names is None:
                    names = msg_names
                elif msg_names != names:
                    raise RecordingError(f'{conn.topic}: actuator names {msg_names} differ from '
                                         f'{names}')
                stamped[topic.key].append((stamp, _arrays(msg, topic.key)))
                stamped_times[topic.key].append(received)

            for count, (conn, received, raw) in enumerate(reader.messages(connections=conns),
                                                          1):
                if progress is not None and (count % every == 0 or count == total):
                    progress(count / total)
                if layouts.get(conn.id) is not None:   # read in place below, all at once
                    laid_out.setdefault(conn.id, []).append(raw)
                    laid_times.setdefault(conn.id, []).append(received)
                else:
                    decode(conn, raw, received)
            by_id = {c.id: c for c in conns}
            for conn_id, raws in laid_out.items():
                stamps, values, others = layouts[conn_id].read_many(raws)
                key = wanted[by_id[conn_id].topic].key
                laid[key].append((stamps, values))
                laid_received[key].append(np.delete(np.asarray(laid_times[conn_id]), others))
                for i in others:   # the layout of its first message, names too, or not read
                    decode(by_id[conn_id], raws[i], laid_times[conn_id][i])
    except RecordingError:
        raise
    except Exception as exc:  # rosbags raises several unrelated types for damaged bags
        raise _Damaged() from exc
    stamps = {key: np.concatenate([c[0] for c in laid[key]]
                                  + [np.array([t for t, _ in stamped[key]], dtype=np.int64)])
              for key in stamped}
    loop = [k for k in ('command', 'measurement', 'desired') if len(stamps[k])]
    if not loop:
        raise RecordingError(f'{path}: the bag holds no loop messages')
    spacing = stamp_spacing(stamps[loop[0]])
    if given is not None:
        dt = given
        source = 'the given dt'
    elif CUSTOM_DT in custom:
        dt = float(custom[CUSTOM_DT])
        source = f'its {CUSTOM_DT}'
    elif spacing is None:
        raise RecordingError(f'{path}: one message per topic and no {CUSTOM_DT} in the bag '
                             'metadata: pass dt')
    else:
        dt, source = spacing, None
    dt_source = source.replace('its ', 'the bag\'s ') if source else \
        f'the stamps of {loop[0]} (no {CUSTOM_DT} in the bag)'
    if spacing is not None and source is not None and abs(spacing / dt - 1) > 0.01:
        raise RecordingError(f'{path}: {source} = {dt:g} s contradicts the stamps, which are '
                             f'{spacing:g} s apart on {loop[0]} (median spacing); '
                             + ('omit dt to take it from the stamps' if given is not None
                                else 'pass the right dt'))
    # a bag of this contract stamps step k at k dt; another lab's clock starts anywhere
    # (the first message read of each loop topic is one deserialized: stamped's first)
    origin = 0 if CUSTOM_DT in custom else min(stamped[k][0][0] for k in loop)
    steps_of = {key: nanoseconds_to_steps(value - origin, dt) for key, value in stamps.items()}
    # this contract's recordings carry their run configuration: read once, for its last
    # step and its mode
    run_config = _run_config(custom)
    configured = _configured_last_step(run_config) if CUSTOM_DT in custom else None
    # this contract's stamps are its steps' to the nanosecond: any other is another clock's
    off_grid = {key: np.abs(stamps[key] - steps_to_nanoseconds(steps_of[key], dt))
                > STAMP_TOLERANCE_NS for key in loop} if CUSTOM_DT in custom else {}
    inside, stray = _within_the_run(steps_of, CUSTOM_DT in custom, configured, stamps,
                                    off_grid)
    gaps = gaps + stray
    for key, off in off_grid.items():  # placed at no step (table, received_at)
        steps_of[key][off] = _NO_STEP
    present = np.unique(np.concatenate([inside[k] for k in ('desired', 'command',
                                                            'measurement')]))
    if not len(present):
        raise RecordingError(f'{path}: the bag holds no loop messages')
    first, last = (0 if CUSTOM_DT in custom else int(present[0])), int(present[-1])
    end, lost_end = _run_end(diagnostics, _configured_last_step(run_config), last)
    gaps = gaps + lost_end
    last = max(last, end or 0)
    realtime = run_config.get('mode') == 'realtime'
    checked = ('desired',) if realtime else ('desired', 'command', 'measurement')
    gaps = gaps + step_gaps({k: np.unique(v) for k, v in inside.items()}, first, end,
                            [k for k in checked if len(stamps[k])])
    together = [np.unique(inside[k]) for k in required if len(stamps[k])]
    if partial and together and not len(functools.reduce(np.intersect1d, together)):
        raise RecordingError(f'{path}: no step holds a message of each of {list(required)}, '
                             f'so there is nothing to score even in part: '
                             + '; '.join(gaps[:3]))
    if gaps and not partial:
        raise RecordingError(f'{path}: {"; ".join(gaps[:6])}'
                             + (f'; and {len(gaps) - 6} more gaps' if len(gaps) > 6 else '')
                             + PARTIAL_HINT)
    steps = np.arange(first, last + 1)
    n, m = len(steps), len(names)

    def table(key: str, index: int, width: int = m) -> np.ndarray:
        """(steps, width) of array ``index`` of ``key``'s messages, NaN where none; a
        later message of a step over an earlier one (the in-place ones first)."""
        out = np.full((n, width), np.nan)
        done = 0
        for chunk_stamps, values in laid[key]:
            at = steps_of[key][done:done + len(chunk_stamps)] - steps[0]
            done += len(chunk_stamps)
            inside = (at >= 0) & (at < n)
            if values.shape[2] == width:
                out[at[inside]] = values[inside, index]
        for step, (_, values) in zip(steps_of[key][done:], stamped[key]):
            if len(values[index]) and steps[0] <= step <= steps[-1]:
                out[step - steps[0]] = values[index]
        return out

    received = {key: np.concatenate(laid_received[key]
                                    + [np.array(stamped_times[key], dtype=np.int64)])
                for key in (t.key for t in LOOP_TOPICS) if len(stamps[key])}
    t0 = min(int(r.min()) for r in received.values())

    def received_at(key: str) -> np.ndarray:
        """(steps,) s from t0 at which each step's message of ``key`` was received, NaN where
        none (a later message of a step over an earlier one, as :func:`table`)."""
        out = np.full(n, np.nan)
        at = steps_of[key] - steps[0]
        inside = (at >= 0) & (at < n)
        out[at[inside]] = (received[key][inside] - t0) * 1e-9
        return out

    has_structure, has_truth = bool(len(stamps['structure'])), bool(len(stamps['truth']))
    return Recording(dt=dt, names=names, steps=steps, desired_position=table('desired', 0),
                     desired_velocity=table('desired', 1), desired_acceleration=table('desired', 2),
                     command=table('command', 0), measured_position=table('measurement', 0),
                     measured_force=table('measurement', 1), diagnostics=diagnostics,
                     structure_names=structure_names,
                     structure_position=table('structure', 0, len(structure_names))
                     if has_structure else None,
                     structure_velocity=table('structure', 1, len(structure_names))
                     if has_structure else None,
                     true_position=table('truth', 0) if has_truth else None,
                     true_force=table('truth', 1) if has_truth else None,
                     metadata={k: v for k, v in custom.items()
                               if k not in (CUSTOM_DT, CUSTOM_NAMES)}, gaps=gaps,
                     dt_source=dt_source, received={k: received_at(k) for k in received})


#: the step of a message placed at none (a value no table index reaches)
_NO_STEP = np.iinfo(np.int64).min // 4


def _within_the_run(steps_of: dict[str, np.ndarray], ours: bool, configured: int | None,
                    stamps: dict[str, np.ndarray], off_grid: dict[str, np.ndarray]
                    ) -> tuple[dict[str, np.ndarray], list[str]]:
    """Per topic, the steps of its messages within the run, and a sentence per topic with
    messages far outside it or stamped between its steps (``off_grid``, per topic: stamped
    by another clock than the loop's: a driver's own, or a controller's from zero).

    The run is the steps of the topic that paces it (the NS's desired motion, else the
    command): from 0 (``ours``: this contract's recordings; another lab's from its first
    message) to its last message or the recorded configuration's last step (``configured``),
    give or take a hundredth of it (at least 16 steps: another clock's answers a step late
    are still the run's)."""
    on_grid = {key: steps[~off_grid[key]] if key in off_grid else steps
               for key, steps in steps_of.items()}
    reference = next((k for k in ('desired', 'command', 'measurement') if len(on_grid[k])),
                     None)
    if reference is None:
        return on_grid, []
    lo = 0 if ours else int(on_grid[reference].min())
    hi = max(int(on_grid[reference].max()), configured or 0)
    margin = max(16, (hi - lo) // 100)
    inside, stray = {}, []
    for key, steps in steps_of.items():
        far = (steps < lo - margin) | (steps > hi + margin)  # said as such, not as off grid
        odd = off_grid.get(key, np.zeros(len(steps), dtype=bool)) & ~far
        if odd.any():
            first = int(np.flatnonzero(odd)[0])
            stray.append(f'{key}: {int(odd.sum())} of {len(steps)} messages stamped between '
                         f'the steps, the first at {stamps[key][first] * 1e-9:.9f} s (near step '
                         f'{int(steps[first])}): stamped by another clock than the loop\'s (the '
                         'contract stamps the answer to step k with the stamp of step k, k dt, '
                         'to the nanosecond)')
        inside[key] = steps[~far & ~odd]
        if far.any():
            stray.append(f'{key}: {int(far.sum())} of {len(steps)} messages stamped outside '
                         f'the run (steps {lo}-{hi}), at steps {int(steps[far].min())}-'
                         f'{int(steps[far].max())}: stamped by another clock than the '
                         f'{reference} topic\'s (the contract stamps the answer to step k '
                         'with the stamp of step k, k dt)')
    return inside, stray


#: what every gap error ends with
PARTIAL_HINT = ('. Nothing was evaluated: find what is missing, or score what is there with a '
                'warning (rths evaluate --partial)')


def _run_config(custom: dict[str, str]) -> dict:
    """The recording's run configuration as plain values ({} if it has none, or none readable:
    what it says is checked where it is used)."""
    try:
        values = yaml.safe_load(custom.get(CUSTOM_RUN_CONFIG, '')) or {}
    except yaml.YAMLError:
        return {}
    return values if isinstance(values, dict) else {}


def _configured_last_step(values: dict) -> int | None:
    """The last step of the run a recording's configuration (:func:`_run_config`) describes
    (steps 0..N, N = duration / dt), or None if it does not say."""
    try:
        duration, dt = float(values['duration']), float(values['dt'])
    except (KeyError, TypeError, ValueError):
        return None
    if not (np.isfinite(duration) and np.isfinite(dt) and dt > 0 and duration >= 0):
        return None
    return int(round(duration / dt))


def _run_end(diagnostics: list[dict], configured: int | None, last: int
             ) -> tuple[int | None, list[str]]:
    """The step the run ended on, if known, and why the recording's end is missing, if it is.

    The NS reports the end of a run on diagnostics (``state`` finished or failed, its
    ``last_step``): a finished run ends there; a failed one where its messages do (what it
    never reached is not a gap). A recording of this toolkit whose end report is missing, and
    whose messages stop before the step its configuration ends on, has lost its end (the last
    segment, or the run was stopped before the NS could report): its configured last step is
    the end (``configured``), so the steps after its last message are gaps."""
    ends = [d['values'] for d in diagnostics if d['name'].endswith('numerical_substructure')
            and d['values'].get('state') in END_STATES]
    if ends:
        end = ends[-1]
        if end['state'] == 'finished' and 'last_step' in end:
            return int(end['last_step']), []
        return None, []
    if configured is None or last >= configured:
        return None, []
    return configured, [f'the recording ends at step {last} with no end-of-run report of the '
                        f'NS, where its run configuration ends at step {configured} (the last '
                        'segment is lost, or the run was stopped before its end)']


def stamp_spacing(stamps_ns: Sequence[int]) -> float | None:
    """s: the loop period of a topic's stamps (None for fewer than two distinct ones): the
    median spacing, refined by a least-squares line through the stamps against their step
    numbers at that spacing (a lab's clock jitters; a missed message leaves a gap, not a
    shorter period)."""
    distinct = np.unique(np.asarray(stamps_ns, dtype=np.int64))
    if len(distinct) < 2:
        return None
    relative = (distinct - distinct[0]).astype(float)
    period = float(np.median(np.diff(relative)))
    # the fit grows 16-fold at a time, so that the period's error never adds up to half a
    # step over the stamps it numbers
    n = 64
    while True:
        steps = np.round(relative[:n] / period)
        if steps[-1] > 0:
            period = float(np.polyfit(steps, relative[:n], 1)[0])
        if n >= len(relative):
            return period * 1e-9
        n *= 16


#: steps whose messages write_recording lays out at once
WRITE_BLOCK = 8192


def write_recording(rec: Recording, path: Path | str, storage: str = 'sqlite3',
                    namespace: str = DEFAULT_NAMESPACE) -> Path:
    """Write ``rec`` as a one-segment recording of the contract's schema (what the recorder
    writes), so offline runs are read, reported and identified like ROS ones. Bag times are
    the step stamps."""
    path = Path(path)
    if path.exists() and any(path.iterdir()):
        raise RecordingError(f'{path} exists and is not empty; a recording never overwrites '
                             'another')
    path.mkdir(parents=True, exist_ok=True)
    t = TYPESTORE.types
    Header, Time = t['std_msgs/msg/Header'], t['builtin_interfaces/msg/Time']
    Duration = t['builtin_interfaces/msg/Duration']
    JointState, JointTrajectory = t['sensor_msgs/msg/JointState'], \
        t['trajectory_msgs/msg/JointTrajectory']
    Point = t['trajectory_msgs/msg/JointTrajectoryPoint']
    empty = np.zeros(0)
    m = len(rec.names)

    def header() -> object:
        return Header(stamp=Time(sec=0, nanosec=0), frame_id='')

    def joint_state(names: Sequence[str]) -> object:
        return JointState(header=header(), name=list(names), position=empty, velocity=empty,
                          effort=empty)

    # per topic: a message of the recording's layout (arrays filled per step) and its rows
    topics = [(DESIRED, JointTrajectory(header=header(), joint_names=list(rec.names), points=[
                  Point(positions=empty, velocities=empty, accelerations=empty, effort=empty,
                        time_from_start=Duration(sec=0, nanosec=0))]),
               (rec.desired_position, rec.desired_velocity, rec.desired_acceleration)),
              (COMMAND, joint_state(rec.names), (rec.command,)),
              (MEASUREMENT, joint_state(rec.names), (rec.measured_position, rec.measured_force))]
    if rec.structure_position is not None:
        topics.append((STRUCTURE, joint_state(rec.structure_names),
                       (rec.structure_position, rec.structure_velocity)))
    if rec.true_position is not None:
        topics.append((TRUTH, joint_state(rec.names), (rec.true_position, rec.true_force)))
    writer, conns = open_segment(path / 'segment_0000', storage, rec.dt, rec.names,
                                 [(tp.name(namespace), tp.msgtype) for tp in RECORDED_TOPICS],
                                 rec.metadata)
    try:
        layouts = []
        for topic, template, arrays in topics:
            width = arrays[0].shape[1] if arrays[0].ndim == 2 else m
            _fill(template, topic.key, np.zeros((len(arrays), width)))
            layout = _layout(template, topic.key)
            if layout is None:
                raise RecordingError(f'{path}: cannot lay out {topic.key} messages of width '
                                     f'{width}')
            layouts.append((conns[topic.name(namespace)], layout, np.stack(arrays, axis=1)))
        stamps = steps_to_nanoseconds(rec.steps, rec.dt)
        ns = 0
        for start in range(0, len(stamps), WRITE_BLOCK):  # laid out a block at a time
            block = slice(start, start + WRITE_BLOCK)
            messages = [(conn, layout.write_many(stamps[block], values[block]))
                        for conn, layout, values in layouts]
            for i, ns in enumerate(stamps[block].tolist()):
                for conn, raws in messages:
                    writer.write(conn, ns, raws[i])
        last = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                      frame_id='')
        Status, KeyValue = t['diagnostic_msgs/msg/DiagnosticStatus'], \
            t['diagnostic_msgs/msg/KeyValue']
        for d in rec.diagnostics:  # after the loop, stamped with the last step
            status = Status(level=d['level'], name=d['name'], message=d['message'],
                            hardware_id='rths',
                            values=[KeyValue(key=k, value=str(v)) for k, v in d['values'].items()])
            writer.write(conns[DIAGNOSTICS.name(namespace)], ns, TYPESTORE.serialize_cdr(
                t['diagnostic_msgs/msg/DiagnosticArray'](header=last, status=[status]),
                DIAGNOSTICS.msgtype))
    finally:
        writer.close()
    return path
