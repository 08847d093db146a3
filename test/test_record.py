"""ros/replay.py ``record``: topics of a live replay over real DDS into an MCAP bag.

The recorded bag is read back with ``rosbags``, another library than the one that wrote it, and
compared message by message with the replayed one.
"""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
TOPICS = ['/odom', '/axlebox_2_right/imu/data_raw']
pytest.importorskip('rclpy')


def _env():
    # test_node.py uses domains 40..189 and 200..229: this test stays below 40.
    env = dict(os.environ, ROS_DOMAIN_ID=str(10 + os.getpid() % 30),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _cli(*args):
    return subprocess.Popen([sys.executable, '-m', 'train_rough_ros.app.cli', *args],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _read(bag_dir, topics):
    """topic -> [(header stamp ns, a field or two)] of each message, read with rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {t: [] for t in topics}
    with Reader(bag_dir) as reader:
        kinds = {c.topic: c.msgtype for c in reader.connections}
        wanted = [c for c in reader.connections if c.topic in topics]
        for connection, log_time_ns, raw in reader.messages(connections=wanted):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if connection.msgtype == 'nav_msgs/msg/Odometry':
                fields = (msg.pose.pose.position.x, msg.twist.twist.linear.x)
            else:
                fields = (msg.linear_acceleration.z, msg.header.frame_id)
            out[connection.topic].append((log_time_ns, stamp, fields))
    return out, kinds


def test_record_a_live_replay_into_a_bag_that_rosbags_reads(tmp_path):
    out = tmp_path / 'recorded'
    replay = _cli('replay', str(BAG), '--rate', '2', '--topics', *TOPICS, '--discovery-s', '20')
    record = None
    try:
        # The recorder looks for the topics' types on the graph for 3 s after it starts:
        # start it once the replay's publishers (which wait 20 s for a subscriber) are up.
        time.sleep(2.0)
        record = _cli('record', str(out), '--topics', *TOPICS)
        _, replay_err = replay.communicate(timeout=40)
        assert replay.returncode == 0, replay_err
        assert 'replayed 6602 messages' in replay_err
        time.sleep(1.0)                                 # the last messages on their way
        record.send_signal(signal.SIGTERM)              # how a launch system stops it
        _, record_err = record.communicate(timeout=20)
    finally:
        for process in (replay, record):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()
    assert record.returncode == 0, record_err
    assert f'into {out}' in record_err
    assert (out / 'metadata.yaml').is_file() and list(out.glob('*.mcap'))

    original, _ = _read(BAG, TOPICS)
    recorded, kinds = _read(out, TOPICS)
    assert kinds == {'/odom': 'nav_msgs/msg/Odometry',
                     '/axlebox_2_right/imu/data_raw': 'sensor_msgs/msg/Imu'}
    assert len(original['/odom']) == 601 and len(original[TOPICS[1]]) == 6001
    for topic in TOPICS:
        # Reliable QoS: every message, once, in order, with its content intact.
        assert [m[1:] for m in recorded[topic]] == [m[1:] for m in original[topic]], topic
        # Log times are the recorder's receive times: increasing, spread over the replay
        # (6 s of bag at twice real time).
        log_times = np.array([m[0] for m in recorded[topic]])
        assert np.all(np.diff(log_times) >= 0)
        assert 2.0 < (log_times[-1] - log_times[0]) * 1e-9 < 6.0
