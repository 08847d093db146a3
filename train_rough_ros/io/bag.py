"""rosbag2 bags on MCAP: writing simulated runs, reading axle-box Imu and Odometry topics.

A bag is a directory with ``metadata.yaml`` (rosbag2 version 9, Jazzy) and one ``.mcap`` file
(profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``, zstd chunks). Reading
goes through ``mcap`` directly with the vectorised decoder of :mod:`cdr`.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np
import yaml

from . import cdr
from ..errors import UserError

IMU_TYPE = 'sensor_msgs/msg/Imu'
ODOM_TYPE = 'nav_msgs/msg/Odometry'


def imu_topic(sensor_name: str) -> str:
    """Bag topic of an axle-box sensor (REP 145 name)."""
    return f'/{sensor_name}/imu/data_raw'


@dataclass
class TopicData:
    """One topic to write: type, stamps and messages ((n, itemsize) uint8, or a list of bytes)."""

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    raw: np.ndarray


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def write_bag(bag_dir, topics: Sequence[TopicData],
              progress: Optional[Callable[[float], None]] = None) -> Path:
    """Write ``topics`` as a rosbag2 MCAP bag in the new directory ``bag_dir``."""
    from mcap.writer import CompressionType, Writer
    bag_dir = Path(bag_dir)
    bag_dir.mkdir(parents=True, exist_ok=True)
    mcap_path = bag_dir / f'{bag_dir.name}_0.mcap'
    store = _typestore()
    with open(mcap_path, 'wb') as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=16 * 1024 * 1024)
        writer.start(profile='ros2', library='train_rough_ros')
        schemas, channels = {}, []
        for topic in topics:
            if topic.msgtype not in schemas:
                msgdef, _ = store.generate_msgdef(topic.msgtype, ros_version=2)
                schemas[topic.msgtype] = writer.register_schema(
                    name=topic.msgtype, encoding='ros2msg', data=msgdef.encode())
            channels.append(writer.register_channel(
                topic=topic.topic, message_encoding='cdr', schema_id=schemas[topic.msgtype],
                metadata={'offered_qos_profiles': ''}))
        stamps = np.concatenate([t.stamp_ns for t in topics])
        which = np.concatenate([np.full(len(t.stamp_ns), i) for i, t in enumerate(topics)])
        row = np.concatenate([np.arange(len(t.stamp_ns)) for t in topics])
        order = np.lexsort((which, stamps))
        blobs = [t.raw.tobytes() if isinstance(t.raw, np.ndarray) else t.raw for t in topics]
        sizes = [t.raw.shape[1] if isinstance(t.raw, np.ndarray) else 0 for t in topics]
        sequence = np.zeros(len(topics), dtype=np.int64)
        for count, k in enumerate(order):
            i = which[k]
            if sizes[i]:
                start = row[k] * sizes[i]
                payload = blobs[i][start:start + sizes[i]]
            else:
                payload = bytes(blobs[i][row[k]])
            stamp = int(stamps[k])
            writer.add_message(channel_id=channels[i], log_time=stamp, publish_time=stamp,
                               sequence=int(sequence[i]), data=payload)
            sequence[i] += 1
            if progress and count % 50000 == 0:
                progress(count / len(order))
        writer.finish()
    _write_metadata(bag_dir, mcap_path, topics, store)
    if progress:
        progress(1.0)
    return bag_dir


def _write_metadata(bag_dir: Path, mcap_path: Path, topics: Sequence[TopicData], store):
    start = min(int(t.stamp_ns.min()) for t in topics)
    end = max(int(t.stamp_ns.max()) for t in topics)
    count = sum(len(t.stamp_ns) for t in topics)
    info = {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': t.topic, 'type': t.msgtype, 'serialization_format': 'cdr',
                'offered_qos_profiles': [], 'type_description_hash': store.hash_rihs01(
                    t.msgtype)},
            'message_count': len(t.stamp_ns)} for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [mcap_path.name],
        'files': [{'path': mcap_path.name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': end - start}, 'message_count': count}],
        'custom_data': {'writer': 'train_rough_ros'},
        'ros_distro': 'jazzy',
    }
    with open(bag_dir / 'metadata.yaml', 'w', encoding='utf-8') as stream:
        yaml.safe_dump({'rosbag2_bagfile_information': info}, stream, sort_keys=False)


@dataclass
class ImuSeries:
    """One Imu topic: stamps (ns), vertical specific force (m/s^2), frame ids, variance."""

    topic: str
    stamp_ns: np.ndarray
    accel_z_mps2: np.ndarray
    frame_id: str
    variance_mps2_sq: Optional[float]


@dataclass
class OdomSeries:
    """The odometry topic: stamps (ns), position.x (m), twist.linear.x (m/s)."""

    topic: str
    stamp_ns: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray


@dataclass
class BagContents:
    """What :func:`read_bag` found: Imu topics by name, the odometry, all topics' types."""

    path: Path
    imu: Dict[str, ImuSeries]
    odom: Optional[OdomSeries]
    topic_types: Dict[str, str]


