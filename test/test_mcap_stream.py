"""Recordings as users have them: multi-file, lz4/uncompressed, bare files, cut short, corrupt.

Small bags are written here with ``BagWriter`` (small chunks, so that there are many); what
``BagStream`` reads is compared with the series written and with mcap's own reader.
"""
import shutil

import numpy as np
import pytest
import yaml

from train_rough_ros.errors import UserError
from train_rough_ros.io import cdr
from train_rough_ros.io.bag import BagWriter, IMU_TYPE, ODOM_TYPE, read_bag, write_bag, TopicData
from train_rough_ros.io.mcap_stream import BagStream

from conftest import ROOT

COMMITTED = ROOT / 'bags' / 'default_short'
T0_NS = 1_700_000_000_000_000_000
SENSORS = ['axlebox_1_left', 'axlebox_1_right', 'axlebox_2_left']
CHUNK_BYTES = 64 * 1024


def _series(seconds: float = 6.0):
    """Imu at 1 kHz for each sensor and odometry at 100 Hz, distinct values per topic."""
    imu_ns = T0_NS + np.arange(int(seconds * 1000)) * 1_000_000
    odom_ns = T0_NS + np.arange(int(seconds * 100)) * 10_000_000
    rng = np.random.default_rng(1)
    topics = [TopicData(f'/{s}/imu/data_raw', IMU_TYPE, imu_ns, cdr.encode_imu(
        imu_ns, 9.81 + rng.normal(0, 0.3, len(imu_ns)), s, 0.0025)) for s in SENSORS]
    distance_m = 20.0 * (odom_ns - T0_NS) * 1e-9
    topics.append(TopicData('/odom', ODOM_TYPE, odom_ns, cdr.encode_odometry(
        odom_ns, distance_m, np.full(len(odom_ns), 20.0))))
    return topics


def _write(path, topics=None, **options):
    options.setdefault('chunk_size', CHUNK_BYTES)
    return write_bag(path, _series() if topics is None else topics, **options)


def _assert_same(a, b):
    assert set(a.imu) == set(b.imu)
    for topic in a.imu:
        assert np.array_equal(a.imu[topic].stamp_ns, b.imu[topic].stamp_ns)
        assert np.array_equal(a.imu[topic].accel_z_mps2, b.imu[topic].accel_z_mps2)
        assert a.imu[topic].frame_id == b.imu[topic].frame_id
        assert a.imu[topic].variance_mps2_sq == b.imu[topic].variance_mps2_sq
    assert np.array_equal(a.odom.stamp_ns, b.odom.stamp_ns)
    assert np.array_equal(a.odom.distance_m, b.odom.distance_m)


def _mcap_messages(path):
    """(log time, topic, bytes) of one file, by mcap's reader (CRCs checked)."""
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        return [(m.log_time, c.topic, m.data) for _, c, m in
                make_reader(stream, validate_crcs=True).iter_messages(log_time_order=True)]


@pytest.fixture(scope='module')
def single(tmp_path_factory):
    """One file, zstd: the reference."""
    return _write(tmp_path_factory.mktemp('single') / 'run')


@pytest.fixture(scope='module')
def single_contents(single):
    """The reference, read."""
    return read_bag(single)


def test_written_series_are_read_back(single, single_contents):
    from train_rough_ros.io import mcap_stream
    path = single / 'run_0.mcap'
    info = mcap_stream._File(path, path.stat().st_size)
    with open(path, 'rb') as stream:                    # the summary is used, CRC and all
        assert stream.read(8) == mcap_stream.MAGIC
        assert mcap_stream._read_summary(stream, info, 0) and len(info.chunks) > 20
    topics = _series()
    for t in topics[:-1]:
        got = single_contents.imu[t.topic]
        assert np.array_equal(got.stamp_ns, t.stamp_ns)
        assert np.array_equal(got.accel_z_mps2, cdr.decode_imu([r.tobytes() for r in t.raw])[
            'accel_z_mps2'])
        assert got.variance_mps2_sq == pytest.approx(0.0025)
    assert single_contents.odom.distance_m[-1] == pytest.approx(20.0 * 5.99)
    assert single_contents.warnings == [] and single_contents.recovered == []


