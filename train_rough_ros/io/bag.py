"""rosbag2 bags on MCAP: writing runs block by block, reading axle-box Imu and Odometry series.

A bag is a directory with ``metadata.yaml`` (rosbag2 version 9, Jazzy) and one or more
``.mcap`` files (profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``,
zstd chunks by default), split like ``ros2 bag record --max-bag-duration/--max-bag-size``:
each file complete with its own schemas, channels, chunk and message indexes and summary.
:class:`BagWriter` packs the message records with a compiled loop (no per-message Python).
Reading goes through :class:`~train_rough_ros.io.mcap_stream.BagStream`; :func:`read_bag`
gathers its batches into whole series for the tools that want them in memory.
"""
from dataclasses import dataclass, field
from pathlib import Path
import struct
from typing import Callable, Dict, List, Optional, Sequence, Tuple
import zlib

import numpy as np
import yaml

from ..errors import UserError
from ..jit import njit
from .mcap_stream import (BagStream, CHUNK_HEAD, IMU_TYPE, MAGIC, MESSAGE_DATA_AT, ODOM_TYPE,
                          OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX, OP_DATA_END, OP_FOOTER,
                          OP_HEADER, OP_MESSAGE, OP_MESSAGE_INDEX, OP_SCHEMA, OP_STATISTICS,
                          OP_SUMMARY_OFFSET, RECORD_HEAD)

__all__ = ['BagContents', 'BagWriter', 'IMU_TYPE', 'ImuSeries', 'ODOM_TYPE', 'OdomSeries',
           'TopicData', 'imu_topic', 'read_bag', 'write_bag']

DEFAULT_CHUNK_BYTES = 4 * 1024 * 1024       # rosbag2's MCAP default, and what we wrote before
_WINDOW_NS = 10_000_000_000                 # write_bag hands the writer 10 s at a time
DEFAULT_PENDING_BYTES = 256 * 1024 * 1024   # queued beyond this, messages are written anyway


def imu_topic(sensor_name: str) -> str:
    """Bag topic of an axle-box sensor (REP 145 name)."""
    return f'/{sensor_name}/imu/data_raw'


@dataclass
class TopicData:
    """One topic to write: type, stamps and messages ((n, itemsize) uint8, or a list of bytes)."""

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    raw: np.ndarray


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _text(value: str) -> bytes:
    data = value.encode()
    return struct.pack('<I', len(data)) + data


def _record(opcode: int, body: bytes) -> bytes:
    return RECORD_HEAD.pack(opcode, len(body)) + body


def _u16_u64_map(entries: Dict[int, int]) -> bytes:
    pairs = b''.join(struct.pack('<HQ', k, v) for k, v in sorted(entries.items()))
    return struct.pack('<I', len(pairs)) + pairs


@njit(cache=True, nogil=True)
def _put(out, at, value, size):
    for i in range(size):
        out[at + i] = (value >> (8 * i)) & 0xFF


@njit(cache=True, nogil=True)
def _pack_messages(src, offsets, sizes, channels, sequences, log_ns, out, record_at):
    """Write MCAP Message records (publish time = log time) for ``src``'s messages into ``out``.

    ``record_at`` receives each record's offset in ``out``.
    """
    p = 0
    for k in range(offsets.shape[0]):
        size = sizes[k]
        record_at[k] = p
        out[p] = OP_MESSAGE
        _put(out, p + 1, size + 22, 8)
        _put(out, p + 9, channels[k], 2)
        _put(out, p + 11, sequences[k], 4)
        _put(out, p + 15, log_ns[k], 8)
        _put(out, p + 23, log_ns[k], 8)
        out[p + MESSAGE_DATA_AT:p + MESSAGE_DATA_AT + size] = src[offsets[k]:offsets[k] + size]
        p += MESSAGE_DATA_AT + size
    return p


