"""End to end: simulate (nonlinear truth model) -> process (DKF on the reduced model) -> truth.

The scenarios are the shipped ones, shortened to 500 m to keep the suite quick; the full
1 km runs are in the README's table (``scripts/bench_estimator.py``).
"""
from dataclasses import replace
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from train_rough_ros.estimation.params import load_params
from train_rough_ros.app.process import process_bag
from train_rough_ros.sim.scenario import load_scenario

from conftest import params_for, ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')


def _process(runs, tmp_path, name, params=PARAMS, **changes):
    bag, vehicle = runs(name, **changes)
    return process_bag(bag, vehicle, tmp_path / 'out', params_for(name, params), figure=False)


@pytest.mark.parametrize('name', ['default', 'fast', 'variable_speed', 'flexible_track'])
def test_roughness_matches_truth(runs, tmp_path, name):
    # fast and flexible_track run on ballasted track; the filter is told (params_for).
    summary = _process(runs, tmp_path, name)
    assert summary['model_states'] == (64 if load_scenario(name).track else 32)
    assert set(summary['accuracy']) == {'left', 'right'}
    for rail, acc in summary['accuracy'].items():
        assert acc['correlation'] >= 0.9, (rail, acc['correlation'])
        # Every 1/3-octave band from the shortest identifiable wavelength to 1 m (the first
        # band lying wholly inside the band: its centre is within half an octave of the end).
        assert acc['bands_m'][0] == pytest.approx(1.0, rel=0.03)
        assert acc['bands_m'][-1] <= 2 ** 0.5 * summary['identifiable_band_m'][0] * 1.03
        assert acc['max_abs_level_error_db'] <= 2.0, (rail, acc['level_error_db'])
    csv = (tmp_path / 'out' / 'roughness.csv').read_text().splitlines()
    assert csv[0] == ('chainage_m,left_m,right_m,left_valid,right_valid,left_std_m,right_std_m')
    assert len(csv) > 40000


def test_seed_study_layout_estimates_the_instrumented_rail(runs, tmp_path):
    summary = _process(runs, tmp_path, 'seed_study')
    assert summary['rails'] == ['left'] and list(summary['accuracy']) == ['left']
    assert summary['accuracy']['left']['correlation'] >= 0.9
    rows = (tmp_path / 'out' / 'roughness.csv').read_text().splitlines()[1:]
    assert all(row.endswith(',') for row in rows[:100])   # right rail: empty cells


def test_odometry_scale_error_is_calibrated(runs, tmp_path):
    base = _process(runs, tmp_path / 'a', 'default')
    odometry = replace(load_scenario('default').odometry, scale_error=0.005)
    summary = _process(runs, tmp_path / 'b', 'default', odometry=odometry)
    assert summary['odometry_scale_error'] == pytest.approx(0.005, abs=0.0002)
    after_200m = [s for x, s in summary['odometry_scale_history'] if x > 200.0]
    assert after_200m and all(abs(s - 0.005) < 0.0002 for s in after_200m)
    for rail in ('left', 'right'):
        assert summary['accuracy'][rail]['correlation'] >= \
            base['accuracy'][rail]['correlation'] - 0.02
    assert abs(base['odometry_scale_error']) < 0.0002


def test_reduced_and_full_model_agree(runs, tmp_path):
    reduced = _process(runs, tmp_path / 'r', 'default')
    full = _process(runs, tmp_path / 'f', 'default', params=replace(PARAMS, model='full'))
    assert reduced['model_states'] == 32 and full['model_states'] == 50
    a = np.genfromtxt(tmp_path / 'r' / 'out' / 'roughness.csv', delimiter=',', skip_header=1)
    b = np.genfromtxt(tmp_path / 'f' / 'out' / 'roughness.csv', delimiter=',', skip_header=1)
    n = min(len(a), len(b))
    for column in (1, 2):
        ok = np.isfinite(a[:n, column]) & np.isfinite(b[:n, column])
        assert np.corrcoef(a[:n, column][ok], b[:n, column][ok])[0, 1] > 0.99
    for rail in ('left', 'right'):
        assert abs(reduced['accuracy'][rail]['correlation']
                   - full['accuracy'][rail]['correlation']) < 0.01


def test_time_varying_filter_gives_the_steady_state_result(runs, tmp_path):
    steady = _process(runs, tmp_path / 's', 'default')
    varying = _process(runs, tmp_path / 'v', 'default',
                       params=replace(PARAMS, filter='time_varying'))
    for rail in ('left', 'right'):
        assert abs(steady['accuracy'][rail]['correlation']
                   - varying['accuracy'][rail]['correlation']) < 0.005


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', *args],
                          capture_output=True, text=True, timeout=600)