def test_multi_file_bag_equals_one_file(tmp_path, single_contents):
    bag = _write(tmp_path / 'split', max_file_duration_s=2.0)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'split_{k}.mcap' for k in range(3)]
    assert [f['message_count'] for f in info['files']] == [3 * 2000 + 200] * 3
    for f in info['files']:                # each a complete MCAP of its own, mcap reads it
        assert len(_mcap_messages(bag / f['path'])) == f['message_count']
    _assert_same(read_bag(bag), single_contents)
    assert len(BagStream(bag).files) == 3


def test_split_by_size_makes_complete_files(tmp_path, single_contents):
    bag = _write(tmp_path / 'by_size', max_file_bytes=300_000)
    files = sorted(bag.glob('*.mcap'))
    assert len(files) >= 3
    assert sum(len(_mcap_messages(f)) for f in files) == 3 * 6000 + 600
    assert all(f.stat().st_size < 300_000 + 2 * CHUNK_BYTES for f in files)
    _assert_same(read_bag(bag), single_contents)


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_lz4_and_uncompressed_chunks(tmp_path, compression, single_contents):
    bag = _write(tmp_path / compression, compression=compression, max_file_duration_s=3.0)
    _assert_same(read_bag(bag), single_contents)
    expected = '' if compression == 'none' else compression
    from mcap.reader import make_reader
    with open(bag / f'{compression}_0.mcap', 'rb') as stream:
        assert {c.compression for c in make_reader(stream).get_summary().chunk_indexes} == {
            expected}


def test_bare_file_and_folder_without_metadata(tmp_path, single, single_contents):
    _assert_same(read_bag(single / 'run_0.mcap'), single_contents)
    bag = _write(tmp_path / 'split', max_file_duration_s=2.0)
    (bag / 'metadata.yaml').unlink()
    stream = BagStream(bag)
    assert [p.name for p in stream.files] == [f'split_{k}.mcap' for k in range(3)]
    _assert_same(read_bag(bag), single_contents)
    assert stream.warnings == []


def test_overlapping_files_and_chunks_out_of_order_come_in_log_time_order(tmp_path):
    topics = _series()
    folder = tmp_path / 'overlap'
    folder.mkdir()
    # Two recorders over the same time, each with its own topics: files overlap entirely.
    _write(tmp_path / 'b', topics[1:])
    _write(tmp_path / 'a', topics[:1])
    shutil.copy(tmp_path / 'b' / 'b_0.mcap', folder / 'a_0.mcap')
    shutil.copy(tmp_path / 'a' / 'a_0.mcap', folder / 'b_0.mcap')
    # A third file whose chunks are in reverse time order.
    with BagWriter(tmp_path / 'c', chunk_size=CHUNK_BYTES) as writer:
        odd = TopicData('/late/imu/data_raw', IMU_TYPE, topics[0].stamp_ns + 500_000,
                        cdr.encode_imu(topics[0].stamp_ns + 500_000, np.arange(6000.0), 'late'))
        for lo in (4000, 2000, 0):
            writer.add(odd.topic, IMU_TYPE, odd.stamp_ns[lo:lo + 2000], odd.raw[lo:lo + 2000])
            writer.write_until(None)
    shutil.copy(tmp_path / 'c' / 'c_0.mcap', folder / 'c_0.mcap')
    stream = BagStream(folder)
    previous_end, seen = -1, {}
    for batch in stream.batches():
        blocks = list(batch.imu.values()) + ([batch.odom] if batch.odom else [])
        for topic, block in list(batch.imu.items()) + [('/odom', batch.odom)]:
            if block is None:
                continue
            assert np.all(block.log_time_ns > previous_end)
            assert np.all(block.log_time_ns <= batch.end_log_time_ns)
            assert np.all(np.diff(block.log_time_ns) >= 0)
            seen.setdefault(topic, []).append(block)
        assert blocks
        previous_end = batch.end_log_time_ns
    late = np.concatenate([b.log_time_ns for b in seen['/late/imu/data_raw']])
    assert np.array_equal(late, odd.stamp_ns)
    accel = np.concatenate([b.accel_z_mps2 for b in seen['/late/imu/data_raw']])
    assert np.array_equal(accel, np.arange(6000.0))
    assert sum(len(b.stamp_ns) for b in seen['/odom']) == 600
    raw = list(stream.messages())
    assert len(raw) == 3 * 6000 + 600 + 6000
    log_ns = [m.log_time_ns for m in raw]
    assert log_ns == sorted(log_ns)


