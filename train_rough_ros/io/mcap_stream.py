"""Chunk-by-chunk reading of rosbag2 MCAP recordings as users have them, in log-time order.

A recording is a rosbag2 directory (``metadata.yaml`` listing one or more ``.mcap`` files, as
``ros2 bag record --max-bag-duration/--max-bag-size`` writes them), a directory of ``.mcap``
files without ``metadata.yaml`` (rosbag2 writes it on clean shutdown only), or one bare
``.mcap`` file. Chunks may be zstd, lz4 or uncompressed.

Only chunk descriptors are gathered up front: from each file's summary (its chunk indexes),
or, for a file cut short mid-write (no footer, no summary, usually a half-written last
chunk), by walking the record stream from the start, reading only the 9-byte record heads
(opcode u8, body length u64) and seeking past the bodies. Every complete chunk is used; a
chunk whose CRC does not match is skipped with a warning. Chunks of all files are then
decompressed one at a time in order of their first log time, by a background thread, and
their records walked by a compiled loop (the same path for intact and damaged files: the
message indexes are not needed). Decoded messages are held back only while a chunk not yet
read may still hold earlier ones, so the output is in log-time order across topics, chunks
and files whatever the file order, and memory does not grow with the recording.
"""
from dataclasses import dataclass, field
from pathlib import Path
import re
import struct
from typing import Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional, Sequence
from typing import Tuple
import zlib

import numpy as np
import yaml

from . import cdr
from ..background import in_background
from ..errors import UserError
from ..jit import njit

IMU_TYPE = 'sensor_msgs/msg/Imu'
ODOM_TYPE = 'nav_msgs/msg/Odometry'

# MCAP record layout (https://mcap.dev/spec): every record is opcode u8 + body length u64 +
# body, little endian; strings and byte arrays are prefixed by a u32 length.
MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX = 0x06, 0x07, 0x08
OP_STATISTICS, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0E, 0x0F
RECORD_HEAD = struct.Struct('<BQ')       # opcode, body length
MESSAGE_HEAD = struct.Struct('<HIQQ')    # channel id, sequence, log time, publish time
CHUNK_HEAD = struct.Struct('<QQQI')      # first/last log time, uncompressed size and CRC32
FOOTER = struct.Struct('<QQI')           # summary start, summary offset start, summary CRC
FOOTER_RECORD_BYTES = RECORD_HEAD.size + FOOTER.size
RECORD_HEAD_BYTES, MESSAGE_HEAD_BYTES = RECORD_HEAD.size, MESSAGE_HEAD.size
MESSAGE_DATA_AT = RECORD_HEAD_BYTES + MESSAGE_HEAD_BYTES  # a message's data in its record
_RUN_BYTES = 8 << 20     # messages written outside chunks are read in runs of this size
_MAX_CHUNK_BYTES = 1 << 30   # a larger uncompressed size in a chunk header is damage


@dataclass
class ImuBlock:
    """One Imu topic's messages within a batch, sorted by log time."""

    stamp_ns: np.ndarray               # header.stamp
    accel_z_mps2: np.ndarray           # linear_acceleration.z
    variance_mps2_sq: np.ndarray       # linear_acceleration_covariance[8]
    frame_ids: List[str]               # distinct frame ids seen
    log_time_ns: np.ndarray


@dataclass
class OdomBlock:
    """The odometry topic's messages within a batch, sorted by log time."""

    stamp_ns: np.ndarray
    distance_m: np.ndarray             # pose.pose.position.x
    speed_mps: np.ndarray              # twist.twist.linear.x
    log_time_ns: np.ndarray


@dataclass
class Batch:
    """Messages with log time in (previous batch's ``end_log_time_ns``, ``end_log_time_ns``]."""

    imu: Dict[str, ImuBlock]           # only the wanted Imu topics with messages in the batch
    odom: Optional[OdomBlock]
    end_log_time_ns: int               # every message with log time <= this is delivered
    bytes_done: int                    # bytes of all files consumed so far (progress)


class RawMessage(NamedTuple):
    """One message as recorded: topic, log time and serialised bytes."""

    topic: str
    log_time_ns: int
    data: bytes


@dataclass
class _Chunk:
    """Where a chunk (or a run of messages written outside chunks) is, and its log times."""

    start_ns: int
    end_ns: int
    file: int
    offset: int
    length: int
    raw: bool = False                  # messages outside chunks: no compression, no CRC