@dataclass
class _Block:
    """Messages of one topic waiting to be written, sorted by stamp, bytes in that order."""

    channel: int
    stamp_ns: np.ndarray
    buf: np.ndarray
    offsets: np.ndarray
    sizes: np.ndarray


@dataclass
class _Topic:
    topic: str
    msgtype: str
    channel: int
    schema: int
    latest_ns: int = -1
    count: int = 0


@dataclass
class _Packed:
    """Message records ready for chunks: bytes, and per message channel, log time, offset."""

    records: np.ndarray
    channels: np.ndarray
    log_ns: np.ndarray
    record_at: np.ndarray

    def cut(self, n: int) -> Tuple['_Packed', '_Packed']:
        """Split after the first ``n`` messages: ``(first, rest)``."""
        at = int(self.record_at[n]) if n < len(self.record_at) else len(self.records)
        return (_Packed(self.records[:at], self.channels[:n], self.log_ns[:n],
                        self.record_at[:n]),
                _Packed(self.records[at:], self.channels[n:], self.log_ns[n:],
                        self.record_at[n:] - at))


def _joined(parts: List[_Packed]) -> _Packed:
    if len(parts) == 1:
        return parts[0]
    starts = np.cumsum([0] + [len(p.records) for p in parts[:-1]])
    return _Packed(np.concatenate([p.records for p in parts]),
                   np.concatenate([p.channels for p in parts]),
                   np.concatenate([p.log_ns for p in parts]),
                   np.concatenate([p.record_at + s for p, s in zip(parts, starts)]))


class _McapFile:
    """One ``.mcap`` file being written: data section, then summary and footer on close."""

    def __init__(self, path: Path, compression: str):
        self.path, self.compression = path, compression
        self.stream = open(path, 'wb')
        self.crc = 0
        self.at = 0
        self.schemas: Dict[int, bytes] = {}
        self.channels: Dict[int, bytes] = {}
        self.chunk_indexes: List[bytes] = []
        self.counts: Dict[int, int] = {}
        self.first_ns: Optional[int] = None
        self.last_ns = 0
        self._write(MAGIC + _record(OP_HEADER, _text('ros2') + _text('train_rough_ros')))
        if compression == 'zstd':
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=3).compress
        elif compression == 'lz4':
            import lz4.frame
            self._compress = lz4.frame.compress
        else:
            self._compress = bytes

    def _write(self, data) -> None:
        self.stream.write(data)
        self.crc = zlib.crc32(data, self.crc)
        self.at += len(data)

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self.counts.values())

    def define(self, schema_id: int, schema: bytes, channel_id: int, channel: bytes) -> None:
        """Write a Schema and Channel record unless this file has them."""
        if schema_id not in self.schemas:
            self.schemas[schema_id] = schema
            self._write(schema)
        if channel_id not in self.channels:
            self.channels[channel_id] = channel
            self._write(channel)

    def chunk(self, packed: _Packed) -> None:
        """Write one Chunk record, its Message Index records, and remember its Chunk Index."""
        data = packed.records
        start_ns, end_ns = int(packed.log_ns.min()), int(packed.log_ns.max())
        compressed = self._compress(data)
        body = (CHUNK_HEAD.pack(start_ns, end_ns, len(data), zlib.crc32(data))
                + _text(self.compression) + struct.pack('<Q', len(compressed)))
        chunk_at = self.at
        self._write(RECORD_HEAD.pack(OP_CHUNK, len(body) + len(compressed)) + body)
        self._write(compressed)
        chunk_length = self.at - chunk_at
        index_offsets, indexes = {}, []
        for channel in np.unique(packed.channels).tolist():
            mine = packed.channels == channel
            entries = np.column_stack([packed.log_ns[mine], packed.record_at[mine]])
            entries = entries[np.argsort(entries[:, 0], kind='stable')].astype('<u8')
            index_offsets[channel] = self.at + sum(len(r) for r in indexes)
            indexes.append(_record(OP_MESSAGE_INDEX, struct.pack('<HI', channel, entries.nbytes)
                                   + entries.tobytes()))
            self.counts[channel] = self.counts.get(channel, 0) + int(mine.sum())
        index_bytes = b''.join(indexes)
        self._write(index_bytes)
        self.chunk_indexes.append(_record(OP_CHUNK_INDEX, struct.pack(
            '<QQQQ', start_ns, end_ns, chunk_at, chunk_length) + _u16_u64_map(index_offsets)
            + struct.pack('<Q', len(index_bytes)) + _text(self.compression)
            + struct.pack('<QQ', len(compressed), len(data))))
        self.first_ns = start_ns if self.first_ns is None else min(self.first_ns, start_ns)
        self.last_ns = max(self.last_ns, end_ns)

    def close(self) -> None:
        """Write DataEnd, the summary (schemas, channels, statistics, chunk indexes), footer."""
        self._write(_record(OP_DATA_END, struct.pack('<I', self.crc)))
        summary_start = self.at
        statistics = _record(OP_STATISTICS, struct.pack(
            '<QHIIIIQQ', self.message_count, len(self.schemas), len(self.channels), 0, 0,
            len(self.chunk_indexes), self.first_ns or 0, self.last_ns)
            + _u16_u64_map(self.counts))
        groups = [(OP_SCHEMA, b''.join(self.schemas.values())),
                  (OP_CHANNEL, b''.join(self.channels.values())),
                  (OP_STATISTICS, statistics), (OP_CHUNK_INDEX, b''.join(self.chunk_indexes))]
        summary, offsets, at = b'', b'', summary_start
        for opcode, group in groups:
            if group:
                offsets += _record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', opcode, at,
                                                                  len(group)))
                summary += group
                at += len(group)
        summary += offsets
        footer = RECORD_HEAD.pack(OP_FOOTER, 20) + struct.pack('<QQ', summary_start, at)
        self._write(summary + footer + struct.pack('<I', zlib.crc32(summary + footer)) + MAGIC)
        self.stream.close()