def _cut(path, fraction=0.6):
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * fraction)])
    return int(len(data) * fraction)


def test_file_cut_short_gives_the_complete_chunks_before_the_cut(tmp_path):
    from mcap.reader import make_reader
    bag = _write(tmp_path / 'cut')
    path = bag / 'cut_0.mcap'
    with open(path, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    intact = _mcap_messages(path)
    cut_at = _cut(path)
    (bag / 'metadata.yaml').unlink()
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut_at]
    assert 10 < len(complete) < len(chunks)
    last_ns = max(c.message_end_time for c in complete)
    expected = [m for m in intact if m[0] <= last_ns]
    stream = BagStream(bag)
    assert stream.recovered == [{'path': str(path), 'bytes': cut_at,
                                 'bytes_used': stream.recovered[0]['bytes_used'],
                                 'chunks_used': len(complete), 'last_log_time_ns': last_ns,
                                 'reason': 'no summary, no footer'}]
    assert stream.recovered[0]['bytes_used'] <= cut_at
    (warning,) = stream.warnings
    assert str(path) in warning and f'of {cut_at}' in warning
    assert f'up to log time {(last_ns - T0_NS) * 1e-9:.3f} s' in warning
    assert [(m.log_time_ns, m.topic, m.data) for m in stream.messages()] == expected
    contents = read_bag(bag)
    for topic in contents.imu:
        wanted = [m for m in expected if m[1] == topic]
        assert np.array_equal(contents.imu[topic].stamp_ns, [m[0] for m in wanted])
    assert contents.warnings == [warning]


def test_committed_bag_cut_short_channels_defined_inside_chunks(tmp_path):
    """mcap's Python writer puts schemas and channels in the first chunk."""
    path = tmp_path / 'default_short_0.mcap'
    shutil.copy(COMMITTED / 'default_short_0.mcap', path)
    _cut(path)
    full = read_bag(COMMITTED)
    cut = read_bag(path)
    assert cut.topic_types == full.topic_types and len(cut.warnings) == 1
    for topic, series in cut.imu.items():
        n = len(series.stamp_ns)
        assert 0 < n < len(full.imu[topic].stamp_ns)
        assert np.array_equal(series.accel_z_mps2, full.imu[topic].accel_z_mps2[:n])


def _imu_messages_per_chunk(path):
    """Imu messages in each chunk of a file, from its Message Index records (mcap's reader)."""
    from mcap.records import Channel, Chunk, MessageIndex
    from mcap.stream_reader import StreamReader
    counts, odom = [], set()
    with open(path, 'rb') as stream:
        for record in StreamReader(stream, emit_chunks=True).records:
            if isinstance(record, Channel) and record.topic == '/odom':
                odom.add(record.id)
            elif isinstance(record, Chunk):
                counts.append(0)
            elif isinstance(record, MessageIndex) and record.channel_id not in odom:
                counts[-1] += len(record.records)
    return counts


def test_corrupted_chunk_is_skipped_with_a_warning(tmp_path):
    from mcap.reader import make_reader
    bag = _write(tmp_path / 'bad', compression='none')
    path = bag / 'bad_0.mcap'
    per_chunk = _imu_messages_per_chunk(path)
    with open(path, 'rb') as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[3]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 5] ^= 0xFF    # a message's payload
    path.write_bytes(bytes(data))
    stream = BagStream(bag)
    n = sum(len(b.stamp_ns) for batch in stream.batches() for b in batch.imu.values())
    (warning,) = stream.warnings
    assert 'CRC mismatch' in warning and f'chunk at byte {chunk.chunk_start_offset}' in warning
    assert sum(per_chunk) == 3 * 6000 and n == 3 * 6000 - per_chunk[3]
    unchecked = BagStream(bag, verify_crc=False)      # the flipped byte goes unnoticed
    assert sum(len(b.stamp_ns) for batch in unchecked.batches()
               for b in batch.imu.values()) == 3 * 6000 and unchecked.warnings == []


