"""Raw CDR <-> values for the node's hot paths, and the output messages.

The node takes its inputs as serialised bytes (``raw=True``) and reads the few fields it needs
straight from them (well under 1 us a message, against ~18 us for rclpy's deserialisation of
an Imu); its output bins go out as bytes too (:func:`train_rough_ros.io.cdr.encode_point_stamped`).
"""
import struct
from typing import Dict, NamedTuple, Sequence, Tuple

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..io.cdr import CDR_HEADER, imu_dtype, odometry_dtype, _read_string

_STAMP = struct.Struct('<iI')
_DOUBLE = struct.Struct('<d')


class ImuDecodeResult(NamedTuple):
    """What :func:`decode_imu_batch` made of a batch of serialised Imu messages."""

    stamp_ns: np.ndarray
    accel_z_mps2: np.ndarray
    taken: np.ndarray                 # index of each decoded message in the input
    undecodable: int                  # not little-endian CDR, or too short for an Imu
    wrong_frame: int                  # decodable but ``header.frame_id`` is not the expected


# After the header the doubles of an Imu are aligned to 8: once the frame id is padded, the
# message length alone fixes where they are, counted from the end (the layout of imu_dtype).
_EMPTY_FRAME = imu_dtype('')
_MIN_IMU_BYTES = _EMPTY_FRAME.itemsize
_ACCEL_Z_FROM_END = _MIN_IMU_BYTES - (_EMPTY_FRAME.fields['linear_acceleration'][1] + 16)


def decode_imu_batch(raws: Sequence[bytes], frame_id: str = '') -> ImuDecodeResult:
    """Stamps and ``linear_acceleration.z`` of serialised Imu messages, vectorised.

    Messages are grouped by length (one layout each) and read as one uint8 array per group,
    ~0.2 us per message. With ``frame_id`` given, messages with another frame id are counted
    and left out: a miswired sensor must not feed the wrong wheel.
    """
    stamps, values, taken = [], [], []
    undecodable = wrong = 0
    expected = None
    if frame_id:
        text = frame_id.encode()
        expected = np.frombuffer(struct.pack('<I', len(text) + 1) + text + b'\0', np.uint8)
    by_length: Dict[int, list] = {}
    for k, raw in enumerate(raws):
        by_length.setdefault(len(raw), []).append(k)
    header = np.frombuffer(CDR_HEADER, np.uint8)
    for length, index in by_length.items():
        if length < _MIN_IMU_BYTES or (length - 4) % 8:
            undecodable += len(index)
            continue
        blocks = np.frombuffer(b''.join(raws[k] for k in index), np.uint8).reshape(-1, length)
        ok = (blocks[:, :4] == header).all(axis=1)
        undecodable += int((~ok).sum())
        if expected is not None:
            same = np.zeros(len(index), bool) if 12 + len(expected) > length else \
                (blocks[:, 12:12 + len(expected)] == expected).all(axis=1)
            wrong += int((ok & ~same).sum())
            ok &= same
        blocks = blocks[ok]
        taken.append(np.asarray(index)[ok])
        sec_nsec = blocks[:, 4:12].copy().view('<u4')
        stamps.append(sec_nsec[:, 0].astype(np.int64) * 1_000_000_000 + sec_nsec[:, 1])
        at = length - _ACCEL_Z_FROM_END
        values.append(blocks[:, at:at + 8].copy().view('<f8')[:, 0])
    if not stamps:
        return ImuDecodeResult(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, int),
                               undecodable, wrong)
    return ImuDecodeResult(np.concatenate(stamps), np.concatenate(values),
                           np.concatenate(taken), undecodable, wrong)


class OdometryReader:
    """Reads stamp, ``pose.pose.position.x`` and ``twist.twist.linear.x`` of Odometry."""

    def __init__(self):
        self._layouts: Dict[int, Tuple[int, int]] = {}

    def read(self, raw: bytes) -> Tuple[int, float, float]:
        """Return ``(stamp_ns, distance_m, speed_mps)`` of one serialised Odometry."""
        layout = self._layouts.get(len(raw))
        if layout is None:
            frame, end = _read_string(raw, 12)
            child, _ = _read_string(raw, end)
            dtype = odometry_dtype(frame, child)
            if dtype.itemsize != len(raw):
                raise ValueError('not a nav_msgs/msg/Odometry in little-endian CDR')
            layout = (dtype.fields['position'][1], dtype.fields['linear'][1])
            self._layouts[len(raw)] = layout
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        return (sec * 1_000_000_000 + nanosec, _DOUBLE.unpack_from(raw, layout[0])[0],
                _DOUBLE.unpack_from(raw, layout[1])[0])


def status(name: str, level: int, message: str, values: Dict[str, object],
           hardware_id: str = '') -> DiagnosticStatus:
    """Build a DiagnosticStatus with its key-values as strings."""
    s = DiagnosticStatus()
    s.level = level
    s.name, s.message, s.hardware_id = name, message, hardware_id
    s.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return s


def _text(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def defect_array(stamp, defect, level: int) -> DiagnosticArray:
    """One detected defect as a DiagnosticArray with one status (``defect/<rail>``)."""
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status(f'defect/{defect.rail}', level,
                           f'{defect.kind} at {defect.chainage_m:.2f} m, depth '
                           f'{defect.depth_m * 1e3:.2f} mm',
                           {'chainage_m': defect.chainage_m, 'rail': defect.rail,
                            'kind': defect.kind, 'depth_m': defect.depth_m,
                            'length_m': defect.length_m, 'score': defect.score})]
    return array
