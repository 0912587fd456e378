"""Serialized (CDR) loop messages whose layout is fixed for a run.

Within one run a loop message changes only in its header stamp and its float64 arrays: the
actuator names, the frame id and every array length stay put, and so does every byte
offset of the serialized message. Converting between a message object and its CDR bytes is
much of what rclpy spends on a publish or a take (``benchmarks/loop_rate.py`` measures a
ring forwarding serialized messages against one forwarding message objects), so the loop
nodes publish and take the bytes and :class:`FixedLayout` writes and reads them in place.

The offsets of the stamp and the arrays are not worked out by hand: a template message with
marker values is serialized by the middleware's own serializer (``rclpy.serialization``) and
the markers are located; the result is checked both ways against that serializer before it
is used. The serializer is a :class:`CdrCodec`: rclpy's for the nodes (the default), rosbags'
for the recordings (:mod:`rths_msgs_py.bag` writes and reads a bag's loop messages in place).
What must match for those offsets to hold is every byte of the template but the stamp, the
arrays and the alignment padding (which the serializer leaves uninitialized, so it differs
from message to message); the padding is found by walking the template along its field types
with the CDR alignment rule. A received message is read in place only if all those bytes
equal the template's (encapsulation, frame id, names, lengths); any other layout, from
another publisher or another RMW, is deserialized normally (:meth:`FixedLayout.read` returns
None).
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

_STAMP = struct.Struct('<iI')
# Marker values, chosen so that their bytes cannot occur in the ASCII names or in lengths.
_MARK_SEC, _MARK_NANOSEC = 0x5A3C5A3C, 0x3A5C3A5C
_MARK_BASE = -1.2345678912345678e300


@dataclass(frozen=True)
class CdrCodec:
    """A serializer of one kind of message objects: ``serialize(msg)`` gives its CDR bytes
    (content first; bytes past it are cut), ``deserialize(raw, like)`` a message of ``like``'s
    type, ``fields(msg)`` its (ROS field type, value) pairs in order (``double``,
    ``string``, ``sequence<double>``, ``pkg/Msg`` ...), ``equal`` compares two messages."""

    serialize: Callable[[object], bytes]
    deserialize: Callable[[bytes, object], object]
    fields: Callable[[object], list[tuple[str, object]]]
    equal: Callable[[object, object], bool]


def rclpy_codec() -> CdrCodec:
    """rclpy's serializer (the middleware's own: what a node publishes and takes)."""
    from rclpy.serialization import deserialize_message, serialize_message
    return CdrCodec(serialize_message, lambda raw, like: deserialize_message(raw, type(like)),
                    lambda msg: [(kind, getattr(msg, name))
                                 for name, kind in msg.get_fields_and_field_types().items()],
                    lambda a, b: a == b)


class FixedLayout:
    """CDR bytes of a message type of which only the stamp and ``rows`` float64 arrays of
    ``width`` values each change.

    ``fill(msg, values)`` puts the rows of ``values`` (shape ``(rows, width)``) into a message
    that already holds everything else (names, frame id); ``extract(msg)`` returns them. Both
    are used only here, to build and check the layout, never per step; ``template`` is
    overwritten by them. ``codec``: the serializer (default rclpy's).
    """

    def __init__(self, template: object, rows: int, width: int,
                 fill: Callable[[object, np.ndarray], None],
                 extract: Callable[[object], Sequence[Sequence[float]]],
                 codec: CdrCodec | None = None) -> None:
        self.msgtype = type(template)
        self.codec = codec = codec or rclpy_codec()
        self.shape = (rows, width)
        marks = _MARK_BASE * (1.0 + np.arange(rows * width).reshape(rows, width) * 2.0 ** -40)
        fill(template, marks)
        template.header.stamp.sec, template.header.stamp.nanosec = _MARK_SEC, _MARK_NANOSEC
        raw = bytes(codec.serialize(template))
        self._stamp_at = _find_once(raw, _STAMP.pack(_MARK_SEC, _MARK_NANOSEC), 'stamp')
        starts = [_find_once(raw, row.astype('<f8').tobytes(), f'array {i}')
                  for i, row in enumerate(marks)]
        # CDR aligns float64 to 8 bytes from a common origin: then all arrays are rows of one
        # float64 view of the buffer.
        self._origin = starts[0] % 8
        if any((s - self._origin) % 8 for s in starts):
            raise ValueError(f'{self.msgtype.__name__}: float64 arrays not on one 8-byte grid '
                             f'(offsets {starts}); this serialization is not supported')
        self._index = np.array([(s - self._origin) // 8 + np.arange(width) for s in starts])
        padding, end = _cdr_padding(template, codec.fields)
        self._end = end
        self._count = (end - self._origin) // 8
        significant = np.zeros(len(raw), bool)
        significant[:end] = True
        significant[padding] = False
        significant[self._stamp_at:self._stamp_at + _STAMP.size] = False
        for s in starts:
            significant[s:s + 8 * width] = False
        # runs of bytes that must match, as (begin, end, expected bytes)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], significant.astype(np.int8), [0]))))
        self._fixed = [(int(b), int(e), raw[b:e]) for b, e in zip(edges[::2], edges[1::2])]
        zeroed = bytearray(raw)
        for i in padding:
            zeroed[i] = 0
        if not codec.equal(codec.deserialize(bytes(zeroed), template),
                           codec.deserialize(raw, template)):
            raise ValueError(f'{self.msgtype.__name__}: the alignment padding found is not '
                             'padding; this serialization is not supported')
        # rclpy's serialize_message appends 8 bytes past the content (its size estimate); a
        # publisher sends the content only, and rosbags refuses anything longer
        self._buffer = bytearray(raw[:end])
        self._values = np.frombuffer(self._buffer, '<f8', self._count, self._origin)
        self._check(fill, extract, template)

    def _check(self, fill: Callable, extract: Callable, template: object) -> None:
        """Both ways against the codec's serializer, with values unlike the markers."""
        values = np.arange(1.0, 1.0 + self.shape[0] * self.shape[1]).reshape(self.shape) / 7.0
        back = self.codec.deserialize(self.write(123_456, 789, values), template)
        fill(template, values)
        template.header.stamp.sec, template.header.stamp.nanosec = 123_456, 789
        read = self.read(bytes(self.codec.serialize(template)))
        if (back.header.stamp.sec, back.header.stamp.nanosec) != (123_456, 789) or \
                not np.array_equal(np.array(extract(back), dtype=float), values) or \
                read is None or read[0] != (123_456, 789) or not np.array_equal(read[1], values):
            raise ValueError(f'{self.msgtype.__name__}: the serialized layout does not read '
                             'back; this serialization is not supported')

    def write(self, sec: int, nanosec: int, values: np.ndarray) -> bytes:
        """The message's CDR bytes with this stamp and these rows (shape ``(rows, width)``)."""
        _STAMP.pack_into(self._buffer, self._stamp_at, sec, nanosec)
        self._values[self._index] = values
        return bytes(self._buffer)

    def write_many(self, stamps_ns: np.ndarray, values: np.ndarray) -> list[bytes]:
        """:meth:`write` of many messages at once: stamps in ns (N,), rows (N, rows,
        width); the same bytes, message by message."""
        n = len(stamps_ns)
        data = np.tile(np.frombuffer(bytes(self._buffer), np.uint8), (n, 1))
        floats = np.tile(self._values, (n, 1))
        floats[:, self._index] = values
        data[:, self._origin:self._origin + 8 * self._count] = \
            floats.astype('<f8').view(np.uint8).reshape(n, -1)
        # after the floats: their grid may cover the stamp's bytes
        sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64), 1_000_000_000)
        at = self._stamp_at
        data[:, at:at + 4] = sec.astype('<i4').view(np.uint8).reshape(n, 4)
        data[:, at + 4:at + 8] = nanosec.astype('<u4').view(np.uint8).reshape(n, 4)
        return [row.tobytes() for row in data]

    def read(self, raw: bytes) -> tuple[tuple[int, int], np.ndarray] | None:
        """``((sec, nanosec), rows)`` of a message in this layout (``rows`` a new array), or
        None if ``raw`` is laid out otherwise."""
        if len(raw) < self._end:
            return None
        for begin, end, expected in self._fixed:
            if raw[begin:end] != expected:
                return None
        values = np.frombuffer(raw, '<f8', self._count, self._origin)[self._index]
        return _STAMP.unpack_from(raw, self._stamp_at), values

    def read_many(self, raws: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`read` of every message at once: (stamps in ns (N,) int64, rows (N, rows,
        width)) of those in this layout, in order, and the indices of the others."""
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
        fits = np.zeros(len(raws), dtype=bool)
        stamps = np.zeros(len(raws), dtype=np.int64)
        values = np.zeros((len(raws),) + self.shape)
        for length in np.unique(lengths[lengths >= self._end]):
            which = np.flatnonzero(lengths == length)
            data = np.frombuffer(b''.join([raws[i] for i in which]), np.uint8)
            data = data.reshape(len(which), int(length))
            same = np.ones(len(which), dtype=bool)
            for begin, end, expected in self._fixed:
                same &= (data[:, begin:end] == np.frombuffer(expected, np.uint8)).all(axis=1)
            which, data = which[same], data[same]
            fits[which] = True
            at = self._stamp_at
            sec = np.ascontiguousarray(data[:, at:at + 4]).view('<i4')[:, 0]
            nanosec = np.ascontiguousarray(data[:, at + 4:at + 8]).view('<u4')[:, 0]
            stamps[which] = sec.astype(np.int64) * 1_000_000_000 + nanosec
            floats = np.ascontiguousarray(data[:, self._origin:self._origin + 8 * self._count])
            values[which] = floats.view('<f8')[:, self._index]
        return stamps[fits], values[fits], np.flatnonzero(~fits)


_CDR_SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2,
              'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8,
              'double': 8}
_CDR_HEADER = 4  # encapsulation; alignment counts from its end


def _cdr_padding(msg: object, fields: Callable[[object], list[tuple[str, object]]]
                 ) -> tuple[list[int], int]:
    """Byte offsets of the alignment padding in ``msg``'s CDR (XCDR1: every primitive aligned
    to its size; strings and sequences led by a uint32 length), and the end of its content;
    ``fields(m)``: a message's (field type, value) pairs."""
    padding: list[int] = []
    pos = 0

    def align(size: int) -> None:
        nonlocal pos
        while pos % size:
            padding.append(_CDR_HEADER + pos)
            pos += 1

    def field(kind: str, value: object) -> None:
        nonlocal pos
        if kind in _CDR_SIZES:
            align(_CDR_SIZES[kind])
            pos += _CDR_SIZES[kind]
        elif kind == 'string':
            align(4)
            pos += 4 + len(value.encode()) + 1
        elif kind.startswith('sequence<') and '<=' not in kind:
            align(4)
            pos += 4
            for element in value:
                field(kind[len('sequence<'):-1], element)
        elif '/' in kind:
            message(value)
        else:
            raise ValueError(f'field type {kind} is not supported in a fixed layout')

    def message(m: object) -> None:
        for kind, value in fields(m):
            field(kind, value)

    message(msg)
    return padding, _CDR_HEADER + pos


def _find_once(raw: bytes, pattern: bytes, what: str) -> int:
    at = raw.find(pattern)
    if at < 0 or raw.find(pattern, at + 1) >= 0:
        raise ValueError(f'cannot locate the {what} in the serialized template')
    return at