@dataclass
class _File:
    """One ``.mcap`` file: its schemas and channels (by id) and its chunks."""

    path: Path
    size: int
    schemas: Dict[int, str] = field(default_factory=dict)             # id -> type name
    channels: Dict[int, Tuple[str, int, str]] = field(default_factory=dict)
    chunks: List[_Chunk] = field(default_factory=list)
    cut_at: Optional[int] = None       # where the readable records end, if cut short
    reason: str = ''


class _BadChunk(Exception):
    """A chunk that cannot be used (CRC mismatch, bad compression); it is skipped."""


def _natural(path: Path):
    return [int(part) if part.isdigit() else part for part in re.split(r'(\d+)', path.name)]


def find_mcap_files(path) -> List[Path]:
    """List the ``.mcap`` files of a recording: rosbag2 directory, plain directory, file."""
    path = Path(path)
    if not path.exists():
        raise UserError(f'{path}: no such bag directory or file')
    if path.is_file():
        return [path]
    metadata = path / 'metadata.yaml'
    if not metadata.is_file():
        files = sorted(path.glob('*.mcap'), key=_natural)
        if not files:
            raise UserError(f'{path}: not a rosbag2 bag (no metadata.yaml and no .mcap file)')
        return files
    try:
        info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
        files = [path / p for p in info['relative_file_paths']]
    except Exception:  # noqa: BLE001 - any malformed metadata is the same user problem
        raise UserError(f'{metadata}: not a rosbag2 metadata file') from None
    if info.get('storage_identifier') != 'mcap':
        raise UserError(f"{path}: storage {info.get('storage_identifier')!r} is not "
                        'supported, only mcap')
    missing = [str(p) for p in files if not p.is_file()]
    if missing:
        raise UserError(f'{path}: file listed in metadata.yaml is missing: {missing[0]}')
    if not files:
        raise UserError(f'{metadata}: lists no files')
    return files


class _Fields:
    """Sequential reader of a record body: integers, u32-prefixed strings and maps."""

    def __init__(self, data, pos: int = 0):
        self.data, self.pos = data, pos

    def int(self, size: int) -> int:
        """Read an unsigned little-endian integer of ``size`` bytes."""
        value = int.from_bytes(self.data[self.pos:self.pos + size], 'little')
        self.pos += size
        return value

    def bytes(self) -> bytes:
        """Read a u32-prefixed byte string."""
        n = self.int(4)
        value = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return value

    def text(self) -> str:
        """Read a u32-prefixed UTF-8 string."""
        return self.bytes().decode(errors='replace')


def _register(info: _File, op: int, body) -> None:
    """Take a Schema or Channel record's body into the file's tables."""
    f = _Fields(body)
    if op == OP_SCHEMA:
        schema_id = f.int(2)
        info.schemas[schema_id] = f.text()
    elif op == OP_CHANNEL:
        channel_id, schema_id = f.int(2), f.int(2)
        topic = f.text()
        info.channels[channel_id] = (topic, schema_id, f.text())


def _chunk_index(body, number: int) -> _Chunk:
    f = _Fields(body)
    start_ns, end_ns, offset, length = f.int(8), f.int(8), f.int(8), f.int(8)
    return _Chunk(start_ns, end_ns, number, offset, length)


def _read_summary(stream, info: _File, number: int) -> bool:
    """Take schemas, channels and chunks from the summary; False if there is none usable."""
    if info.size < len(MAGIC) * 2 + FOOTER_RECORD_BYTES:
        return False
    stream.seek(info.size - len(MAGIC) - FOOTER_RECORD_BYTES)
    tail = stream.read(FOOTER_RECORD_BYTES + len(MAGIC))
    if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
        return False
    summary_start, _, summary_crc = FOOTER.unpack_from(tail, RECORD_HEAD.size)
    summary_end = info.size - len(MAGIC) - FOOTER_RECORD_BYTES
    if not len(MAGIC) < summary_start <= summary_end:
        return False
    stream.seek(summary_start)
    data = stream.read(summary_end - summary_start)
    if summary_crc and zlib.crc32(tail[:-len(MAGIC) - 4], zlib.crc32(data)) != summary_crc:
        return False
    pos, chunks = 0, []
    while pos + RECORD_HEAD.size <= len(data):
        op, n = RECORD_HEAD.unpack_from(data, pos)
        body = memoryview(data)[pos + RECORD_HEAD.size:pos + RECORD_HEAD.size + n]
        if op == OP_CHUNK_INDEX:
            chunks.append(_chunk_index(body, number))
        else:
            _register(info, op, body)
        pos += RECORD_HEAD.size + n
    info.chunks = chunks
    return bool(chunks and info.channels)


