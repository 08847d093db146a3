"""Vectorised CDR encoding and decoding of Imu, Odometry (bags, input) and PointStamped (output).

ROS 2 serialises messages as CDR (XCDR1, little endian: the 4-byte header ``00 01 00 00``),
each primitive aligned to its size counted from the end of that header. With a fixed
``frame_id`` every message of a topic has the same layout, so encoding a whole topic is one
numpy structured array: ~1 us per message instead of ~20 us through a generic serialiser.
Decoding is one compiled loop over messages anywhere in a buffer (a bag's chunk, or the
node's batch joined), ~10 ns a message: once the frame ids are padded the doubles sit at fixed
distances from a message's end, so its length gives the layout and the frame id's length
field checks it. The bag reader and the node use the same decoders. Layouts are checked
against ``rclpy.serialization`` and ``rosbags`` in ``test/test_bag.py``.
"""
from functools import lru_cache
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from ..jit import njit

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
                         frame_id: str, y: Optional[np.ndarray] = None) -> np.ndarray:
    """Encode PointStamped messages sharing one stamp; (n, itemsize) uint8, ``point.y = y`` (0).

    The node's output bins go out this way: thousands per second, each ~1 us here and through
    ``Publisher.publish(bytes)`` against ~15 us for building and serialising a message object.
    """
    records = _records(point_stamped_dtype(frame_id), np.full(len(x), stamp_ns), frame_id)
    records['point'][:, 0] = x
    records['point'][:, 2] = z
    if y is not None:
        records['point'][:, 1] = y
    return _serialised(records)


def read_string(raw: bytes, offset: int) -> Tuple[str, int]:
    """Return the CDR string whose length field is at or after ``offset``, and its end.

    ``offset`` counts from the start of the message (CDR header included), so the header's
    ``frame_id`` of any stamped message is ``read_string(raw, 12)``.
    """
    length_at = _align(offset - 4, 4) + 4
    n = int.from_bytes(raw[length_at:length_at + 4], 'little')
    return raw[length_at + 4:length_at + 4 + n - 1].decode(errors='replace'), length_at + 4 + n


# Once the frame ids are padded, the doubles of an Imu and an Odometry are aligned to 8, so
# the message length alone fixes where they are, counted from the end (imu_dtype,
# odometry_dtype): the decoders need no per-message layout, only a consistency check.
_IMU_EMPTY = imu_dtype('')
IMU_MIN_BYTES = _IMU_EMPTY.itemsize
_IMU_DOUBLES_BYTES = IMU_MIN_BYTES - _IMU_EMPTY.fields['orientation'][1]
IMU_ACCEL_Z_FROM_END = IMU_MIN_BYTES - (_IMU_EMPTY.fields['linear_acceleration'][1] + 16)
IMU_VARIANCE_FROM_END = IMU_MIN_BYTES - (
    _IMU_EMPTY.fields['linear_acceleration_covariance'][1] + 64)
_ODOM_EMPTY = odometry_dtype('', '')
ODOM_MIN_BYTES = _ODOM_EMPTY.itemsize
_ODOM_DOUBLES_BYTES = ODOM_MIN_BYTES - _ODOM_EMPTY.fields['position'][1]
ODOM_POSITION_X_FROM_END = _ODOM_DOUBLES_BYTES
ODOM_LINEAR_X_FROM_END = ODOM_MIN_BYTES - _ODOM_EMPTY.fields['linear'][1]
_HEADER_U32 = int.from_bytes(CDR_HEADER, 'little')
_FRAME_LEN_AT = 12             # CDR header, stamp (sec, nanosec), then header.frame_id


# Little-endian reads at any offset, byte by byte: a view per read (``buf[p:p + 8].view``)
# costs ~50 ns in numba; these inline to a few instructions.
@njit(cache=True, nogil=True, inline='always')
def _u32(buf, p):
    return (np.int64(buf[p]) | (np.int64(buf[p + 1]) << 8) | (np.int64(buf[p + 2]) << 16)
            | (np.int64(buf[p + 3]) << 24))


@njit(cache=True, nogil=True, inline='always')
def _f64(buf, p, bits, value):
    """Float64 at ``p``: its bytes go into ``bits`` (int64[1]), ``value`` views them."""
    bits[0] = _u32(buf, p) | (_u32(buf, p + 4) << 32)
    return value[0]


@njit(cache=True, nogil=True, inline='always')
def _stamp(buf, p):
    sec = _u32(buf, p + 4)
    sec = sec - (1 << 32) if sec >= (1 << 31) else sec          # int32
    return sec * 1_000_000_000 + _u32(buf, p + 8)


@njit(cache=True, nogil=True, inline='always')
def _framed(buf, p, size, min_bytes):
    """Whether ``size`` bytes at ``p`` can be a little-endian CDR message of this kind."""
    return not (size < min_bytes or (size - 4) % 8 != 0 or p < 0 or p + size > buf.shape[0]
                or _u32(buf, p) != _HEADER_U32)


