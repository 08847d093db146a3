"""Raw CDR <-> values for the node's hot paths, and the output messages.

Callbacks subscribe with ``raw=True`` and read the few fields they need straight from the
serialised bytes (about 1 us, against ~18 us for rclpy's deserialisation of an Imu).
"""
import struct
from typing import Dict, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped

from ..cdr import imu_dtype, odometry_dtype, _read_string

_STAMP = struct.Struct('<iI')
_DOUBLE = struct.Struct('<d')


class ImuReader:
    """Reads stamp and ``linear_acceleration.z`` of Imu messages of one frame-id length."""

    def __init__(self):
        self._layouts: Dict[int, Tuple[int, int]] = {}

    def read(self, raw: bytes) -> Tuple[int, float, float]:
        """Return ``(stamp_ns, accel_z_mps2, variance)`` of one serialised Imu."""
        layout = self._layouts.get(len(raw))
        if layout is None:
            dtype = imu_dtype(_read_string(raw, 12)[0])
            if dtype.itemsize != len(raw):
                raise ValueError('not a sensor_msgs/msg/Imu in little-endian CDR')
            layout = (dtype.fields['linear_acceleration'][1] + 16,
                      dtype.fields['linear_acceleration_covariance'][1] + 64)
            self._layouts[len(raw)] = layout
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        return (sec * 1_000_000_000 + nanosec, _DOUBLE.unpack_from(raw, layout[0])[0],
                _DOUBLE.unpack_from(raw, layout[1])[0])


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


def point(stamp, chainage_m: float, roughness_m: float, frame_id: str) -> PointStamped:
    """One output bin: ``point.x`` chainage (m), ``point.z`` roughness (m)."""
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point.x = float(chainage_m)
    msg.point.z = float(roughness_m)
    return msg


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
