"""Replay a bag on its topics with its timing, and record topics into a bag (no ros2 CLI).

``replay``: the messages' raw CDR bytes go to ``Publisher.publish(bytes)`` at
``log_time / rate``, with ``/clock`` (``rosgraph_msgs/Clock``) every 10 ms of bag time for
``use_sim_time``. ``record``: subscribes raw to the given topics and writes a rosbag2 MCAP bag
(Foxglove and PlotJuggler open it) when stopped.
"""
import importlib
from pathlib import Path
import signal
import sys
import time
from typing import Dict, List, Optional, Sequence

from ..bag import _mcap_files, TopicData, write_bag
from ..errors import UserError


def message_class(type_name: str):
    """``sensor_msgs/msg/Imu`` -> the rclpy message class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _messages(bag_dir):
    """(log_time_ns, topic, type, raw bytes) in log-time order, from every file of the bag."""
    from mcap.reader import make_reader
    for path in _mcap_files(Path(bag_dir)):
        with open(path, 'rb') as stream:
            for schema, channel, message in make_reader(stream).iter_messages(
                    log_time_order=True):
                yield message.log_time, channel.topic, schema.name, message.data


def replay(bag_dir, rate: float = 1.0, loop: bool = False, clock: bool = True,
           topics: Optional[Sequence[str]] = None, node=None, max_loops: int = 0) -> int:
    """Publish the bag; returns the number of messages sent. Runs until done or Ctrl-C."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    if rate <= 0:
        raise UserError(f'--rate must be > 0, got {rate}')
    list(_mcap_files(Path(bag_dir)))             # a clear error for a path that is not a bag
    own = node is None
    if own:
        rclpy.init()
        node = rclpy.create_node('train_rough_replay')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    publishers: Dict[str, object] = {}
    clock_pub = node.create_publisher(Clock, '/clock', 10) if clock else None
    sent, loops = 0, 0
    try:
        while True:
            start_wall, start_bag, next_clock = time.monotonic(), None, 0
            for log_time, topic, type_name, data in _messages(bag_dir):
                if topics and topic not in topics:
                    continue
                if topic not in publishers:
                    publishers[topic] = node.create_publisher(message_class(type_name), topic,
                                                              qos)
                if start_bag is None:
                    start_bag = log_time
                    time.sleep(0.5)               # let subscribers match the new publishers
                    start_wall = time.monotonic()
                due = start_wall + (log_time - start_bag) * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0.002:
                    time.sleep(delay)
                if clock_pub is not None and log_time >= next_clock:
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = divmod(log_time, 1_000_000_000)
                    clock_pub.publish(msg)
                    next_clock = log_time + 10_000_000
                publishers[topic].publish(bytes(data))
                sent += 1
            loops += 1
            if not loop or (max_loops and loops >= max_loops):
                break
    except KeyboardInterrupt:
        pass
    finally:
        if own:
            node.destroy_node()
            rclpy.try_shutdown()
    return sent


def record(out_dir, topics: Sequence[str], duration_s: float = 0.0,
           discovery_s: float = 3.0) -> Path:
    """Record ``topics`` (types discovered on the graph) until Ctrl-C or ``duration_s``."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    out_dir = Path(out_dir)
    if (out_dir / 'metadata.yaml').exists():
        raise UserError(f'{out_dir}: a bag is already there')
    rclpy.init()
    node = rclpy.create_node('train_rough_record')
    stamps: Dict[str, List[int]] = {t: [] for t in topics}
    data: Dict[str, List[bytes]] = {t: [] for t in topics}
    types: Dict[str, str] = {}
    stop = {'now': False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    try:
        deadline = time.monotonic() + discovery_s
        while len(types) < len(topics) and time.monotonic() < deadline:
            for name, kinds in node.get_topic_names_and_types():
                if name in topics and name not in types:
                    types[name] = kinds[0]
            rclpy.spin_once(node, timeout_sec=0.1)
        missing = [t for t in topics if t not in types]
        if missing:
            raise UserError(f'topic {missing[0]} not found on the ROS graph')
        for topic in topics:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL
                             if topic.endswith('defects') else DurabilityPolicy.VOLATILE)

            def keep(raw, topic=topic):
                stamps[topic].append(node.get_clock().now().nanoseconds)
                data[topic].append(raw)
            node.create_subscription(message_class(types[topic]), topic, keep, qos, raw=True)
        end = time.monotonic() + duration_s if duration_s > 0 else float('inf')
        while not stop['now'] and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    import numpy as np
    written = [TopicData(t, types[t], np.array(stamps[t], dtype=np.int64), data[t])
               for t in topics if data.get(t)]
    if not written:
        raise UserError('nothing was received on the topics; no bag written')
    write_bag(out_dir, written)
    print(f'recorded {sum(len(t.stamp_ns) for t in written)} messages into {out_dir}',
          file=sys.stderr)
    return out_dir
