"""Bags: written by us, read by rosbags and by mcap_ros2; CDR layout equal to rclpy's."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from train_rough_ros.io import cdr
from train_rough_ros.io.bag import read_bag
from train_rough_ros.errors import UserError

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
SENSORS = [f'axlebox_{j}_{s}' for j in range(1, 5) for s in ('left', 'right')]


def test_metadata_lists_every_topic():
    info = yaml.safe_load((BAG / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {f'/{s}/imu/data_raw' for s in SENSORS} | {'/odom'}
    assert sum(t['message_count'] for t in topics.values()) == info['message_count']


def test_rosbags_reads_it():
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    stamps = {}
    with Reader(BAG) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamps.setdefault(connection.topic, []).append(
                msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            if connection.msgtype == 'sensor_msgs/msg/Imu':
                assert msg.header.frame_id == connection.topic.split('/')[1]
                assert msg.orientation_covariance[0] == -1.0
                assert msg.linear_acceleration_covariance[8] == pytest.approx(0.05 ** 2)
    assert types['/odom'] == 'nav_msgs/msg/Odometry'
    for sensor in SENSORS:
        topic = f'/{sensor}/imu/data_raw'
        assert types[topic] == 'sensor_msgs/msg/Imu' and counts[topic] == 6001
        dt = np.diff(stamps[topic])
        assert np.all(dt > 0) and np.allclose(dt, 1e-3, atol=1e-6)
    assert np.allclose(np.diff(stamps['/odom']), 1e-2, atol=1e-6)


def test_mcap_ros2_reads_it():
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    (path,) = BAG.glob('*.mcap')
    counts, previous = {}, {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for _, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert stamp == message.log_time
            assert stamp > previous.get(channel.topic, -1)
            previous[channel.topic] = stamp
            if channel.topic == '/odom':
                assert msg.child_frame_id == 'base_link'
    assert counts['/odom'] == 601 and all(counts[f'/{s}/imu/data_raw'] == 6001 for s in SENSORS)


def test_our_reader_agrees_with_rosbags():
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    ours = read_bag(BAG)
    topic = '/axlebox_3_right/imu/data_raw'
    with Reader(BAG) as reader:
        connection = [c for c in reader.connections if c.topic == topic]
        theirs = [store.deserialize_cdr(raw, connection[0].msgtype).linear_acceleration.z
                  for _, _, raw in reader.messages(connections=connection)]
    assert np.array_equal(ours.imu[topic].accel_z_mps2, np.array(theirs))
    assert ours.odom.distance_m[-1] == pytest.approx(120.0, abs=0.01)


def test_cdr_layout_equals_rclpy_serialisation():
    rclpy_serialization = pytest.importorskip('rclpy.serialization')
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu
    raw = cdr.encode_imu(np.array([5_000_000_007]), np.array([9.81]), 'axlebox_1_left',
                         0.0025)[0].tobytes()
    msg = rclpy_serialization.deserialize_message(raw, Imu)
    assert msg.header.stamp.sec == 5 and msg.header.stamp.nanosec == 7
    assert msg.header.frame_id == 'axlebox_1_left' and msg.linear_acceleration.z == 9.81
    assert len(rclpy_serialization.serialize_message(msg)) == len(raw)
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = 'map', 'axle_ref'
    odom.pose.pose.position.x, odom.twist.twist.linear.x = 12.5, 19.5
    decoded = cdr.decode_odometry([rclpy_serialization.serialize_message(odom)])
    assert decoded['distance_m'][0] == 12.5 and decoded['speed_mps'][0] == 19.5
    assert decoded['child_frames'] == ['axle_ref'] and decoded['frames'] == ['map']


def test_not_a_bag_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match='not a rosbag2 bag'):
        read_bag(tmp_path)
    with pytest.raises(UserError, match='no such bag'):
        read_bag(tmp_path / 'missing')
    fake = tmp_path / 'fake'
    fake.mkdir()
    (fake / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'storage_identifier': 'mcap', 'relative_file_paths': ['fake_0.mcap']}}))
    (fake / 'fake_0.mcap').write_bytes(b'this is not mcap')
    with pytest.raises(UserError, match='not a readable MCAP'):
        read_bag(fake)
    with pytest.raises(UserError, match='not in the bag'):
        read_bag(BAG, imu_topics=['/nope/imu/data_raw'])
    with pytest.raises(UserError, match='expected sensor_msgs/msg/Imu'):
        read_bag(BAG, imu_topics=['/odom'])
    assert Path(BAG).is_dir()