class BagWriter:
    """Write a rosbag2 MCAP bag block by block, split into files like ``ros2 bag record``.

    :meth:`add` queues one topic's messages; messages of all topics are written interleaved
    by stamp (ties in the order the topics were first added). A message is written once
    every topic has been given messages up to its stamp: when a topic comes round again in
    :meth:`add`, or when :meth:`write_until` says so; if more than ``max_pending_bytes``
    wait (a topic that went quiet), they are written anyway. Files are split at
    ``max_file_duration_s`` of log time (at the message, as rosbag2 does) or after the chunk
    that brings a file past ``max_file_bytes``. :meth:`close` finishes the last file and
    writes ``metadata.yaml`` listing all files, with ``custom_data`` (strings; e.g. the
    :mod:`~train_rough_ros.io.sensor_description`). Memory holds only what waits to be written.
    """

    def __init__(self, bag_dir, compression: str = 'zstd', chunk_size: int = DEFAULT_CHUNK_BYTES,
                 max_file_duration_s: Optional[float] = None,
                 max_file_bytes: Optional[int] = None,
                 max_pending_bytes: Optional[int] = None,
                 custom_data: Optional[Dict[str, str]] = None):
        if compression not in ('zstd', 'lz4', 'none', ''):
            raise UserError(f'unknown chunk compression {compression!r}: zstd, lz4 or none')
        self.bag_dir = Path(bag_dir)
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.compression = '' if compression == 'none' else compression
        self.chunk_size = int(chunk_size)
        self.max_file_ns = None if max_file_duration_s is None else int(max_file_duration_s * 1e9)
        if (self.max_file_ns is not None and self.max_file_ns <= 0) or self.chunk_size <= 0 or (
                max_file_bytes is not None and max_file_bytes <= 0):
            raise UserError('chunk size, file duration and file size must be > 0')
        self.max_file_bytes = max_file_bytes
        self.max_pending_bytes = max_pending_bytes or DEFAULT_PENDING_BYTES
        self.custom_data = {'writer': 'train_rough_ros', **(custom_data or {})}
        self._store = _typestore()
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, Tuple[int, bytes]] = {}
        self._pending: List[_Block] = []
        self._round: set = set()
        self._sequence: Dict[int, int] = {}
        self._built: List[_Packed] = []
        self._file: Optional[_McapFile] = None
        self.files: List[dict] = []

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        elif self._file is not None:
            self._file.stream.close()

    def _register(self, topic: str, msgtype: str) -> _Topic:
        known = self._topics.get(topic)
        if known is not None:
            if known.msgtype != msgtype:
                raise UserError(f'topic {topic} is {known.msgtype}, not {msgtype}')
            return known
        if msgtype not in self._schemas:
            msgdef, _ = self._store.generate_msgdef(msgtype, ros_version=2)
            schema_id = len(self._schemas) + 1
            self._schemas[msgtype] = (schema_id, _record(OP_SCHEMA, struct.pack('<H', schema_id)
                                      + _text(msgtype) + _text('ros2msg')
                                      + _text(msgdef)))
        known = _Topic(topic, msgtype, len(self._topics) + 1, self._schemas[msgtype][0])
        self._topics[topic] = known
        return known

    def _channel_record(self, t: _Topic) -> bytes:
        metadata = _text('offered_qos_profiles') + _text('')
        return _record(OP_CHANNEL, struct.pack('<HH', t.channel, t.schema) + _text(t.topic)
                       + _text('cdr') + struct.pack('<I', len(metadata)) + metadata)

    def add(self, topic: str, msgtype: str, stamp_ns, raw) -> None:
        """Queue messages of one topic: stamps (ns) and (n, itemsize) uint8 rows or bytes."""
        known = self._register(topic, msgtype)
        stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
        if len(raw) != len(stamp_ns):
            raise ValueError(f'{topic}: {len(stamp_ns)} stamps for {len(raw)} messages')
        if not len(stamp_ns):
            return
        if np.any(stamp_ns[1:] < stamp_ns[:-1]):
            order = np.argsort(stamp_ns, kind='stable')
            stamp_ns = stamp_ns[order]
            raw = raw[order] if isinstance(raw, np.ndarray) else [raw[k] for k in order]
        if isinstance(raw, np.ndarray):
            rows = np.ascontiguousarray(raw, dtype=np.uint8).reshape(len(raw), -1)
            sizes = np.full(len(rows), rows.shape[1], np.int64)
            buf = rows.reshape(-1)
        else:
            sizes = np.fromiter((len(r) for r in raw), np.int64, len(raw))
            buf = np.frombuffer(b''.join(bytes(r) for r in raw), np.uint8)
        offsets = np.concatenate([[0], np.cumsum(sizes[:-1])]).astype(np.int64)
        if topic in self._round:
            self.write_until(min(t.latest_ns for t in self._topics.values() if t.latest_ns >= 0))
        self._round.add(topic)
        self._pending.append(_Block(known.channel, stamp_ns, buf, offsets, sizes))
        known.latest_ns = max(known.latest_ns, int(stamp_ns[-1]))
        if sum(len(b.buf) for b in self._pending) > self.max_pending_bytes:
            self.write_until(None)

    def write_until(self, stamp_ns: Optional[int]) -> None:
        """Write every queued message stamped <= ``stamp_ns`` (None: all) into chunks."""
        self._round.clear()
        taken, kept = [], []
        for block in self._pending:
            n = len(block.stamp_ns) if stamp_ns is None else int(
                np.searchsorted(block.stamp_ns, stamp_ns, 'right'))
            if n:
                taken.append((block, n))
            if n < len(block.stamp_ns):
                end = int(block.offsets[n])
                kept.append(_Block(block.channel, block.stamp_ns[n:], block.buf[end:],
                                   block.offsets[n:] - end, block.sizes[n:]))
        self._pending = kept
        if taken:
            self._write_messages(taken)

    def _write_messages(self, taken: List[Tuple[_Block, int]]) -> None:
        stamps = np.concatenate([b.stamp_ns[:n] for b, n in taken])
        channels = np.concatenate([np.full(n, b.channel, np.int64) for b, n in taken])
        block_of = np.concatenate([np.full(n, k, np.int64) for k, (_, n) in enumerate(taken)])
        row = np.concatenate([np.arange(n) for _, n in taken])
        order = np.lexsort((channels, stamps))
        sizes = np.concatenate([b.sizes[:n] for b, n in taken])[order]
        ends = np.cumsum(sizes + MESSAGE_DATA_AT)
        start = 0
        while start < len(order):
            # About one chunk of messages at a time: the packed copy stays small.
            stop = int(np.searchsorted(ends, (ends[start - 1] if start else 0)
                                       + self.chunk_size, 'right')) + 1
            self._pack(taken, order[start:stop], block_of, row, channels, stamps)
            start = stop

    def _pack(self, taken, index, block_of, row, channels, stamps) -> None:
        parts, base = [], 0
        src_at = np.empty(len(index), np.int64)
        sizes = np.empty(len(index), np.int64)
        for k, (block, _) in enumerate(taken):
            mine = np.flatnonzero(block_of[index] == k)
            if not len(mine):
                continue
            rows = row[index[mine]]                 # contiguous: the block is stamp-sorted
            lo, hi = int(block.offsets[rows.min()]), int(block.offsets[rows.max()]
                                                         + block.sizes[rows.max()])
            parts.append(block.buf[lo:hi])
            src_at[mine] = block.offsets[rows] - lo + base
            sizes[mine] = block.sizes[rows]
            base += hi - lo
        channel = channels[index]
        sequence = np.empty(len(index), np.int64)
        for c in np.unique(channel).tolist():
            mine = channel == c
            first = self._sequence.get(c, 0)
            sequence[mine] = first + np.arange(int(mine.sum()))
            self._sequence[c] = first + int(mine.sum())
        out = np.empty(int(sizes.sum()) + MESSAGE_DATA_AT * len(index), np.uint8)
        record_at = np.empty(len(index), np.int64)
        _pack_messages(np.concatenate(parts), src_at, sizes, channel, sequence, stamps[index],
                       out, record_at)
        self._built.append(_Packed(out, channel, stamps[index], record_at))
        self._chunks(final=False)

    def _chunks(self, final: bool) -> None:
        """Cut what is built into chunks of ``chunk_size`` (the rest waits, unless final)."""
        while self._built:
            built = self._built[0] if len(self._built) == 1 else _joined(self._built)
            self._built = [built]
            # Like mcap's writer: a chunk ends with the message that takes it past chunk_size.
            full = np.flatnonzero(built.record_at >= self.chunk_size)
            cut = int(full[0]) if len(full) else (len(built.log_ns) if final else None)
            late = self._late(built)
            if late is not None and (cut is None or late <= cut):
                head, rest = built.cut(late)
                if len(head.log_ns):
                    self._chunk(head)
                self._built = [rest]
                self._close_file()
                continue
            if cut is None:
                return
            head, rest = built.cut(cut)
            self._chunk(head)
            self._built = [rest] if len(rest.log_ns) else []
            if self.max_file_bytes is not None and self._file.at >= self.max_file_bytes:
                self._close_file()

    def _late(self, built: _Packed) -> Optional[int]:
        """Index of the first message past the current file's duration, if any."""
        if self.max_file_ns is None:
            return None
        start_ns = int(built.log_ns.min()) if self._file is None or \
            self._file.first_ns is None else self._file.first_ns
        late = np.flatnonzero(built.log_ns >= start_ns + self.max_file_ns)
        return int(late[0]) if len(late) else None

    def _chunk(self, packed: _Packed) -> None:
        if self._file is None:
            path = self.bag_dir / f'{self.bag_dir.name}_{len(self.files)}.mcap'
            self._file = _McapFile(path, self.compression)
        for t in self._topics.values():
            self._file.define(t.schema, self._schemas[t.msgtype][1], t.channel,
                              self._channel_record(t))
        for c, n in zip(*np.unique(packed.channels, return_counts=True)):
            self._topic_of(int(c)).count += int(n)
        self._file.chunk(packed)

    def _topic_of(self, channel: int) -> _Topic:
        return next(t for t in self._topics.values() if t.channel == channel)

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        f.close()
        self.files.append({'path': f.path.name, 'starting_time': {
            'nanoseconds_since_epoch': f.first_ns or 0}, 'duration': {
            'nanoseconds': f.last_ns - (f.first_ns or 0)}, 'message_count': f.message_count})
        self._file = None

    def close(self) -> Path:
        """Write everything queued, finish the last file, write ``metadata.yaml``."""
        self.write_until(None)
        self._chunks(final=True)
        if self._file is None and not self.files:
            self._file = _McapFile(self.bag_dir / f'{self.bag_dir.name}_0.mcap',
                                   self.compression)
        if self._file is not None:
            self._close_file()
        self._write_metadata()
        return self.bag_dir

    def _write_metadata(self) -> None:
        start = min((f['starting_time']['nanoseconds_since_epoch'] for f in self.files
                     if f['message_count']), default=0)
        end = max((f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                   for f in self.files if f['message_count']), default=0)
        info = {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(t.count for t in self._topics.values()),
            'topics_with_message_count': [{
                'topic_metadata': {
                    'name': t.topic, 'type': t.msgtype, 'serialization_format': 'cdr',
                    'offered_qos_profiles': [],
                    'type_description_hash': self._store.hash_rihs01(t.msgtype)},
                'message_count': t.count} for t in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f['path'] for f in self.files],
            'files': self.files,
            'custom_data': {str(k): str(v) for k, v in self.custom_data.items()},
            'ros_distro': 'jazzy',
        }
        with open(self.bag_dir / 'metadata.yaml', 'w', encoding='utf-8') as stream:
            yaml.safe_dump({'rosbag2_bagfile_information': info}, stream, sort_keys=False)


