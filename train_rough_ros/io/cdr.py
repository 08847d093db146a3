"""Vectorised CDR encoding and decoding of Imu, Odometry (bags, input) and PointStamped (output).

ROS 2 serialises messages as CDR (XCDR1, little endian: the 4-byte header ``00 01 00 00``),
each primitive aligned to its size counted from the end of that header. With a fixed
``frame_id`` every message of a topic has the same layout, so a whole topic is one numpy
structured array: ~1 us per message instead of ~20 us through a generic serialiser. Layouts are
checked against ``rclpy.serialization`` and ``rosbags`` in ``test/test_bag.py``.
"""
from functools import lru_cache
from typing import Dict

import numpy as np

CDR_HEADER = b'\x00\x01\x00\x00'


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def _string_field(offset: int, text: bytes):
    """Length (uint32, aligned 4) + bytes + NUL; returns (length offset, data offset, end)."""
    length_at = _align(offset, 4)
    data_at = length_at + 4
    return length_at, data_at, data_at + len(text) + 1


@lru_cache(maxsize=256)
def imu_dtype(frame_id: str) -> np.dtype:
    """Structured dtype of one CDR-encoded ``sensor_msgs/msg/Imu`` with this ``frame_id``."""
    frame = frame_id.encode()
    _, data_at, end = _string_field(8, frame)
    doubles = _align(end, 8)
    names = ['sec', 'nanosec', 'frame_len', 'frame', 'orientation', 'orientation_covariance',
             'angular_velocity', 'angular_velocity_covariance', 'linear_acceleration',
             'linear_acceleration_covariance']
    formats = ['<i4', '<u4', '<u4', f'S{len(frame) + 1}', ('<f8', 4), ('<f8', 9), ('<f8', 3),
               ('<f8', 9), ('<f8', 3), ('<f8', 9)]
    offsets = [0, 4, 8, data_at, doubles, doubles + 32, doubles + 104, doubles + 128,
               doubles + 200, doubles + 224]
    return np.dtype({'names': names, 'formats': formats, 'offsets': [o + 4 for o in offsets],
                     'itemsize': 4 + doubles + 296})


@lru_cache(maxsize=64)
def odometry_dtype(frame_id: str, child_frame_id: str) -> np.dtype:
    """Structured dtype of one CDR-encoded ``nav_msgs/msg/Odometry``."""
    frame, child = frame_id.encode(), child_frame_id.encode()
    _, frame_at, end = _string_field(8, frame)
    child_len_at, child_at, end = _string_field(end, child)
    doubles = _align(end, 8)
    names = ['sec', 'nanosec', 'frame_len', 'frame', 'child_len', 'child', 'position',
             'orientation', 'pose_covariance', 'linear', 'angular', 'twist_covariance']
    formats = ['<i4', '<u4', '<u4', f'S{len(frame) + 1}', '<u4', f'S{len(child) + 1}',
               ('<f8', 3), ('<f8', 4), ('<f8', 36), ('<f8', 3), ('<f8', 3), ('<f8', 36)]
    offsets = [0, 4, 8, frame_at, child_len_at, child_at, doubles, doubles + 24, doubles + 56,
               doubles + 344, doubles + 368, doubles + 392]
    return np.dtype({'names': names, 'formats': formats, 'offsets': [o + 4 for o in offsets],
                     'itemsize': 4 + doubles + 680})


@lru_cache(maxsize=16)
def point_stamped_dtype(frame_id: str) -> np.dtype:
    """Structured dtype of one CDR-encoded ``geometry_msgs/msg/PointStamped``."""
    frame = frame_id.encode()
    _, data_at, end = _string_field(8, frame)
    doubles = _align(end, 8)
    return np.dtype({'names': ['sec', 'nanosec', 'frame_len', 'frame', 'point'],
                     'formats': ['<i4', '<u4', '<u4', f'S{len(frame) + 1}', ('<f8', 3)],
                     'offsets': [o + 4 for o in (0, 4, 8, data_at, doubles)],
                     'itemsize': 4 + doubles + 24})