@njit(cache=True, nogil=True)
def _imu_kernel(buf, offsets, sizes, expected, stamp_ns, accel, variance, status):
    """Per message: 0 decoded, 1 undecodable, 2 decodable with another frame id."""
    n_expected = expected.shape[0]
    bits = np.zeros(1, np.int64)
    value = bits.view(np.float64)
    for k in range(offsets.shape[0]):
        p, size = offsets[k], sizes[k]
        status[k] = 1
        if not _framed(buf, p, size, IMU_MIN_BYTES):
            continue
        if n_expected:
            status[k] = 2
            if _FRAME_LEN_AT + n_expected > size:
                continue
            same = True
            for i in range(n_expected):
                if buf[p + _FRAME_LEN_AT + i] != expected[i]:
                    same = False
                    break
            if not same:
                continue
            status[k] = 1
        # The frame id ends at 12 + its length (without the CDR header); padded to 8, that
        # is where the doubles start.
        if (_u32(buf, p + _FRAME_LEN_AT) + 12 + 7) // 8 * 8 != size - 4 - _IMU_DOUBLES_BYTES:
            continue
        stamp_ns[k] = _stamp(buf, p)
        accel[k] = _f64(buf, p + size - IMU_ACCEL_Z_FROM_END, bits, value)
        variance[k] = _f64(buf, p + size - IMU_VARIANCE_FROM_END, bits, value)
        status[k] = 0


@njit(cache=True, nogil=True)
def _odometry_kernel(buf, offsets, sizes, stamp_ns, distance, speed, status):
    """Per message: 0 decoded, 1 undecodable."""
    bits = np.zeros(1, np.int64)
    value = bits.view(np.float64)
    for k in range(offsets.shape[0]):
        p, size = offsets[k], sizes[k]
        status[k] = 1
        if not _framed(buf, p, size, ODOM_MIN_BYTES):
            continue
        # Offsets without the CDR header: frame id at 8, then the child frame id aligned 4.
        child_at = (min(_u32(buf, p + _FRAME_LEN_AT), size) + 12 + 3) // 4 * 4
        if child_at + 8 > size:
            continue
        child_end = child_at + 4 + _u32(buf, p + 4 + child_at)
        if (child_end + 7) // 8 * 8 != size - 4 - _ODOM_DOUBLES_BYTES:
            continue
        stamp_ns[k] = _stamp(buf, p)
        distance[k] = _f64(buf, p + size - ODOM_POSITION_X_FROM_END, bits, value)
        speed[k] = _f64(buf, p + size - ODOM_LINEAR_X_FROM_END, bits, value)
        status[k] = 0