def write_bag(bag_dir, topics: Sequence[TopicData],
              progress: Optional[Callable[[float], None]] = None, **options) -> Path:
    """Write ``topics`` as a rosbag2 MCAP bag in the new directory ``bag_dir``.

    ``options`` go to :class:`BagWriter` (compression, chunk size, file splitting).
    """
    topics = [_sorted(t) for t in topics]
    options.setdefault('max_pending_bytes', 1 << 62)    # the windows below bound it
    stamps = [t.stamp_ns for t in topics if len(t.stamp_ns)]
    first = min((int(s[0]) for s in stamps), default=0)
    last = max((int(s[-1]) for s in stamps), default=0)
    with BagWriter(bag_dir, **options) as writer:
        for t in topics:
            writer._register(t.topic, t.msgtype)
        for lo in range(first, last + 1, _WINDOW_NS):
            for t in topics:
                a, b = np.searchsorted(t.stamp_ns, [lo, lo + _WINDOW_NS])
                if b > a:
                    writer.add(t.topic, t.msgtype, t.stamp_ns[a:b], t.raw[a:b])
            writer.write_until(lo + _WINDOW_NS - 1)
            if progress:
                progress(min(1.0, (lo + _WINDOW_NS - first) / max(last - first + 1, 1)))
    if progress:
        progress(1.0)
    return Path(bag_dir)


