"""Messages that tell the truth: assumed defaults said, one band and one section length.

On the committed 6 s bag (120 m at 20 m/s, its sensor description in metadata.yaml).
"""
import json
import shutil

import numpy as np
import pytest
import yaml

from conftest import ROOT
from train_rough_ros.analysis.spectra import format_band
from train_rough_ros.app.cli import main

BAG = ROOT / 'bags' / 'default_short'
COACH = ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml'


def _process(capsys, bag, out, *options):
    assert main(['process', str(bag), '--vehicle', str(options[0]), '--out', str(out),
                 '--quiet', *options[1:]]) == 0
    printed = capsys.readouterr()
    return json.loads((out / 'summary.json').read_text()), printed.out, printed.err


def _undescribed_bag(tmp_path):
    """The committed bag without its sensor description (as a recording made elsewhere)."""
    bag = tmp_path / 'bag'
    shutil.copytree(BAG, bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['custom_data'] = {'writer': 'someone else'}
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    return bag


def test_one_wheelset_says_the_scale_cannot_be_calibrated(tmp_path, capsys):
    """Sensors on one wheelset: no scale figure, a clear line; every assumed default listed."""
    vehicle = yaml.safe_load(COACH.read_text())
    vehicle['sensors'] = vehicle['sensors'][:2]                 # wheelset 1, both sides
    path = tmp_path / 'one_wheelset.yaml'
    path.write_text(yaml.safe_dump(vehicle))
    summary, out, err = _process(capsys, _undescribed_bag(tmp_path), tmp_path / 'out', path)
    assert summary['odometry_scale']['status'] == 'impossible'
    assert 'odometry scale error' not in out
    assert 'odometry scale not calibrated (impossible)' in out
    assert 'it needs two instrumented wheels on one rail' in out
    # Assumed: the delay, the cut-off (the bag no longer says) and the scale; the noise came
    # with the data (the Imu covariance).
    sensor = summary['sensor']
    assert sensor['assumed'] == ['delay_s', 'anti_alias_cutoff_hz']
    assert sensor['noise_variance_mps2_sq']['source'] == 'data (Imu covariance)'
    assumed = summary['assumed_defaults']
    assert len(assumed) == 3 and assumed[0].startswith('sensor delay assumed 0 ms')
    assert 'cut-off assumed' in assumed[1] and 'odometry scale not calibrated' in assumed[2]
    assert all(f'process: assumed: {line}' in err for line in assumed)


def test_the_bag_s_sensor_description_is_used_and_the_parameters_win(tmp_path, capsys):
    summary, _, err = _process(capsys, BAG, tmp_path / 'described', COACH)
    assert summary['sensor']['delay_s'] == {'value': 0.001039447,
                                            'source': 'recording (simulator)'}
    assert summary['sensor']['anti_alias_cutoff_hz']['value'] == 400.0
    assert summary['assumed_defaults'] == [] and 'assumed' not in err
    assert summary['odometry_scale']['status'] == 'calibrated'
    params = tmp_path / 'p.yaml'
    params.write_text('sensor_delay_s: 0.0\n')
    told, _, _ = _process(capsys, BAG, tmp_path / 'told', COACH, '--params', str(params))
    assert told['sensor']['delay_s'] == {'value': 0.0, 'source': 'parameters'}
    # 1 ms at 20 m/s moves the roughness 2 cm along the track: the estimate follows.
    a = np.genfromtxt(tmp_path / 'described' / 'roughness.csv', delimiter=',', skip_header=1)
    b = np.genfromtxt(tmp_path / 'told' / 'roughness.csv', delimiter=',', skip_header=1)
    mid = slice(2000, 9000)
    lag = np.argmax(np.correlate(np.nan_to_num(a[mid, 1]), np.nan_to_num(b[mid, 1]), 'full'))
    assert abs(lag - (mid.stop - mid.start - 1)) == 2


def test_band_and_section_length_are_the_same_in_every_output(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('section_m: 40\n')
    summary, out, _ = _process(capsys, BAG, tmp_path / 'file', COACH, '--params', str(params))
    band = format_band(summary['identifiable_band_m'])
    assert band == '6.25 cm to 3 m'
    assert summary['sections']['section_m'] == 40
    rows = np.genfromtxt(tmp_path / 'file' / 'sections.csv', delimiter=',', names=True,
                         dtype=None, encoding='utf-8')
    starts = sorted(set(rows['section_start_m'].tolist()))
    assert starts[:3] == [0.0, 40.0, 80.0] and all(x % 40 == 0 for x in starts)
    assert f'band {band},' in out and 'sections of 40 m' in out
    report = (tmp_path / 'file' / 'report.html').read_text()
    assert band in report and '40 m, 1/3-octave bands 8 cm to 1 m' in report
    # Each alert with how far above its background it stood (defects.csv and the report).
    defects = np.genfromtxt(tmp_path / 'file' / 'defects.csv', delimiter=',', names=True,
                            dtype=None, encoding='utf-8')
    assert np.all(defects['significance'] >= defects['threshold'])
    assert np.allclose(defects['background_m'] * defects['significance'], defects['depth_m'],
                       rtol=0.01)
    assert f"{float(np.atleast_1d(defects['significance'])[0]):.1f} x (" in report
    # The command line replaces the file's value.
    summary, out, _ = _process(capsys, BAG, tmp_path / 'cli', COACH, '--params', str(params),
                               '--section-m', '60')
    assert summary['sections']['section_m'] == 60 and 'sections of 60 m' in out


@pytest.mark.parametrize('value, message', [
    ('5', 'section_m must be at least 12 m'), ('-1', 'section-m: section_m: must be > 0')])
def test_a_bad_section_length_is_one_line(tmp_path, capsys, value, message):
    code = main(['process', str(BAG), '--vehicle', str(COACH), '--out', str(tmp_path / 'o'),
                 '--quiet', '--section-m', value])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_the_calibration_and_tune_follow_the_described_cut_off(tmp_path):
    """A sensor filtered at 200 Hz (sampled at 1 kHz): every fit band ends below its cut-off."""
    from train_rough_ros.app.process import open_recording
    from train_rough_ros.estimation.params import EstimatorParams
    from train_rough_ros.model.vehicle import load_vehicle
    from train_rough_ros.pipeline.calibration_pass import collect_segments
    from train_rough_ros.pipeline.sensor_defaults import for_recording
    bag = tmp_path / 'bag'
    shutil.copytree(BAG, bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['custom_data'][
        'train_rough_ros.sensor.anti_alias_cutoff_hz'] = '200.0'
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    vehicle = load_vehicle(COACH)
    params, record = for_recording(EstimatorParams(), bag)
    assert params.anti_alias_cutoff_hz == 200.0
    assert record['anti_alias_cutoff_hz']['source'] == 'recording (simulator)'
    collector = collect_segments(open_recording(bag, vehicle), vehicle, params, 60.0)
    assert collector.f_band_hz[1] == pytest.approx(0.3 * 200.0 / 0.4)     # 150 Hz, not 300
    given, _ = for_recording(EstimatorParams(), BAG)
    plain = collect_segments(open_recording(BAG, vehicle), vehicle, given, 60.0)
    assert plain.f_band_hz[1] == pytest.approx(300.0)