def _records(dtype: np.dtype, stamp_ns: np.ndarray, frame_id: str) -> np.ndarray:
    """Return zeroed records of ``dtype`` with the header filled in: stamp, ``frame_id``."""
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    records = np.zeros(len(stamp_ns), dtype=dtype)
    records['sec'] = stamp_ns // 1_000_000_000
    records['nanosec'] = stamp_ns % 1_000_000_000
    records['frame_len'] = len(frame_id.encode()) + 1
    records['frame'] = frame_id.encode()
    return records


def _serialised(records: np.ndarray) -> np.ndarray:
    """Return the records as (n, itemsize) uint8 rows, each starting with the CDR header."""
    raw = records.view(np.uint8).reshape(len(records), records.dtype.itemsize)
    raw[:, :4] = np.frombuffer(CDR_HEADER, dtype=np.uint8)
    return raw


def encode_imu(stamp_ns: np.ndarray, accel_z_mps2: np.ndarray, frame_id: str,
               accel_variance: float = 0.0) -> np.ndarray:
    """Encode Imu messages; returns a (n, itemsize) uint8 array, one message per row.

    Only ``linear_acceleration.z`` carries data (vertical specific force, REP 145); the
    orientation is marked unavailable (``orientation_covariance[0] = -1``), the unknown angular
    rate too, and ``linear_acceleration_covariance[8]`` holds the noise variance if known.
    """
    records = _records(imu_dtype(frame_id), stamp_ns, frame_id)
    records['orientation'][:, 3] = 1.0
    records['orientation_covariance'][:, 0] = -1.0
    records['angular_velocity_covariance'][:, 0] = -1.0
    records['linear_acceleration'][:, 2] = accel_z_mps2
    records['linear_acceleration_covariance'][:, 8] = accel_variance
    return _serialised(records)


def encode_odometry(stamp_ns: np.ndarray, distance_m: np.ndarray, speed_mps: np.ndarray,
                    frame_id: str = 'odom', child_frame_id: str = 'base_link') -> np.ndarray:
    """Encode Odometry messages: ``pose.position.x`` distance, ``twist.linear.x`` speed."""
    records = _records(odometry_dtype(frame_id, child_frame_id), stamp_ns, frame_id)
    records['child_len'] = len(child_frame_id.encode()) + 1
    records['child'] = child_frame_id.encode()
    records['position'][:, 0] = distance_m
    records['orientation'][:, 3] = 1.0
    records['linear'][:, 0] = speed_mps
    return _serialised(records)


def encode_point_stamped(stamp_ns: int, x: np.ndarray, z: np.ndarray,
                         frame_id: str) -> np.ndarray:
    """Encode PointStamped messages sharing one stamp; (n, itemsize) uint8, ``point.y = 0``.

    The node's output bins go out this way: thousands per second, each ~1 us here and through
    ``Publisher.publish(bytes)`` against ~15 us for building and serialising a message object.
    """
    records = _records(point_stamped_dtype(frame_id), np.full(len(x), stamp_ns), frame_id)
    records['point'][:, 0] = x
    records['point'][:, 2] = z
    return _serialised(records)


def _read_string(raw: bytes, offset: int):
    length_at = _align(offset - 4, 4) + 4
    n = int.from_bytes(raw[length_at:length_at + 4], 'little')
    return raw[length_at + 4:length_at + 4 + n - 1].decode(), length_at + 4 + n


def decode_imu(messages) -> Dict[str, np.ndarray]:
    """Decode CDR Imu messages (bytes, or :class:`MessageRefs`).

    Returns ``stamp_ns`` (n,), ``accel_z_mps2`` (n,), ``accel_variance`` (n,)
    (``linear_acceleration_covariance[8]``) and ``frames``, the distinct frame ids.
    """
    def fields(dtype):
        return {'accel_z_mps2': dtype.fields['linear_acceleration'][1] + 16,
                'accel_variance': dtype.fields['linear_acceleration_covariance'][1] + 64}
    return _decode(messages, lambda raw: imu_dtype(_read_string(raw, 12)[0]), fields)