def _mcap_files(bag_dir: Path) -> List[Path]:
    if not bag_dir.exists():
        raise UserError(f'{bag_dir}: no such bag directory')
    if bag_dir.is_file() and bag_dir.suffix == '.mcap':
        return [bag_dir]
    metadata = bag_dir / 'metadata.yaml'
    if not bag_dir.is_dir() or not metadata.is_file():
        raise UserError(f'{bag_dir}: not a rosbag2 bag (no metadata.yaml)')
    try:
        info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
        files = [bag_dir / p for p in info['relative_file_paths']]
    except Exception:  # noqa: BLE001 - any malformed metadata is the same user problem
        raise UserError(f'{metadata}: not a rosbag2 metadata file') from None
    if info.get('storage_identifier') != 'mcap':
        raise UserError(f"{bag_dir}: storage {info.get('storage_identifier')!r} is not "
                        'supported, only mcap')
    missing = [str(p) for p in files if not p.is_file()]
    if missing:
        raise UserError(f'{bag_dir}: file listed in metadata.yaml is missing: {missing[0]}')
    return files


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unknown chunk compression {compression!r}')


def _read_mcap_indexed(stream) -> Optional[Dict[str, List[np.ndarray]]]:
    """Message payloads per topic straight from the chunk and message indexes.

    For a finished MCAP file (summary and message indexes written, as rosbag2 and this
    package write them) every message's position in its decompressed chunk is in the index,
    so whole chunks are sliced with numpy: ~20x faster than iterating records. Returns
    ``{topic: [cdr.MessageRefs]}`` in log-time order per chunk, or None when the file has no
    usable index (the caller falls back to the generic reader).
    """
    from mcap.reader import make_reader
    summary = make_reader(stream).get_summary()
    if summary is None or not summary.chunk_indexes:
        return None
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    records, indexes = [], []
    for chunk in chunks:                     # file reads in order; the work goes to threads
        stream.seek(chunk.chunk_start_offset)
        records.append(stream.read(chunk.chunk_length))
        if not chunk.message_index_offsets or len(records[-1]) != chunk.chunk_length:
            return None
        stream.seek(min(chunk.message_index_offsets.values()))
        indexes.append(stream.read(chunk.message_index_length))
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=2) as pool:   # zstd and numpy release the GIL
        results = list(pool.map(_slice_chunk, chunks, records, indexes))
    if any(r is None for r in results):
        return None
    out: Dict[str, List[np.ndarray]] = {}
    for result in results:
        for channel_id, blocks in result.items():
            out.setdefault(topics[channel_id], []).extend(blocks)
    return out