def test_process_cli_outputs_and_bad_input(runs, tmp_path):
    bag, _ = runs('default')
    vehicle = str(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')
    out = _cli('process', str(bag), '--vehicle', vehicle, '--out', str(tmp_path / 'ok'))
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / 'ok' / 'summary.json').read_text())
    for key in ('samples', 'duration_s', 'processing_s', 'realtime_factor', 'model_states',
                'filter'):
        assert key in summary
    assert (tmp_path / 'ok' / 'roughness.png').stat().st_size > 10000
    assert 'process:' in out.stderr                       # the progress bar

    cases = [
        ([str(tmp_path), '--vehicle', vehicle], 'not a rosbag2 bag'),
        ([str(bag), '--vehicle', str(tmp_path / 'nope.yaml')], 'file not found'),
    ]
    other = yaml.safe_load(open(vehicle))
    other['sensors'] = [{'name': 'axlebox_9_left', 'wheelset': 1, 'side': 'left'}]
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text(yaml.safe_dump(other))
    cases.append(([str(bag), '--vehicle', str(wrong)], 'which the bag does not have'))
    params = tmp_path / 'params.yaml'
    params.write_text('q_p_m2: -1.0\n')
    cases.append(([str(bag), '--vehicle', vehicle, '--params', str(params)],
                  'q_p_m2: must be > 0'))
    for args, message in cases:
        result = _cli('process', *args, '--out', str(tmp_path / 'bad'), '--quiet')
        assert result.returncode == 2, result.stderr
        assert message in result.stderr and 'Traceback' not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
        assert not (tmp_path / 'bad').exists()


def test_nan_samples_are_skipped_and_counted(runs, tmp_path):
    from train_rough_ros.io import cdr
    from train_rough_ros.io.bag import read_bag, TopicData, write_bag
    bag, vehicle = runs('default')
    contents = read_bag(bag)
    topics = []
    for name, series in contents.imu.items():
        accel = series.accel_z_mps2.copy()
        if name == '/axlebox_2_left/imu/data_raw':
            # 50 readings lost one by one (a burst is an outage: test_live.py covers it).
            lost = np.random.default_rng(3).choice(np.arange(2000, 20000), 50, replace=False)
            accel[lost] = np.nan
        topics.append(TopicData(name, 'sensor_msgs/msg/Imu', series.stamp_ns,
                                cdr.encode_imu(series.stamp_ns, accel, series.frame_id, 0.0025)))
    odom = contents.odom
    topics.append(TopicData('/odom', 'nav_msgs/msg/Odometry', odom.stamp_ns,
                            cdr.encode_odometry(odom.stamp_ns, odom.distance_m, odom.speed_mps)))
    nan_bag = tmp_path / 'nan_bag'
    write_bag(nan_bag, topics)
    (nan_bag / 'truth').symlink_to(bag / 'truth')
    vehicle_file = ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml'
    result = _cli('process', str(nan_bag), '--vehicle', str(vehicle_file),
                  '--out', str(tmp_path / 'out'), '--quiet')
    assert result.returncode == 0, result.stderr
    assert 'skipped 50 NaN/inf sensor values' in result.stderr
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['counters']['invalid_values'] == 50
    assert min(a['correlation'] for a in summary['accuracy'].values()) >= 0.9
    assert vehicle.name


def test_a_wrong_track_is_reported_not_silently_processed(runs, tmp_path):
    """A rigid-track bag processed as ballasted gives roughness no rail has: a warning."""
    right = _process(runs, tmp_path / 'r', 'default')
    wrong = _process(runs, tmp_path / 'w', 'default', params=replace(PARAMS, track='ballasted'))
    assert right['warnings'] == [] and right['model_check']['verdict'] == 'ok'
    assert min(acc['correlation'] for acc in wrong['accuracy'].values()) < 0.5
    # Both checks: the levels no rail has (per rail), the spectral shape no rail has.
    level, shape = wrong['warnings'][:2], wrong['warnings'][2:]
    assert len(level) == 2 and all('ballasted track' in w for w in level)
    assert len(shape) == 1 and 'fit rigid track far better than the given ballasted' in shape[0]
    assert wrong['model_check']['verdict'] == 'track type'


def test_a_ballasted_track_given_as_rigid_is_reported(runs, tmp_path):
    """The worn rail of flexible_track through a rigid-track filter: +22 dB above ISO 3095.

    Below the level check's 25 dB (a corrugated rail reaches 20-25 dB), so before the model
    check it went without a word; the spectral shape the model leaves gives it away.
    """
    bag, vehicle = runs('flexible_track')
    summary = process_bag(bag, vehicle, tmp_path / 'out', PARAMS, figure=False)
    check = summary['model_check']
    assert check['checked'] and check['verdict'] == 'track type', check
    assert check['scatter_other_db'] < 0.2 * check['scatter_db']
    assert [w for w in summary['warnings'] if 'fit ballasted track far better than the given '
            'rigid' in w]
    assert not any('ISO 3095' in w for w in summary['warnings'])
    told = process_bag(bag, vehicle, tmp_path / 'told', params_for('flexible_track', PARAMS),
                       figure=False)
    assert told['warnings'] == [] and told['model_check']['verdict'] == 'ok'