def _scan(stream, info: _File, number: int) -> None:
    """Find the chunks by walking the record heads from the start (files cut short too)."""
    info.schemas.clear()
    info.channels.clear()
    info.chunks = []
    pos = len(MAGIC)
    while pos + RECORD_HEAD.size <= info.size:
        stream.seek(pos)
        head = stream.read(RECORD_HEAD.size + CHUNK_HEAD.size)
        op, n = RECORD_HEAD.unpack_from(head)
        end = pos + RECORD_HEAD.size + n
        if end > info.size:
            break                                    # the record the writer did not finish
        if op == OP_CHUNK and n >= CHUNK_HEAD.size:
            start_ns, end_ns, _, _ = CHUNK_HEAD.unpack_from(head, RECORD_HEAD.size)
            info.chunks.append(_Chunk(start_ns, end_ns, number, pos, end - pos))
        elif op in (OP_SCHEMA, OP_CHANNEL):
            _register(info, op, _body(stream, pos, n))
        elif op == OP_MESSAGE:
            run = _message_run(stream, pos, info.size, number)
            if run is None:
                break
            info.chunks.append(run)
            end = run.offset + run.length
        elif op == OP_FOOTER:
            return
        pos = end
    info.cut_at = pos
    info.reason = 'no summary, no footer'


def _body(stream, pos: int, n: int) -> bytes:
    stream.seek(pos + RECORD_HEAD.size)
    return stream.read(n)


def _message_run(stream, pos: int, size: int, number: int) -> Optional[_Chunk]:
    """Messages written outside chunks (no chunking): one run of consecutive ones."""
    stream.seek(pos)
    buf = np.frombuffer(stream.read(min(_RUN_BYTES, size - pos)), np.uint8)
    _, _, _, log_ns, _, end = _walk_records(buf, True)
    if not len(log_ns):
        return None
    return _Chunk(int(log_ns.min()), int(log_ns.max()), number, pos, int(end), raw=True)


@njit(cache=True, nogil=True, inline='always')
def _u64(buf, p):
    low = (np.int64(buf[p]) | (np.int64(buf[p + 1]) << 8) | (np.int64(buf[p + 2]) << 16)
           | (np.int64(buf[p + 3]) << 24))
    high = (np.int64(buf[p + 4]) | (np.int64(buf[p + 5]) << 8) | (np.int64(buf[p + 6]) << 16)
            | (np.int64(buf[p + 7]) << 24))
    return low | (high << 32)


@njit(cache=True, nogil=True)
def _group_by_channel(channels):
    """Group message indices by channel (a stable counting sort).

    Channel c's messages are ``order[bounds[c]:bounds[c + 1]]``.
    """
    n_channels = channels.max() + 1
    bounds = np.zeros(n_channels + 1, np.int64)
    for c in channels:
        bounds[c + 1] += 1
    for c in range(n_channels):
        bounds[c + 1] += bounds[c]
    fill = bounds[:-1].copy()
    order = np.empty(channels.shape[0], np.int64)
    for k in range(channels.shape[0]):
        order[fill[channels[k]]] = k
        fill[channels[k]] += 1
    return order, bounds


@njit(cache=True, nogil=True)
def _walk(buf, messages_only, table, others):
    n = buf.shape[0]
    k = 0
    m = 0
    p = 0
    while p + RECORD_HEAD_BYTES <= n:
        length = _u64(buf, p + 1)
        if length < 0 or length > n - p - RECORD_HEAD_BYTES:
            break
        if buf[p] == OP_MESSAGE and length >= MESSAGE_HEAD_BYTES:
            table[k, 0] = p + MESSAGE_DATA_AT
            table[k, 1] = length - MESSAGE_HEAD_BYTES
            table[k, 2] = np.int64(buf[p + 9]) | (np.int64(buf[p + 10]) << 8)
            table[k, 3] = _u64(buf, p + 15)
            k += 1
        elif messages_only:
            break
        else:
            others[m] = p
            m += 1
        p += RECORD_HEAD_BYTES + length
    return k, m, p