def _slice_chunk(chunk, record: bytes, index: bytes):
    """Decompress one chunk and cut its messages out, per channel, via its message index."""
    pos = 9 + 8 + 8 + 8 + 4
    n_comp = int.from_bytes(record[pos:pos + 4], 'little')
    compression = record[pos + 4:pos + 4 + n_comp].decode()
    pos += 4 + n_comp
    n_records = int.from_bytes(record[pos:pos + 8], 'little')
    payload = _decompress(record[pos + 8:pos + 8 + n_records], compression,
                          chunk.uncompressed_size)
    buf = np.frombuffer(payload, dtype=np.uint8)
    base = min(chunk.message_index_offsets.values())
    out: Dict[int, List[np.ndarray]] = {}
    for channel_id, index_offset in chunk.message_index_offsets.items():
        at = index_offset - base
        if index[at] != 0x07:
            return None
        n_bytes = int.from_bytes(index[at + 11:at + 15], 'little')
        entries = np.frombuffer(index[at + 15:at + 15 + n_bytes], dtype='<u8').reshape(-1, 2)
        if not len(entries):
            continue
        entries = entries[np.argsort(entries[:, 0], kind='stable')]
        offsets = entries[:, 1].astype(np.int64)
        lengths = cdr.gather(buf, offsets + 1, 8).view('<u8')[:, 0]
        data_lengths = lengths.astype(np.int64) - 22      # channel, sequence, two stamps
        for size in np.unique(data_lengths):
            size = int(size)
            out.setdefault(channel_id, []).append(
                cdr.MessageRefs(buf, offsets[data_lengths == size] + 31, size))
    return out


def read_bag(bag_dir, imu_topics: Optional[Sequence[str]] = None,
             odom_topic: str = '/odom') -> BagContents:
    """Read the Imu topics (default: every ``sensor_msgs/msg/Imu`` topic) and the odometry."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    bag_dir = Path(bag_dir)
    raw: Dict[str, List] = {}
    types: Dict[str, str] = {}
    for path in _mcap_files(bag_dir):
        try:
            with open(path, 'rb') as stream:
                reader = make_reader(stream)
                summary = reader.get_summary()
                if summary is not None:
                    for channel in summary.channels.values():
                        schema = summary.schemas.get(channel.schema_id)
                        types[channel.topic] = schema.name if schema else ''
                stream.seek(0)
                blocks = _read_mcap_indexed(stream)
                if blocks is not None:
                    for topic, parts in blocks.items():
                        raw.setdefault(topic, []).extend(parts)
                    continue
                stream.seek(0)
                for schema, channel, message in make_reader(stream).iter_messages(
                        log_time_order=False):
                    types[channel.topic] = schema.name if schema else ''
                    if channel.message_encoding == 'cdr':
                        raw.setdefault(channel.topic, []).append(message.data)
        except (McapError, EOFError, ValueError, OSError) as exc:
            raise UserError(f'{path}: not a readable MCAP file ({exc})') from None
    wanted = list(imu_topics) if imu_topics is not None else [
        t for t, kind in types.items() if kind == IMU_TYPE]
    imu = {}
    for topic in wanted:
        if topic not in types:
            raise UserError(f'{bag_dir}: topic {topic} not in the bag')
        if types[topic] != IMU_TYPE:
            raise UserError(f'{bag_dir}: topic {topic} is {types[topic]}, expected {IMU_TYPE}')
        if topic not in raw:
            raise UserError(f'{bag_dir}: topic {topic} has no messages')
        data = _decode(cdr.decode_imu, raw[topic], bag_dir, topic)
        order = np.argsort(data['stamp_ns'], kind='stable')
        variance = float(data['accel_variance'][0])
        imu[topic] = ImuSeries(topic=topic, stamp_ns=data['stamp_ns'][order],
                               accel_z_mps2=data['accel_z_mps2'][order],
                               frame_id=data['frames'][0],
                               variance_mps2_sq=variance if variance > 0 else None)
    odom = None
    if odom_topic in types and odom_topic in raw:
        if types[odom_topic] != ODOM_TYPE:
            raise UserError(f'{bag_dir}: topic {odom_topic} is {types[odom_topic]}, '
                            f'expected {ODOM_TYPE}')
        data = _decode(cdr.decode_odometry, raw[odom_topic], bag_dir, odom_topic)
        order = np.argsort(data['stamp_ns'], kind='stable')
        odom = OdomSeries(topic=odom_topic, stamp_ns=data['stamp_ns'][order],
                          distance_m=data['distance_m'][order],
                          speed_mps=data['speed_mps'][order])
    return BagContents(path=bag_dir, imu=imu, odom=odom, topic_types=types)


def _decode(decoder, messages, bag_dir, topic):
    try:
        return decoder(messages)
    except ValueError as exc:
        raise UserError(f'{bag_dir}: topic {topic}: cannot decode ({exc})') from None
