"""Recordings as users have them give the same roughness as the intact bag.

The committed bag is rewritten message for message as several files, with lz4 or no chunk
compression, as a bare ``.mcap`` file, as a folder without ``metadata.yaml``, and cut to
its first 60 % of bytes as a power failure leaves it; ``process`` must give the intact bag's
``roughness.csv`` (byte for byte where nothing is missing; over the common stretch where the
recording was cut) and say what it recovered.
"""
from dataclasses import replace
import shutil
import subprocess
import sys

import numpy as np
import pytest

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import load_params
from train_rough_ros.io.bag import TopicData, write_bag
from train_rough_ros.io.csvio import read_columns
from train_rough_ros.io.mcap_stream import BagStream

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
CHUNK_BYTES = 256 * 1024           # ~40 chunks: a cut leaves most of them whole


def _rewrite(dst, **options):
    """The committed bag's messages, written again with ``options`` (BagWriter's)."""
    stream = BagStream(BAG)
    stamps, raws = {}, {}
    for message in stream.messages():
        stamps.setdefault(message.topic, []).append(message.log_time_ns)
        raws.setdefault(message.topic, []).append(bytes(message.data))
    topics = [TopicData(topic, stream.topic_types[topic], np.array(stamps[topic], np.int64),
                        raws[topic]) for topic in stamps]
    options.setdefault('chunk_size', CHUNK_BYTES)
    return write_bag(dst, topics, **options)


def _process(bag, out, params=PARAMS):
    summary = process_bag(bag, coach_vehicle(), out, params, figure=False)
    return summary, (out / 'roughness.csv').read_bytes()


def coach_vehicle():
    from train_rough_ros.model.vehicle import load_vehicle
    return load_vehicle(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The intact bag (rewritten in one zstd file, no truth beside it), processed."""
    tmp = tmp_path_factory.mktemp('reference')
    bag = _rewrite(tmp / 'bag')
    return bag, _process(bag, tmp / 'out')


@pytest.mark.parametrize('options', [
    {'max_file_duration_s': 2.0},                 # as ros2 bag record --max-bag-duration 2
    {'compression': 'lz4'},
    {'compression': 'none'},
])
def test_split_and_differently_compressed_bags_give_the_same_bins(tmp_path, reference, options):
    bag = _rewrite(tmp_path / 'bag', **options)
    if 'max_file_duration_s' in options:
        assert len(list(bag.glob('*.mcap'))) >= 3
    summary, csv = _process(bag, tmp_path / 'out')
    assert csv == reference[1][1] and not summary['warnings']


def test_bare_file_and_folder_without_metadata_give_the_same_bins(tmp_path, reference):
    bare = tmp_path / 'run.mcap'
    shutil.copy(next(reference[0].glob('*.mcap')), bare)
    assert _process(bare, tmp_path / 'out_bare')[1] == reference[1][1]
    folder = _rewrite(tmp_path / 'split', max_file_duration_s=2.0)
    (folder / 'metadata.yaml').unlink()
    assert _process(folder, tmp_path / 'out_folder')[1] == reference[1][1]


def test_recording_cut_by_a_power_failure_is_processed_up_to_the_cut(tmp_path):
    # One scale, and no wheel trackers, so that the stretches compare bin for bin: a tracker
    # learns its first 120 m from what the recording holds, less in a cut one (each way
    # right; test_wheel_separation.py checks the trackers' chunking and bounded memory).
    params = replace(PARAMS, scale_calibration=False, wheel_separation=False)
    intact = _rewrite(tmp_path / 'intact')
    _, full_csv = _process(intact, tmp_path / 'out_full', params)
    cut = _rewrite(tmp_path / 'cut')
    mcap = next(cut.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(0.6 * len(data))])        # no summary, no footer
    (cut / 'metadata.yaml').unlink()                      # rosbag2 writes it at the end only
    summary, cut_csv = _process(cut, tmp_path / 'out_cut', params)
    assert summary['recovered'] and 'cut short' in ' '.join(summary['warnings'])
    full = read_columns(tmp_path / 'out_full' / 'roughness.csv')
    part = read_columns(tmp_path / 'out_cut' / 'roughness.csv')
    assert 50.0 < part['chainage_m'][-1] < full['chainage_m'][-1] - 20.0
    # Common stretch: up to where the cut run's trailing wheels and band-pass still had data.
    common = part['chainage_m'] < part['chainage_m'][-1] - 30.0
    start = int(np.round((part['chainage_m'][0] - full['chainage_m'][0]) / 0.01))
    for rail in ('left_m', 'right_m'):
        np.testing.assert_array_equal(part[rail][common],
                                      full[rail][start:start + common.sum()])


@pytest.mark.slow
def test_cut_recording_from_the_command_line_warns_and_exits_0(tmp_path):
    cut = _rewrite(tmp_path / 'cut')
    mcap = next(cut.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:int(0.6 * mcap.stat().st_size)])
    (cut / 'metadata.yaml').unlink()
    out = subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', 'process', str(cut),
                          '--vehicle', str(ROOT / 'config' / 'vehicles' /
                                           'manchester_coach.yaml'),
                          '--out', str(tmp_path / 'out'), '--quiet'],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert 'cut short' in out.stderr and 'warning' in out.stdout
    assert (tmp_path / 'out' / 'report.html').is_file()
    assert 'cut short' in (tmp_path / 'out' / 'report.html').read_text()