class _Scratch:
    """Buffers reused from chunk to chunk.

    Fresh memory costs a page fault per 4 KiB on first touch; on a virtual machine that cost
    more than decompressing into it (3.0 against 1.7 ms for a 4 MiB chunk, measured).
    """

    def __init__(self):
        self.table = np.empty((0, 4), np.int64)
        self.others = np.empty(0, np.int64)

    def walk(self, buf: np.ndarray, messages_only: bool):
        """Walk the records of ``buf``: per message data offset, size, channel, log time.

        Also returns the offsets of the other records (schemas, channels) and where the walk
        stopped (at the end, at a truncated record, or with ``messages_only`` at the first
        record that is not a message). Compiled: ~15 ns a record. The arrays returned are
        views of the scratch buffers, valid until the next walk.
        """
        most = len(buf) // MESSAGE_DATA_AT + 1
        if len(self.table) < most:
            self.table = np.empty((most, 4), np.int64)
            self.others = np.empty(len(buf) // RECORD_HEAD_BYTES + 1, np.int64)
        k, m, end = _walk(buf, messages_only, self.table, self.others)
        table = self.table[:k]
        return table[:, 0], table[:, 1], table[:, 2], table[:, 3], self.others[:m], end


def _walk_records(buf: np.ndarray, messages_only: bool):
    """:meth:`_Scratch.walk` with its own buffers (results stay valid)."""
    return _Scratch().walk(buf, messages_only)


def _decompress(record, chunk: _Chunk, zstd, out: Optional[np.ndarray] = None,
                check_crc: bool = True) -> np.ndarray:
    """Decompress a chunk record's records and check them against its CRC.

    A zstd chunk goes into ``out`` when it is given and large enough (reused memory).
    """
    if chunk.raw:
        return np.frombuffer(record, np.uint8)
    _, _, size, crc = CHUNK_HEAD.unpack_from(record, RECORD_HEAD.size)
    f = _Fields(record, RECORD_HEAD.size + CHUNK_HEAD.size)
    compression = f.text()
    n = f.int(8)
    data = memoryview(record)[f.pos:f.pos + n]
    if len(data) != n:
        raise _BadChunk('its records are cut short')
    try:
        if compression == '':
            out = data
        elif compression == 'zstd' and out is not None and len(out) >= size:
            out = _zstd_into(zstd, data, memoryview(out)[:size])
        elif compression == 'zstd':
            out = zstd.decompress(data, max_output_size=size)
        elif compression == 'lz4':
            import lz4.frame
            out = lz4.frame.decompress(data)
        else:
            raise _BadChunk(f'unknown chunk compression {compression!r}')
    except _BadChunk:
        raise
    except Exception as exc:  # noqa: BLE001 - any decompression failure: a damaged chunk
        raise _BadChunk(f'cannot decompress ({exc})') from None
    if len(out) != size:
        raise _BadChunk(f'{len(out)} bytes decompressed, the chunk says {size}')
    if check_crc and crc and zlib.crc32(out) != crc:
        raise _BadChunk('CRC mismatch')
    return np.frombuffer(out, np.uint8)


def _zstd_into(zstd, data, view: memoryview) -> memoryview:
    got = 0
    with zstd.stream_reader(data) as reader:
        while got < len(view):
            n = reader.readinto(view[got:])
            if not n:
                break
            got += n
    return view[:got]


class _Walked(NamedTuple):
    """A chunk's records: the buffer and, per message, data offset, size, channel, log time."""

    chunk: _Chunk
    buf: np.ndarray
    offsets: np.ndarray
    sizes: np.ndarray
    channels: np.ndarray
    log_ns: np.ndarray


class _Loader:
    """Reads, decompresses and walks chunks; owns the open files (one thread uses it).

    With ``reuse`` the record, the decompressed chunk and the walk's tables live in buffers
    reused for the next chunk: what :meth:`load` returns is valid until the next call.
    """

    def __init__(self, files: Sequence[_File], reuse: bool = False, verify_crc: bool = True):
        import zstandard
        self.files, self.handles, self.reuse = files, {}, reuse
        self.verify_crc = verify_crc
        self.zstd = zstandard.ZstdDecompressor()
        self.scratch = _Scratch()
        self.record = bytearray()
        self.out = np.empty(0, np.uint8)

    def _read(self, stream, chunk: _Chunk):
        stream.seek(chunk.offset)
        if not self.reuse:
            return stream.read(chunk.length)
        if len(self.record) < chunk.length:
            self.record = bytearray(chunk.length)
        view = memoryview(self.record)[:chunk.length]
        return view[:stream.readinto(view)]

    def load(self, chunk: _Chunk) -> _Walked:
        """Read one chunk; Schema and Channel records in it go to its file's tables."""
        info = self.files[chunk.file]
        if chunk.file not in self.handles:
            self.handles[chunk.file] = open(info.path, 'rb')
        record = self._read(self.handles[chunk.file], chunk)
        if len(record) != chunk.length:
            raise _BadChunk('the file ends inside it')
        if not chunk.raw:
            size = CHUNK_HEAD.unpack_from(record, RECORD_HEAD.size)[2]
            if size > _MAX_CHUNK_BYTES:
                raise _BadChunk(f'implausible uncompressed size {size}')
        if self.reuse and not chunk.raw:
            if len(self.out) < size:
                self.out = np.empty(size + size // 4, np.uint8)
        buf = _decompress(record, chunk, self.zstd, self.out if self.reuse else None,
                          self.verify_crc or info.cut_at is not None)
        if self.reuse:
            offsets, sizes, channels, log_ns, others, _ = self.scratch.walk(buf, False)
        else:
            offsets, sizes, channels, log_ns, others, _ = _walk_records(buf, False)
        for p in others.tolist():
            if buf[p] in (OP_SCHEMA, OP_CHANNEL):
                n = int.from_bytes(buf[p + 1:p + 9].tobytes(), 'little')
                _register(info, int(buf[p]), buf[p + 9:p + 9 + n].tobytes())
        return _Walked(chunk, buf, offsets, sizes, channels, log_ns)

    def close(self) -> None:
        """Close the files."""
        for stream in self.handles.values():
            stream.close()
        self.handles.clear()


class _Merger:
    """Holds decoded columns until no chunk still to be read can hold earlier messages."""

    def __init__(self):
        self.parts: Dict[str, List[Dict[str, np.ndarray]]] = {}
        self.frames: Dict[str, List[str]] = {}

    def add(self, key: str, columns: Dict[str, np.ndarray], frames: Iterable[str] = ()):
        """Queue one topic's columns (``log_time_ns`` among them)."""
        self.parts.setdefault(key, []).append(columns)
        self.frames.setdefault(key, []).extend(frames)

    def release(self, watermark: Optional[int]) -> Dict[str, Dict[str, np.ndarray]]:
        """Columns of messages with log time <= ``watermark`` (None: all), per key, sorted."""
        out = {}
        for key, parts in list(self.parts.items()):
            columns = parts[0] if len(parts) == 1 else {
                name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
            log = columns['log_time_ns']
            if len(log) > 1 and np.any(log[1:] < log[:-1]):
                order = np.argsort(log, kind='stable')
                columns = {name: c[order] for name, c in columns.items()}
                log = columns['log_time_ns']
            cut = len(log) if watermark is None else int(np.searchsorted(log, watermark, 'right'))
            if cut:
                out[key] = {name: c[:cut] for name, c in columns.items()}
            if cut < len(log):
                self.parts[key] = [{name: c[cut:] for name, c in columns.items()}]
            else:
                del self.parts[key]
        return out

    def pending(self, key: str, name: str) -> np.ndarray:
        """Return the held values of one column."""
        parts = self.parts.get(key, [])
        return np.concatenate([p[name] for p in parts]) if parts else np.zeros(0, np.int64)


def merge_batches(batches: Sequence[Batch]) -> Batch:
    """One batch of several consecutive ones (their messages in order)."""
    if len(batches) == 1:
        return batches[0]
    imu = {}
    for topic in dict.fromkeys(t for b in batches for t in b.imu):
        parts = [b.imu[topic] for b in batches if topic in b.imu]
        imu[topic] = ImuBlock(*(np.concatenate([getattr(p, name) for p in parts]) for name in
                                ('stamp_ns', 'accel_z_mps2', 'variance_mps2_sq')),
                              list(dict.fromkeys(f for p in parts for f in p.frame_ids)),
                              np.concatenate([p.log_time_ns for p in parts]))
    odoms = [b.odom for b in batches if b.odom is not None]
    odom = OdomBlock(*(np.concatenate([getattr(o, name) for o in odoms]) for name in
                       ('stamp_ns', 'distance_m', 'speed_mps', 'log_time_ns'))) if odoms else None
    return Batch(imu, odom, batches[-1].end_log_time_ns, batches[-1].bytes_done)


def coalesced(batches: Iterator[Batch], count: int) -> Iterator[Batch]:
    """Batches of ``count`` consecutive ones: fewer, larger steps for whoever consumes them."""
    group: List[Batch] = []
    for batch in batches:
        group.append(batch)
        if len(group) == count:
            yield merge_batches(group)
            group = []
    if group:
        yield merge_batches(group)


class BagStream:
    """A recording read chunk by chunk, in log-time order across topics, chunks and files.

    ``imu_topics`` None wants every ``sensor_msgs/msg/Imu`` topic. After construction
    ``topic_types``, ``files``, ``total_bytes`` and the recovery notes (``warnings``,
    ``recovered``) are known; ``warnings`` grows while reading (skipped chunks, messages that
    cannot be decoded) and is complete once :meth:`batches` is exhausted.

    ``verify_crc`` False skips the chunk CRCs of intact files (those of files cut short are
    always checked): about a third of the reading's CPU time.
    """

    def __init__(self, path, imu_topics: Optional[Sequence[str]] = None,
                 odom_topic: str = '/odom', verify_crc: bool = True):
        self.path = Path(path)
        self.verify_crc = verify_crc
        self.files = find_mcap_files(self.path)
        self.odom_topic = odom_topic
        self._imu_topics = None if imu_topics is None else set(imu_topics)
        self.warnings: List[str] = []
        self.recovered: List[dict] = []
        self.topic_types: Dict[str, str] = {}
        self.undecodable: Dict[str, int] = {}
        self._kinds: Dict[Tuple[int, int], Optional[Tuple[str, str]]] = {}
        self._unknown_channel = 0
        self._index_files()
        self._check_topics(imu_topics)

    def _index_files(self) -> None:
        self._files: List[_File] = []
        for number, path in enumerate(self.files):
            info = _File(path, path.stat().st_size)
            if info.size == 0 and len(self.files) > 1:
                self.warnings.append(f'{path}: empty file (0 bytes), skipped')
            else:
                _index_file(info, number)
            self._files.append(info)
        chunks = [c for info in self._files for c in info.chunks]
        if not chunks:
            raise UserError(f'{self.path}: no messages in the recording')
        self._order = sorted(chunks, key=lambda c: (c.start_ns, c.file, c.offset))
        self.total_bytes = sum(info.size for info in self._files)
        self.start_ns = min(c.start_ns for c in chunks)
        self.end_ns = max(c.end_ns for c in chunks)
        for info in self._files:
            if not info.channels and info.chunks:
                _channels_from_chunks(info)
            for topic, schema_id, _ in info.channels.values():
                self.topic_types.setdefault(topic, info.schemas.get(schema_id, ''))
            if info.cut_at is not None:
                self._note_recovery(info)

    def _note_recovery(self, info: _File) -> None:
        last_ns = max((c.end_ns for c in info.chunks), default=self.start_ns)
        self.recovered.append({
            'path': str(info.path), 'bytes': info.size, 'bytes_used': info.cut_at,
            'chunks_used': len(info.chunks), 'last_log_time_ns': last_ns,
            'reason': info.reason})
        self.warnings.append(
            f'{info.path}: recording cut short at byte {info.cut_at} of {info.size} '
            f'({info.reason}): recovered {len(info.chunks)} chunks up to log time '
            f'{(last_ns - self.start_ns) * 1e-9:.3f} s after the start; the rest '
            f'({info.size - info.cut_at} bytes) is lost')

    def select_imu(self, imu_topics: Sequence[str]) -> None:
        """Read only these Imu topics from now on (checked as at construction)."""
        self._check_topics(imu_topics)
        self._imu_topics = set(imu_topics)
        self._kinds.clear()

    def _check_topics(self, imu_topics: Optional[Sequence[str]]) -> None:
        for topic in imu_topics or ():
            if topic not in self.topic_types:
                raise UserError(f'{self.path}: topic {topic} not in the bag')
            if self.topic_types[topic] != IMU_TYPE:
                raise UserError(f'{self.path}: topic {topic} is {self.topic_types[topic]}, '
                                f'expected {IMU_TYPE}')
        kind = self.topic_types.get(self.odom_topic, ODOM_TYPE)
        if kind != ODOM_TYPE:
            raise UserError(f'{self.path}: topic {self.odom_topic} is {kind}, '
                            f'expected {ODOM_TYPE}')

    def _kind(self, number: int, channel_id: int) -> Optional[Tuple[str, str]]:
        """``('imu' | 'odom', topic)`` for a wanted channel, else None."""
        key = (number, channel_id)
        if key in self._kinds:
            return self._kinds[key]
        info = self._files[number]
        if channel_id not in info.channels:
            return None                       # not (yet) defined: not cached
        topic, schema_id, encoding = info.channels[channel_id]
        type_name = info.schemas.get(schema_id, '')
        self.topic_types.setdefault(topic, type_name)
        kind = None
        if encoding == 'cdr' and topic == self.odom_topic and type_name == ODOM_TYPE:
            kind = ('odom', topic)
        elif encoding == 'cdr' and type_name == IMU_TYPE and (
                self._imu_topics is None or topic in self._imu_topics):
            kind = ('imu', topic)
        self._kinds[key] = kind
        return kind

    def _walk(self, decode: Callable, reuse: bool) -> Iterator[Tuple[_Chunk, object]]:
        """``(chunk, decode(walked chunk))`` in order, a damaged chunk as ``(chunk, str)``.

        With ``reuse`` the walked chunk is valid only during ``decode``.
        """
        loader = _Loader(self._files, reuse, self.verify_crc)

        def work(chunk: _Chunk):
            try:
                return chunk, decode(loader.load(chunk))
            except _BadChunk as exc:
                return chunk, (f'{self._files[chunk.file].path}: chunk at byte {chunk.offset} '
                               f'({(chunk.start_ns - self.start_ns) * 1e-9:.3f} to '
                               f'{(chunk.end_ns - self.start_ns) * 1e-9:.3f} s): {exc}; its '
                               f'{chunk.length} bytes are skipped')
        return in_background(map(work, self._order), name='mcap-reader', close=loader.close)

    def _watermarks(self) -> Iterator[Optional[int]]:
        """After chunk k: every message before the next chunk's first log time is final."""
        for later in self._order[1:]:
            yield later.start_ns - 1
        yield None

    def batches(self) -> Iterator[Batch]:
        """Yield the decoded Imu and odometry messages, batch by batch (about one chunk each)."""
        merger = _Merger()
        done = 0
        for (chunk, decoded), watermark in zip(self._walk(self._decode, True), self._watermarks()):
            done += chunk.length
            if isinstance(decoded, str):
                self.warnings.append(decoded)
            else:
                for topic, columns, frames in decoded:
                    merger.add(topic, columns, frames)
            released = merger.release(watermark)
            if released or watermark is None:
                yield self._batch(released, merger, self.end_ns if watermark is None
                                  else watermark, self.total_bytes if watermark is None
                                  else done)
        self._final_warnings()

    def _batch(self, released, merger: _Merger, end_ns: int, done: int) -> Batch:
        imu, odom = {}, None
        for topic, c in released.items():
            if topic == self.odom_topic:
                odom = OdomBlock(c['stamp_ns'], c['distance_m'], c['speed_mps'],
                                 c['log_time_ns'])
            else:
                frames = list(dict.fromkeys(merger.frames.pop(topic, [])))
                imu[topic] = ImuBlock(c['stamp_ns'], c['accel_z_mps2'], c['variance_mps2_sq'],
                                      frames, c['log_time_ns'])
        return Batch(imu, odom, int(end_ns), int(done))

    def _decode(self, walked: _Walked) -> list:
        """Decode a chunk's wanted messages: ``[(topic, columns, frame ids)]``."""
        if not len(walked.channels):
            return []
        order, bounds = _group_by_channel(walked.channels)
        wanted: Dict[str, list] = {'imu': [], 'odom': []}
        for channel_id in np.flatnonzero(np.diff(bounds)).tolist():
            kind = self._kind(walked.chunk.file, channel_id)
            if kind is not None:
                wanted[kind[0]].append((kind[1], order[bounds[channel_id]:
                                                       bounds[channel_id + 1]]))
            elif channel_id not in self._files[walked.chunk.file].channels:
                self._unknown_channel += int(bounds[channel_id + 1] - bounds[channel_id])
        out = []
        for which, names, fields in (
                ('imu', ('stamp_ns', 'accel_z_mps2', 'variance_mps2_sq'), cdr.imu_fields),
                ('odom', ('stamp_ns', 'distance_m', 'speed_mps'), cdr.odometry_fields)):
            if wanted[which]:
                out += self._split(walked, wanted[which], names, fields)
        return out

    def _split(self, walked: _Walked, topics: list, names: Sequence[str],
               fields: Callable) -> list:
        """Decode all messages of one kind in one call, then cut them per topic."""
        index = topics[0][1] if len(topics) == 1 else np.concatenate([i for _, i in topics])
        offsets, sizes = walked.offsets[index], walked.sizes[index]
        *values, status = fields(walked.buf, offsets, sizes)
        log_ns = walked.log_ns[index]
        out, start = [], 0
        for topic, mine in topics:
            end = start + len(mine)
            good = slice(start, end)
            bad = int(np.count_nonzero(status[good]))
            if bad:
                self.undecodable[topic] = self.undecodable.get(topic, 0) + bad
                good = start + np.flatnonzero(status[good] == 0)
            columns = {name: v[good] for name, v in zip(names, values)}
            columns['log_time_ns'] = log_ns[good]
            first = start if not bad else (int(good[0]) if len(good) else -1)
            frames = [] if first < 0 else cdr.frame_ids(
                walked.buf, int(offsets[first]), int(sizes[first]))
            out.append((topic, columns, frames))
            start = end
        return out

    def _final_warnings(self) -> None:
        for topic, n in self.undecodable.items():
            self.warnings.append(f'{topic}: {n} messages could not be decoded as '
                                 f'{self.topic_types.get(topic, "?")} (not little-endian '
                                 'CDR, or another layout); left out')
        if self._unknown_channel:
            self.warnings.append(f'{self.path}: {self._unknown_channel} messages on channels '
                                 'that no Channel record defines; left out')
        self.undecodable.clear()
        self._unknown_channel = 0

    def messages(self, topics: Optional[Sequence[str]] = None) -> Iterator[RawMessage]:
        """Every message (of ``topics``, None: all) as recorded, in log-time order."""
        wanted = None if topics is None else set(topics)
        names: List[str] = []
        index: Dict[Tuple[int, int], int] = {}

        def topic_index(number: int, channel_id: int) -> int:
            if (number, channel_id) not in index:
                channel = self._files[number].channels.get(channel_id)
                if channel is None or (wanted is not None and channel[0] not in wanted):
                    return -1
                names.append(channel[0])
                index[number, channel_id] = len(names) - 1
            return index[number, channel_id]

        def decode(walked: _Walked):
            topic = walked.channels
            if len(topic):
                ids = np.flatnonzero(np.bincount(topic))
                which = np.full(int(ids[-1]) + 1, -1, np.int64)
                which[ids] = [topic_index(walked.chunk.file, c) for c in ids.tolist()]
                topic = which[topic]
            keep = topic >= 0
            return walked.buf, {'log_time_ns': walked.log_ns[keep], 'topic': topic[keep],
                                'offset': walked.offsets[keep], 'size': walked.sizes[keep]}
        yield from self._raw_merge(self._walk(decode, False), names)

    def _raw_merge(self, walked: Iterator, names: List[str]) -> Iterator[RawMessage]:
        merger, buffers = _Merger(), {}
        for k, ((chunk, decoded), watermark) in enumerate(zip(walked, self._watermarks())):
            if isinstance(decoded, str):
                self.warnings.append(decoded)
            else:
                buffers[k], columns = decoded
                columns['buffer'] = np.full(len(columns['log_time_ns']), k)
                merger.add('raw', columns)
            c = merger.release(watermark).get('raw')
            if c is None:
                continue
            for log_ns, topic, at, size, b in zip(*(c[n].tolist() for n in (
                    'log_time_ns', 'topic', 'offset', 'size', 'buffer'))):
                yield RawMessage(names[topic], log_ns, buffers[b][at:at + size].tobytes())
            held = set(np.unique(merger.pending('raw', 'buffer')).tolist())
            for b in [b for b in buffers if b not in held]:
                del buffers[b]


def _index_file(info: _File, number: int) -> None:
    """Schemas, channels and chunk positions of one file, from its summary or by a scan."""
    try:
        with open(info.path, 'rb') as stream:
            if stream.read(len(MAGIC)) != MAGIC:
                raise UserError(f'{info.path}: not a readable MCAP file (no MCAP magic)')
            if not _read_summary(stream, info, number):
                _scan(stream, info, number)
    except OSError as exc:
        raise UserError(f'{info.path}: not a readable MCAP file ({exc})') from None


def _channels_from_chunks(info: _File, most: int = 3) -> None:
    """Channels defined inside chunks (some writers do): read the first few chunks' records."""
    loader = _Loader([info])
    try:
        for chunk in sorted(info.chunks, key=lambda c: c.offset)[:most]:
            try:
                loader.load(_Chunk(chunk.start_ns, chunk.end_ns, 0, chunk.offset,
                                   chunk.length, chunk.raw))
            except _BadChunk:
                continue
            if info.channels:
                return
    finally:
        loader.close()
