"""Raw CDR <-> values for the node's hot paths, and the output messages.

The node takes its inputs as serialised bytes (``raw=True``) and reads the few fields it needs
straight from them (well under 1 us a message, against ~18 us for rclpy's deserialisation of
an Imu); its output bins go out as bytes too (:func:`train_rough_ros.io.cdr.encode_point_stamped`).
"""
import struct
from typing import Dict, NamedTuple, Sequence, Tuple

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..io import cdr

_STAMP = struct.Struct('<iI')
_DOUBLE = struct.Struct('<d')


class ImuDecodeResult(NamedTuple):
    """What :func:`decode_imu_batch` made of a batch of serialised Imu messages."""

    stamp_ns: np.ndarray
    accel_z_mps2: np.ndarray
    taken: np.ndarray                 # index of each decoded message in the input
    undecodable: int                  # not little-endian CDR, or too short for an Imu
    wrong_frame: int                  # decodable but ``header.frame_id`` is not the expected
    variance_mps2_sq: np.ndarray      # linear_acceleration_covariance[8] (0: not given)


def decode_imu_batch(raws: Sequence[bytes], frame_id: str = '') -> ImuDecodeResult:
    """Stamps and ``linear_acceleration.z`` of serialised Imu messages.

    Decoded by :func:`cdr.decode_imu_at` (the bag reader's decoder, compiled), ~0.1 us per
    message. With ``frame_id`` given, messages with another frame id are counted and left
    out: a miswired sensor must not feed the wrong wheel.
    """
    if not len(raws):
        return ImuDecodeResult(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, int), 0, 0,
                               np.zeros(0))
    c = cdr.decode_imu_at(*cdr.joined(raws), frame_id or None)
    return ImuDecodeResult(c.stamp_ns, c.accel_z_mps2, c.taken, c.undecodable, c.wrong_frame,
                           c.variance_mps2_sq)


class OdometryReader:
    """Reads stamp, ``pose.pose.position.x`` and ``twist.twist.linear.x`` of Odometry."""

    def __init__(self):
        self._layouts: Dict[int, Tuple[int, int]] = {}

    def read(self, raw: bytes) -> Tuple[int, float, float]:
        """Return ``(stamp_ns, distance_m, speed_mps)`` of one serialised Odometry."""
        layout = self._layouts.get(len(raw))
        if layout is None:
            layout = self._layouts[len(raw)] = cdr.odometry_offsets(raw)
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


def quality_array(stamp, stretches, level: int) -> DiagnosticArray:
    """Stretches ``(from_m, to_m, rail, reason)`` where the estimate does not hold.

    One status each (``quality/<rail>``), as ``quality.csv`` lists them.
    """
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status(f'quality/{rail}', level, f'{reason} from {lo:.2f} to {hi:.2f} m',
                           {'from_m': lo, 'to_m': hi, 'rail': rail, 'reason': reason})
                    for lo, hi, rail, reason in stretches]
    return array


def defect_array(stamp, defect, level: int) -> DiagnosticArray:
    """One detected defect as a DiagnosticArray with one status (``defect/<rail>``)."""
    array = DiagnosticArray()
    array.header.stamp = stamp
    values = {'chainage_m': defect.chainage_m, 'rail': defect.rail, 'kind': defect.kind,
              'depth_m': defect.depth_m, 'length_m': defect.length_m, 'score': defect.score}
    what = f'{defect.kind} at {defect.chainage_m:.2f} m, depth {defect.depth_m * 1e3:.2f} mm'
    if defect.kind == 'void':          # voided sleepers: how many
        values['sleepers'] = defect.sleepers
        what += f', {defect.sleepers} sleeper(s)'
    elif defect.significance == defect.significance:        # known (not NaN)
        # How far above its background it stood, and what the background was.
        values.update(significance=defect.significance, threshold=defect.threshold,
                      background_m=defect.background_m)
        what += f', {defect.significance:.1f} x its background ({defect.threshold:.1f} alerts)'
    array.status = [status(f'defect/{defect.rail}', level, what, values)]
    return array


def wheel_flat_array(stamp, wheel_name: str, rail: str, flat, level: int) -> DiagnosticArray:
    """Build a wheel flat's alert: one status ``defect/wheel/<wheel>``, kind ``wheel_flat``.

    A wheel's defect, not the rail's: ``chainage_m`` one of its strikes (then every
    circumference), as ``wheel_flats.csv`` has it.
    """
    array = DiagnosticArray()
    array.header.stamp = stamp
    values = {'kind': 'wheel_flat', 'wheel': wheel_name, 'rail': rail,
              'chainage_m': flat.chainage_m, 'position_m': flat.position_m,
              'depth_m': flat.depth_m, 'length_m': flat.length_m, 'impact_m': flat.impact_m,
              'significance': flat.significance}
    what = (f'wheel_flat on {wheel_name}: {flat.depth_m * 1e3:.2f} mm deep, '
            f'{flat.length_m * 1e3:.0f} mm long, striking at {flat.chainage_m:.2f} m')
    array.status = [status(f'defect/wheel/{wheel_name}', level, what, values)]
    return array


def wheel_status(name: str, level: int, estimate, condition) -> DiagnosticStatus:
    """One wheel's condition (``/diagnostics``): circumference, polygon, flats, worst band."""
    from ..analysis.wheels_csv import worst_excess_db
    excess_db = worst_excess_db(condition)
    values = {'detected': bool(estimate.detected), 'circumference (m)': condition.circumference_m,
              'revolutions': float(estimate.revolutions),
              'polygon order': condition.polygon_order if condition.polygon_found else 'none',
              'polygon amplitude (m)': condition.polygon_amplitude_m
              if condition.polygon_found else 0.0,
              'flats': len(condition.flats),
              'worst band above ISO 3095 (dB)': excess_db if np.isfinite(excess_db) else 'n/a'}
    message = (f'{len(condition.flats)} flat(s)' if condition.flats else
               f'polygon order {condition.polygon_order}' if condition.polygon_found else 'OK')
    return status(name, level, message, values)
