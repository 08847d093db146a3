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
from typing import Dict, Iterator, List, NamedTuple, Optional, Sequence

from ..background import in_background
from ..io.bag import TopicData, write_bag
from ..io.mcap_stream import BagStream
from ..errors import UserError
from .transport import use_packaged_profile


def message_class(type_name: str):
    """``sensor_msgs/msg/Imu`` -> the rclpy message class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _messages(bag_dir):
    """(log_time_ns, topic, type, raw bytes) in log-time order, from every file of the bag.

    Through :class:`BagStream`'s chunk walk: multi-file bags, folders without
    ``metadata.yaml``, bare ``.mcap`` files and files cut short replay too.
    """
    stream = BagStream(bag_dir)
    for warning in stream.warnings:                  # a file cut short: what is recovered
        print(f'replay: {warning}', file=sys.stderr)
    told = len(stream.warnings)
    types = stream.topic_types
    for message in stream.messages():
        yield message.log_time_ns, message.topic, types.get(message.topic, ''), message.data
    for warning in stream.warnings[told:]:           # chunks skipped on the way
        print(f'replay: {warning}', file=sys.stderr)


def _topics(bag_dir) -> Dict[str, str]:
    """Topic -> type name of every channel of the bag."""
    return dict(BagStream(bag_dir).topic_types)


def _batched(messages: Iterator, size: int) -> Iterator[list]:
    chunk = []
    for message in messages:
        chunk.append(message)
        if len(chunk) >= size:
            yield chunk
            chunk = []
    yield chunk


def _prefetched(bag_dir, batch: int = 500, ahead: int = 40) -> Iterator[list]:
    """Batches of :func:`_messages`, read by a thread up to ``ahead`` batches in advance.

    Decompressing one 16 MB chunk takes ~0.25 s; read inline, it stopped the replay that long,
    and the catch-up burst of ~2000 messages overflowed the subscribers' transport queues
    (best effort drops them). A reader thread keeps the publishing loop on time.
    """
    return in_background(_batched(_messages(bag_dir), batch), depth=ahead,
                         name='replay-reader')


def _wait_for_subscribers(publishers, timeout_s: float) -> None:
    """Wait until every publisher has a subscriber (then 1 s more) or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() for p in publishers):
            # Matched on the writer's side. A reader drops samples of writers it has not
            # matched yet, and under load its side lagged by up to 0.8 s: wait for it too.
            time.sleep(1.0)
            return
        time.sleep(0.02)


LINGER_S = 0.5       # after the last message, before the publishers go


class ReplayStats(NamedTuple):
    """What a replay did: messages sent, and how late the latest one went out (s)."""

    sent: int
    max_late_s: float


def _publish_once(bag_dir, publishers, clock_pub, rate: float, stats: dict) -> None:
    """Publish the bag once at its timing; counts into ``stats`` (kept on Ctrl-C)."""
    from rosgraph_msgs.msg import Clock
    start_wall, start_bag, next_clock = time.monotonic(), None, 0
    for chunk in _prefetched(bag_dir):
        for log_time, topic, _, data in chunk:
            publisher = publishers.get(topic)
            if publisher is None:
                continue
            if start_bag is None:
                start_bag, start_wall = log_time, time.monotonic()
            due = start_wall + (log_time - start_bag) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0.002:
                time.sleep(delay)
            else:
                stats['max_late_s'] = max(stats['max_late_s'], -delay)
            if clock_pub is not None and log_time >= next_clock:
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(log_time, 1_000_000_000)
                clock_pub.publish(msg)
                next_clock = log_time + 10_000_000
            publisher.publish(bytes(data))
            stats['sent'] += 1


def replay(bag_dir, rate: float = 1.0, loop: bool = False, clock: bool = True,
           topics: Optional[Sequence[str]] = None, node=None, max_loops: int = 0,
           discovery_s: float = 3.0) -> ReplayStats:
    """Publish the bag; returns what was sent. Runs until done or Ctrl-C.

    All publishers are created first and given up to ``discovery_s`` to match their
    subscribers, so that no topic's first messages go out unheard.
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    if rate <= 0:
        raise UserError(f'--rate must be > 0, got {rate}')
    types = _topics(bag_dir)                # a clear error for a path that is not a bag
    if topics:
        missing = [t for t in topics if t not in types]
        if missing:
            raise UserError(f'{bag_dir}: no topic {missing[0]} in the bag')
        types = {t: types[t] for t in topics}
    own = node is None
    if own:
        use_packaged_profile()
        rclpy.init()
        node = rclpy.create_node('train_rough_replay')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    publishers = {topic: node.create_publisher(message_class(kind), topic, qos)
                  for topic, kind in types.items()}
    clock_pub = node.create_publisher(Clock, '/clock', 10) if clock else None
    stats, loops = {'sent': 0, 'max_late_s': 0.0}, 0
    try:
        _wait_for_subscribers(list(publishers.values()), discovery_s)
        while True:
            _publish_once(bag_dir, publishers, clock_pub, rate, stats)
            loops += 1
            if not loop or (max_loops and loops >= max_loops):
                break
        # Shared-memory samples live in this process's segment until the readers have taken
        # them: leaving at once lost the last instant's messages (7 of 8 in one CI run).
        time.sleep(LINGER_S)
    except KeyboardInterrupt:
        pass
    finally:
        if own:
            node.destroy_node()
            rclpy.try_shutdown()
    return ReplayStats(stats['sent'], stats['max_late_s'])


def record(out_dir, topics: Sequence[str], duration_s: float = 0.0,
           discovery_s: float = 3.0) -> Path:
    """Record ``topics`` (types discovered on the graph) until Ctrl-C or ``duration_s``."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    out_dir = Path(out_dir)
    if (out_dir / 'metadata.yaml').exists():
        raise UserError(f'{out_dir}: a bag is already there')
    use_packaged_profile()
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