def test_undecodable_messages_are_counted_not_fatal(tmp_path):
    stamps = T0_NS + np.arange(100) * 1_000_000
    good = [r.tobytes() for r in cdr.encode_imu(stamps, np.ones(100), 'imu')]
    other = [r.tobytes() for r in cdr.encode_imu(stamps, np.full(100, 2.0), 'a_longer_frame')]
    raws = [other[k] if k % 3 == 0 else good[k] for k in range(100)]
    raws[5], raws[7] = b'\x01\x02\x03', bytes(len(good[0]))           # garbage
    with BagWriter(tmp_path / 'odd') as writer:
        writer.add('/imu', IMU_TYPE, stamps, raws)
    contents = read_bag(tmp_path / 'odd')
    series = contents.imu['/imu']
    assert len(series.stamp_ns) == 98
    assert np.array_equal(series.accel_z_mps2, [2.0 if k % 3 == 0 else 1.0 for k in range(100)
                                                if k not in (5, 7)])
    assert contents.warnings == ['/imu: 2 messages could not be decoded as sensor_msgs/msg/Imu '
                                 '(not little-endian CDR, or another layout); left out']


def test_batches_stream_chunk_by_chunk(single):
    stream = BagStream(single)
    batches = list(stream.batches())
    assert len(batches) > 20                         # ~one per 64 KiB chunk
    ends = [b.end_log_time_ns for b in batches]
    assert ends == sorted(ends) and batches[-1].bytes_done == stream.total_bytes
    done = [b.bytes_done for b in batches]
    assert done == sorted(done) and done[0] < stream.total_bytes / 10


def test_writer_interleaves_topics_by_stamp_across_calls(tmp_path):
    from mcap.reader import make_reader
    topics = _series(3.0)
    with BagWriter(tmp_path / 'w', chunk_size=CHUNK_BYTES) as writer:
        for lo in range(0, 3000, 500):                       # half a second per call
            for t in topics:
                per_ms = 10 if t.topic == '/odom' else 1
                k = slice(lo // per_ms, (lo + 500) // per_ms)
                writer.add(t.topic, t.msgtype, t.stamp_ns[k], t.raw[k])
    with open(tmp_path / 'w' / 'w_0.mcap', 'rb') as stream:
        log_ns = [m.log_time for _, _, m in make_reader(stream).iter_messages(
            log_time_order=False)]
    assert len(log_ns) == 3 * 3000 + 300 and log_ns == sorted(log_ns)


def test_user_errors(tmp_path):
    with pytest.raises(UserError, match='not a rosbag2 bag'):
        BagStream(tmp_path)
    with pytest.raises(UserError, match='no such bag'):
        BagStream(tmp_path / 'missing')
    (tmp_path / 'junk.mcap').write_bytes(b'PK\x03\x04 this is a zip, not mcap')
    with pytest.raises(UserError, match='not a readable MCAP'):
        BagStream(tmp_path / 'junk.mcap')
    sqlite = tmp_path / 'sqlite'
    sqlite.mkdir()
    (sqlite / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'storage_identifier': 'sqlite3', 'relative_file_paths': ['x.db3']}}))
    with pytest.raises(UserError, match='not supported'):
        BagStream(sqlite)
    BagWriter(tmp_path / 'empty').close()
    with pytest.raises(UserError, match='no messages'):
        BagStream(tmp_path / 'empty')
    with pytest.raises(UserError, match='expected nav_msgs'):
        BagStream(COMMITTED, odom_topic='/axlebox_1_left/imu/data_raw')