def decode_odometry(messages) -> Dict[str, np.ndarray]:
    """Decode CDR Odometry messages.

    Returns ``stamp_ns``, ``distance_m`` (``pose.position.x``), ``speed_mps``
    (``twist.linear.x``), ``frames`` and ``child_frames``.
    """
    def dtype_of(raw):
        frame, end = _read_string(raw, 12)
        child, _ = _read_string(raw, end)
        return odometry_dtype(frame, child)

    def fields(dtype):
        return {'distance_m': dtype.fields['position'][1],
                'speed_mps': dtype.fields['linear'][1]}
    return _decode(messages, dtype_of, fields)


def gather(buf: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """Bytes ``buf[s:s + size]`` for every ``s`` in ``starts``, as a (n, size) uint8 array.

    A gather over a sliding-window view: one index per message, not one per byte.
    """
    return np.lib.stride_tricks.sliding_window_view(buf, size)[starts]


class MessageRefs:
    """Equal-size messages inside one decompressed chunk: the buffer and their start offsets."""

    def __init__(self, buf: np.ndarray, starts: np.ndarray, size: int):
        self.buf, self.starts, self.size = buf, starts, size

    def __len__(self) -> int:
        return len(self.starts)

    def first(self) -> bytes:
        """Return the first message's bytes."""
        return bytes(self.buf[self.starts[0]:self.starts[0] + self.size])

    def field(self, offset: int, dtype: np.dtype) -> np.ndarray:
        """One field of every message, gathered without copying the rest."""
        raw = gather(self.buf, self.starts + offset, dtype.itemsize)
        return raw.view(dtype.base).reshape((len(self.starts),) + dtype.shape)

    def blocks(self) -> np.ndarray:
        """All messages as a (n, size) uint8 array."""
        return gather(self.buf, self.starts, self.size)


def _decode(messages, dtype_of, fields_of) -> Dict[str, np.ndarray]:
    """Decode messages: bytes, or :class:`MessageRefs` of equal-size messages in a chunk.

    ``fields_of(dtype)`` names the float64 fields wanted and their byte offsets; they and the
    stamp are gathered in one pass (24-40 bytes per message, not the whole message). The
    frame ids of the first message of each group are returned as ``frames`` (and
    ``child_frames``).
    """
    if not len(messages):
        raise ValueError('no messages')
    if isinstance(messages[0], MessageRefs):
        refs = [m for m in messages if len(m)]
    else:
        by_length: Dict[int, list] = {}
        for message in messages:
            by_length.setdefault(len(message), []).append(bytes(message))
        refs = [MessageRefs(np.frombuffer(b''.join(group), dtype=np.uint8),
                            np.arange(len(group)) * length, length)
                for length, group in by_length.items()]
    columns: Dict[str, list] = {}
    frames, children = [], []
    for ref in refs:
        head = ref.first()
        if head[:4] != CDR_HEADER:
            raise ValueError('not little-endian CDR')
        dtype = dtype_of(head)
        if dtype.itemsize != ref.size:
            raise ValueError('message length does not match its layout')
        wanted = fields_of(dtype)
        stamps = gather(ref.buf, ref.starts + 4, 8).view('<u4')    # sec, nanosec
        columns.setdefault('stamp_ns', []).append(
            stamps[:, 0].astype(np.int64) * 1_000_000_000 + stamps[:, 1])
        for name, offset in wanted.items():
            columns.setdefault(name, []).append(
                gather(ref.buf, ref.starts + offset, 8).view('<f8')[:, 0])
        frames.append(_read_string(head, 12)[0])
        if 'child' in dtype.names:
            children.append(_read_string(head, _read_string(head, 12)[1])[0])
    out = {name: np.concatenate(parts) for name, parts in columns.items()}
    out['frames'] = list(dict.fromkeys(frames))
    if children:
        out['child_frames'] = list(dict.fromkeys(children))
    return out