def joined(messages: Sequence[bytes]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join serialised messages into one buffer: ``(buf, offsets, sizes)``."""
    sizes = np.fromiter((len(m) for m in messages), np.int64, len(messages))
    offsets = np.zeros(len(sizes), np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    return np.frombuffer(b''.join(messages), np.uint8), offsets, sizes


@lru_cache(maxsize=64)
def _expected_frame(frame_id: Optional[str]) -> np.ndarray:
    if frame_id is None:
        return np.zeros(0, np.uint8)
    text = frame_id.encode()
    return np.frombuffer((len(text) + 1).to_bytes(4, 'little') + text + b'\0', np.uint8)


def imu_fields(buf: np.ndarray, offsets: np.ndarray, sizes: np.ndarray,
               frame_id: Optional[str] = None):
    """Stamp, ``linear_acceleration.z``, its variance and a status per Imu message in ``buf``.

    ``offsets``/``sizes`` locate the messages (any sizes, any order). The status is 0 for
    decoded, 1 for undecodable (not little-endian CDR, or not an Imu's layout: the frame id's
    length must put the doubles where the message length says), 2 for a frame id other than
    ``frame_id`` (when given). Compiled: ~10 ns a message.
    """
    n = len(offsets)
    stamp_ns, status = np.zeros(n, np.int64), np.empty(n, np.uint8)
    accel, variance = np.zeros(n), np.zeros(n)
    _imu_kernel(buf, np.asarray(offsets, np.int64), np.asarray(sizes, np.int64),
                _expected_frame(frame_id), stamp_ns, accel, variance, status)
    return stamp_ns, accel, variance, status


def odometry_fields(buf: np.ndarray, offsets: np.ndarray, sizes: np.ndarray):
    """Stamp, ``pose.pose.position.x``, ``twist.twist.linear.x``, status per Odometry."""
    n = len(offsets)
    stamp_ns, status = np.zeros(n, np.int64), np.empty(n, np.uint8)
    distance, speed = np.zeros(n), np.zeros(n)
    _odometry_kernel(buf, np.asarray(offsets, np.int64), np.asarray(sizes, np.int64),
                     stamp_ns, distance, speed, status)
    return stamp_ns, distance, speed, status


class ImuColumns(NamedTuple):
    """Decoded Imu messages (:func:`decode_imu_at`)."""

    taken: np.ndarray                 # index of each decoded message among those given
    stamp_ns: np.ndarray
    accel_z_mps2: np.ndarray          # linear_acceleration.z
    variance_mps2_sq: np.ndarray      # linear_acceleration_covariance[8]
    undecodable: int                  # not little-endian CDR, or not an Imu's layout
    wrong_frame: int                  # decodable, but header.frame_id is not the expected one
    frame_ids: List[str]              # of the first decoded message


def frame_ids(buf: np.ndarray, offset: int, size: int, child: bool = False) -> List[str]:
    """``header.frame_id`` (and ``child_frame_id``) of the message at ``offset``."""
    raw = buf[offset:offset + size].tobytes()
    frame, end = read_string(raw, _FRAME_LEN_AT)
    return [frame, read_string(raw, end)[0]] if child else [frame]


def decode_imu_at(buf: np.ndarray, offsets: np.ndarray, sizes: np.ndarray,
                  frame_id: Optional[str] = None) -> ImuColumns:
    """Decode the Imu messages at ``offsets`` in ``buf``, leaving out bad ones (counted)."""
    stamp_ns, accel, variance, status = imu_fields(buf, offsets, sizes, frame_id)
    taken = np.flatnonzero(status == 0)
    wrong = int(np.count_nonzero(status == 2))
    if len(taken) < len(status):
        stamp_ns, accel, variance = stamp_ns[taken], accel[taken], variance[taken]
    frames = frame_ids(buf, int(offsets[taken[0]]), int(sizes[taken[0]])) if len(taken) else []
    return ImuColumns(taken, stamp_ns, accel, variance, len(status) - len(taken) - wrong,
                      wrong, frames)


class OdometryColumns(NamedTuple):
    """Decoded Odometry messages (:func:`decode_odometry_at`)."""

    taken: np.ndarray
    stamp_ns: np.ndarray
    distance_m: np.ndarray            # pose.pose.position.x
    speed_mps: np.ndarray             # twist.twist.linear.x
    undecodable: int
    frame_ids: List[str]              # frame id and child frame id of the first


def decode_odometry_at(buf: np.ndarray, offsets: np.ndarray,
                       sizes: np.ndarray) -> OdometryColumns:
    """Decode the Odometry messages at ``offsets`` in ``buf``, leaving out bad ones."""
    stamp_ns, distance, speed, status = odometry_fields(buf, offsets, sizes)
    taken = np.flatnonzero(status == 0)
    if len(taken) < len(status):
        stamp_ns, distance, speed = stamp_ns[taken], distance[taken], speed[taken]
    frames = frame_ids(buf, int(offsets[taken[0]]), int(sizes[taken[0]]), child=True) \
        if len(taken) else []
    return OdometryColumns(taken, stamp_ns, distance, speed, len(status) - len(taken), frames)


def odometry_offsets(raw: bytes) -> Tuple[int, int]:
    """Byte offsets of ``pose.pose.position.x`` and ``twist.twist.linear.x`` in ``raw``.

    Raises ValueError if ``raw`` is not a little-endian CDR ``nav_msgs/msg/Odometry``.
    """
    status = odometry_fields(np.frombuffer(raw, np.uint8), np.zeros(1, np.int64),
                             np.array([len(raw)]))[3]
    if status[0]:
        raise ValueError('not a nav_msgs/msg/Odometry in little-endian CDR')
    return len(raw) - ODOM_POSITION_X_FROM_END, len(raw) - ODOM_LINEAR_X_FROM_END


def decode_imu(messages: Sequence[bytes]) -> Dict[str, np.ndarray]:
    """Decode serialised Imu messages (undecodable ones left out, counted).

    Returns ``stamp_ns`` (n,), ``accel_z_mps2`` (n,), ``accel_variance`` (n,)
    (``linear_acceleration_covariance[8]``), ``frames`` (of the first) and ``undecodable``.
    """
    c = decode_imu_at(*joined([bytes(m) for m in messages]))
    return {'stamp_ns': c.stamp_ns, 'accel_z_mps2': c.accel_z_mps2,
            'accel_variance': c.variance_mps2_sq, 'frames': c.frame_ids,
            'undecodable': c.undecodable}


def decode_odometry(messages: Sequence[bytes]) -> Dict[str, np.ndarray]:
    """Decode serialised Odometry messages.

    Returns ``stamp_ns``, ``distance_m`` (``pose.position.x``), ``speed_mps``
    (``twist.linear.x``), ``frames`` and ``child_frames`` (of the first) and ``undecodable``.
    """
    c = decode_odometry_at(*joined([bytes(m) for m in messages]))
    return {'stamp_ns': c.stamp_ns, 'distance_m': c.distance_m, 'speed_mps': c.speed_mps,
            'frames': c.frame_ids[:1], 'child_frames': c.frame_ids[1:],
            'undecodable': c.undecodable}