def _sorted(t: TopicData) -> TopicData:
    stamp_ns = np.asarray(t.stamp_ns, dtype=np.int64)
    if not np.any(stamp_ns[1:] < stamp_ns[:-1]):
        return TopicData(t.topic, t.msgtype, stamp_ns, t.raw)
    order = np.argsort(stamp_ns, kind='stable')
    raw = t.raw[order] if isinstance(t.raw, np.ndarray) else [t.raw[k] for k in order]
    return TopicData(t.topic, t.msgtype, stamp_ns[order], raw)


@dataclass
class ImuSeries:
    """One Imu topic: stamps (ns), vertical specific force (m/s^2), frame ids, variance."""

    topic: str
    stamp_ns: np.ndarray
    accel_z_mps2: np.ndarray
    frame_id: str
    variance_mps2_sq: Optional[float]


@dataclass
class OdomSeries:
    """The odometry topic: stamps (ns), position.x (m), twist.linear.x (m/s)."""

    topic: str
    stamp_ns: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray


@dataclass
class BagContents:
    """What :func:`read_bag` found: Imu topics by name, the odometry, all topics' types.

    ``warnings`` and ``recovered`` are the reader's (damaged files, skipped chunks).
    """

    path: Path
    imu: Dict[str, ImuSeries]
    odom: Optional[OdomSeries]
    topic_types: Dict[str, str]
    warnings: List[str] = field(default_factory=list)
    recovered: List[dict] = field(default_factory=list)


