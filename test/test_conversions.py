"""The node's raw CDR paths: batch Imu decoding and PointStamped encoding, against rclpy."""
import numpy as np
import pytest

from train_rough_ros.io import cdr

serialization = pytest.importorskip('rclpy.serialization')
conversions = pytest.importorskip('train_rough_ros.ros.conversions')


def _imu(stamp_ns: int, accel_z: float, frame: str) -> bytes:
    from sensor_msgs.msg import Imu
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame
    msg.linear_acceleration.z = accel_z
    return serialization.serialize_message(msg)


@pytest.mark.parametrize('frame', ['', 'a', 'axlebox_1_left', 'axlebox_10_right_x'])
def test_batch_decoding_reads_what_rclpy_wrote(frame):
    raws = [_imu(1_700_000_000_000_000_000 + k * 1_000_000, 9.81 + k, frame) for k in range(5)]
    out = conversions.decode_imu_batch(raws, frame)
    assert out.undecodable == 0 and out.wrong_frame == 0
    assert np.array_equal(out.stamp_ns, 1_700_000_000_000_000_000 + np.arange(5) * 1_000_000)
    assert np.array_equal(out.accel_z_mps2, 9.81 + np.arange(5))


def test_wrong_frames_and_garbage_are_counted_and_left_out():
    good = [_imu(10 + k, 1.0, 'axlebox_1_left') for k in range(3)]
    same_length = _imu(99, 2.0, 'axlebox_1_righ')           # same size, other sensor
    other_length = _imu(98, 3.0, 'axlebox_2_right')
    garbage = [b'\x01\x02', b'\x00\x01\x00\x00' + bytes(400), bytes(len(good[0]))]
    out = conversions.decode_imu_batch(good + [same_length, other_length] + garbage,
                                       'axlebox_1_left')
    assert list(out.accel_z_mps2) == [1.0, 1.0, 1.0] and list(out.taken) == [0, 1, 2]
    assert out.wrong_frame == 3          # two other sensors; 404 zero bytes: a valid-length Imu
    assert out.undecodable == 2          # too short; not CDR
    assert len(conversions.decode_imu_batch([], 'x').stamp_ns) == 0


@pytest.mark.parametrize('frame', ['track', 'a', 'abcd', 'a_longer_frame_id'])
def test_point_stamped_bytes_equal_rclpy_serialisation(frame):
    from geometry_msgs.msg import PointStamped
    raw = cdr.encode_point_stamped(5_000_000_007, np.array([12.34, 56.0]),
                                   np.array([-1e-4, 2e-5]), frame)
    msgs = [serialization.deserialize_message(row.tobytes(), PointStamped) for row in raw]
    assert msgs[0].header.stamp.sec == 5 and msgs[0].header.stamp.nanosec == 7
    assert [m.point.x for m in msgs] == [12.34, 56.0]
    assert [m.point.z for m in msgs] == [-1e-4, 2e-5]
    assert msgs[1].header.frame_id == frame and msgs[1].point.y == 0.0
    # Same layout (rclpy's padding bytes are arbitrary, so compare lengths, not bytes).
    assert len(serialization.serialize_message(msgs[0])) == raw.shape[1]