def read_bag(bag_dir, imu_topics: Optional[Sequence[str]] = None,
             odom_topic: str = '/odom') -> BagContents:
    """Read the Imu topics (default: every ``sensor_msgs/msg/Imu`` topic) and the odometry.

    The whole series in memory, sorted by stamp: for short bags and tools; long recordings
    are read batch by batch with :class:`BagStream`.
    """
    bag_dir = Path(bag_dir)
    stream = BagStream(bag_dir, imu_topics, odom_topic)
    imu_parts: Dict[str, list] = {}
    odom_parts = []
    for batch in stream.batches():
        for topic, block in batch.imu.items():
            imu_parts.setdefault(topic, []).append(block)
        if batch.odom is not None:
            odom_parts.append(batch.odom)
    wanted = list(imu_topics) if imu_topics is not None else [
        t for t, kind in stream.topic_types.items() if kind == IMU_TYPE]
    imu = {}
    for topic in wanted:
        if topic not in imu_parts:
            raise UserError(f'{bag_dir}: topic {topic} has no messages')
        blocks = imu_parts[topic]
        stamp_ns, accel, variance = _by_stamp(
            [np.concatenate([getattr(b, name) for b in blocks])
             for name in ('stamp_ns', 'accel_z_mps2', 'variance_mps2_sq')])
        frames = list(dict.fromkeys(f for b in blocks for f in b.frame_ids))
        imu[topic] = ImuSeries(topic=topic, stamp_ns=stamp_ns, accel_z_mps2=accel,
                               frame_id=frames[0] if frames else '',
                               variance_mps2_sq=float(variance[0]) if variance[0] > 0 else None)
    odom = None
    if odom_parts:
        stamp_ns, distance, speed = _by_stamp(
            [np.concatenate([getattr(b, name) for b in odom_parts])
             for name in ('stamp_ns', 'distance_m', 'speed_mps')])
        odom = OdomSeries(topic=odom_topic, stamp_ns=stamp_ns, distance_m=distance,
                          speed_mps=speed)
    return BagContents(path=bag_dir, imu=imu, odom=odom, topic_types=dict(stream.topic_types),
                       warnings=list(stream.warnings), recovered=list(stream.recovered))


def _by_stamp(columns: List[np.ndarray]) -> List[np.ndarray]:
    stamp_ns = columns[0]
    if not np.any(stamp_ns[1:] < stamp_ns[:-1]):
        return columns
    order = np.argsort(stamp_ns, kind='stable')
    return [c[order] for c in columns]
