"""roughness_node over real DDS, in separate processes; the launch file; bad parameters."""
import ast
from dataclasses import replace
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
rclpy = pytest.importorskip('rclpy')


def _env(domain: int):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _node(domain: int, *ros_args):
    return subprocess.Popen([sys.executable, '-m', 'train_rough_ros.ros.node', '--ros-args',
                             '--params-file', str(ROOT / 'config' / 'node.yaml'), *ros_args],
                            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.fixture(scope='module')
def dds_run(tmp_path_factory):
    """Node and replay of the committed bag, as separate processes; what a probe received."""
    return _dds_run(tmp_path_factory.mktemp('dds'))


def _dds_run(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from train_rough_ros.analysis.defects import DetectorParams
    from train_rough_ros.estimation.params import load_params
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.io.mcap_stream import BagStream
    from train_rough_ros.model.vehicle import load_vehicle
    from train_rough_ros.pipeline.offline import live_bins
    domain = 40 + os.getpid() % 150
    # Default parameters (scale calibration on) and the sensor's delay, as a node is told it:
    # the bag's sensor description gives it to process and live_bins, not to a node.
    # The detector's look-ahead off: its default 48 m delay is longer than this 120 m bag
    # leaves after the start-up (tested in test_alerts); off, the delay is 12 m. The wheel
    # trackers off too: they hold a wheel's first 120 m, all of this bag (the live path with
    # them: test_wheels_end_to_end.py).
    node = _node(domain, '-p', 'sensor_delay_s:=0.001039447', '-p', 'detector.lead_m:=0.0',
                 '-p', 'wheel_separation:=false')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    rclpy.init()
    probe = rclpy.create_node('probe')
    got = {'left': [], 'right': [], 'defects': [], 'diagnostics': [], 'quality': []}
    reliable = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    for rail in ('left', 'right'):
        probe.create_subscription(PointStamped, f'/roughness_node/roughness/{rail}',
                                  lambda m, rail=rail: got[rail].append((m.point.x, m.point.z,
                                                                         m.point.y)),
                                  reliable)
    probe.create_subscription(DiagnosticArray, '/roughness_node/quality',
                              lambda m: got['quality'].extend(m.status), reliable)
    probe.create_subscription(DiagnosticArray, '/roughness_node/defects',
                              lambda m: got['defects'].extend(m.status),
                              QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
    probe.create_subscription(DiagnosticArray, '/diagnostics',
                              lambda m: got['diagnostics'].append(m), 10)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not got['diagnostics']:
            rclpy.spin_once(probe, timeout_sec=0.1)        # the node is up and publishing
        assert got['diagnostics'], node.stderr.read() if node.poll() is not None else ''
        replay = subprocess.Popen([sys.executable, '-m', 'train_rough_ros.app.cli', 'replay',
                                   str(BAG)], env=_env(domain), stderr=subprocess.PIPE,
                                  text=True)
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and (replay.poll() is None or time.monotonic() <
                                               deadline - 32):
            rclpy.spin_once(probe, timeout_sec=0.05)
        end = time.monotonic() + 3
        while time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.05)
        assert replay.returncode == 0, replay.stderr.read()
    finally:
        node.terminate()
        node.wait(timeout=10)
        probe.destroy_node()
        rclpy.shutdown()
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')
    params = replace(load_params(ROOT / 'config' / 'estimator.yaml'), wheel_separation=False)
    summary = process_bag(BAG, vehicle, tmp_path / 'out', params, figure=False)
    offline = np.genfromtxt(tmp_path / 'out' / 'roughness.csv', delimiter=',', skip_header=1)
    node_yaml = yaml.safe_load((ROOT / 'config' / 'node.yaml').read_text())
    node_params = node_yaml['/**']['ros__parameters']
    got['in_process'] = live_bins(BagStream(BAG), vehicle, params,
                                  node_params['sampling_rate_hz'], node_params['max_speed_mps'],
                                  detector=DetectorParams(lead_m=0.0))
    return got, offline, summary


def test_outputs_arrive_over_dds(dds_run):
    got, _, summary = dds_run
    for rail in ('left', 'right'):
        live = np.array(got[rail])
        assert len(live) > 5000
        assert np.all(np.diff(live[:, 0]) > 0)                 # increasing chainage
    # Alerts arrive, latched, with the interface's keys (the weld: the test below).
    defects = [(s.name, {kv.key: kv.value for kv in s.values}) for s in got['defects']]
    assert defects and all(name in ('defect/left', 'defect/right') for name, _ in defects)
    keys = {'chainage_m', 'rail', 'kind', 'depth_m', 'length_m', 'score'}
    assert all(keys <= set(values) for _, values in defects)
    # Each bin's std in point.y, where the estimate holds (~/quality): the start-up first.
    for rail in ('left', 'right'):
        std = np.array(got[rail])[:, 2]
        assert np.all(std > 0) and np.all(std < 1e-4)
    stretches = [{kv.key: kv.value for kv in s.values} for s in got['quality']]
    assert {s['rail'] for s in stretches if s['reason'] == 'startup'} == {'left', 'right'}
    assert all(float(s['from_m']) < float(s['to_m']) for s in stretches)
    names = {s.name for array in got['diagnostics'] for s in array.status}
    assert 'roughness_node: filter' in names and 'roughness_node: odometry' in names
    # The filter's status names the track and the live plausibility check (per 100 m; the
    # 120 m bag may end before its first section is final: test_live checks the values).
    from diagnostic_msgs.msg import DiagnosticStatus
    final = [s for s in got['diagnostics'][-1].status if s.name == 'roughness_node: filter'][0]
    values = {kv.key: kv.value for kv in final.values}
    assert final.level == DiagnosticStatus.OK and values['track'] == 'rigid'
    assert 'left rail: worst band above ISO 3095, recent sections (dB)' in values
    assert summary['defects_found'] >= 2
    # The support status: on this rigid track no sleeper line, and it says so.
    support = [s for s in got['diagnostics'][-1].status if s.name == 'roughness_node: support'][0]
    values = {kv.key: kv.value for kv in support.values}
    assert support.message == 'no sleeper line'
    assert values['left rail: sleeper spacing (m)'] == 'none'


def test_every_sample_arrives_and_none_is_lost(dds_run):
    """The bag's 8 x 6001 Imu messages all reach the node, with no sequence gap."""
    got, _, _ = dds_run
    inputs = {s.name: {kv.key: kv.value for kv in s.values}
              for s in got['diagnostics'][-1].status if ': input ' in s.name}
    assert len(inputs) == 8
    assert sum(int(v['received']) for v in inputs.values()) == 8 * 6001, \
        {name: (v['received'], v['lost in transport']) for name, v in inputs.items()}
    assert all(int(v['lost in transport']) == 0 and int(v['wrong frame id']) == 0
               for v in inputs.values())


def test_node_publishes_what_the_shared_pipeline_gives_in_process(dds_run):
    """Over DDS, between processes, the node's bins are the pipeline's: same code, same data."""
    got = dds_run[0]
    for rail in ('left', 'right'):
        live = np.array(got[rail])
        ref = got['in_process']['bins'][rail]
        index = np.round((live[:, 0] - ref.chainage_m[0]) / 0.01).astype(int)
        assert np.allclose(ref.chainage_m[index], live[:, 0], rtol=0, atol=1e-9)
        # Exactly the same where the node's first instants were complete. Over DDS a sensor's
        # first messages may reach it after the front end's hold (in some runs, also before
        # this change): those instants go in incomplete, and the start differs, fading with
        # the bias removal's 5 s running mean (seen: up to 0.6 um, 5 % of the signal, over the
        # first ~80 m; the first 10 m more). Past 10 m within 1 um, and exact in most runs.
        steady = live[:, 0] > ref.chainage_m[0] + 10.0
        np.testing.assert_allclose(live[steady, 1], ref.roughness_m[index][steady], rtol=0,
                                   atol=1e-6)
        assert np.corrcoef(live[steady, 1], ref.roughness_m[index][steady])[0, 1] > 0.999
        # Everything the pipeline finished before the bag ended was published.
        final = ref.chainage_m[np.isfinite(ref.roughness_m)] <= live[-1, 0]
        assert len(live) == final.sum()


def test_live_profile_matches_offline_processing(dds_run):
    """``process`` re-bins with the final odometry scale; the node used the scale known then."""
    got, offline, summary = dds_run
    defects = [(s.name, {kv.key: kv.value for kv in s.values}) for s in got['defects']]
    welds = [float(v['chainage_m']) for name, v in defects
             if name == 'defect/left' and v['kind'] == 'weld']
    assert any(abs(x - 60.0) < 0.25 for x in welds)            # the bag's weld
    for column, rail in ((1, 'left'), (2, 'right')):
        live = np.array(got[rail])
        reference = np.interp(live[:, 0], offline[:, 0], offline[:, column])
        overlap = live[:, 0] > 40.0                             # after the start-up transient
        assert np.corrcoef(live[overlap, 1], reference[overlap])[0, 1] >= 0.999
        # The refinement moves a bin by (final scale - scale then) x distance: here the scale
        # stays within 1e-5 of 0, a shift < 1.2 mm over the 120 m, far below the 1 cm bins.
        assert abs(summary['odometry_scale_error']) < 1e-5


def test_a_calibration_file_shows_in_diagnostics(tmp_path):
    """Started with ``calibration: FILE``, the node filters with its values and says so."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from train_rough_ros.model.vehicle import load_vehicle, vehicle_to_dict
    coach = load_vehicle(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')
    given = coach.contact.hertz_constant_n_per_m1p5
    path = tmp_path / 'calibration.yaml'
    path.write_text(yaml.safe_dump({
        'calibration': {'applied': True, 'values': {'contact.hertz_constant_n_per_m1p5': {
            'given': given, 'calibrated': 0.8 * given}}},
        'vehicle': vehicle_to_dict(coach), 'track': 'rigid'}))
    domain = 20 + os.getpid() % 20
    node = _node(domain, '-p', f'calibration:={path}')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    rclpy.init()
    probe = rclpy.create_node('calibration_probe')
    got = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not got:
            rclpy.spin_once(probe, timeout_sec=0.1)
    finally:
        node.terminate()
        node.wait(timeout=10)
        probe.destroy_node()
        rclpy.shutdown()
    assert got, node.stderr.read()
    status = {s.name: s for s in got[-1].status}['roughness_node: calibration']
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.OK, status.message
    assert values['mode'] == 'file' and values['file'] == str(path)
    assert values['Hertz constant: given, in use'].endswith('(x0.800)')


@pytest.mark.parametrize('args, message', [
    (['-p', 'vehicle_file:=/nonexistent/coach.yaml'], 'file not found'),
    (['-p', 'q_p_m2:=-1.0'], 'q_p_m2: must be > 0'),
    (['-p', 'sensor_names:=[a]', '-p', 'sensor_wheelsets:=[7]', '-p', 'sensor_sides:=[left]'],
     'wheelset: must be 1..4'),
    (['-p', 'input_queue_depth:=50'], 'holds less than 4 processing periods'),
    (['-p', 'sensor_frame_ids:=[a, b]'], 'sensor_frame_ids has 2 entries for 8 sensors'),
    (['-p', 'track:=gravel'], "track 'gravel': no such track file"),
])
def test_wrong_parameter_stops_the_node_with_one_line(args, message):
    node = _node(200 + os.getpid() % 30, *args)
    _, err = node.communicate(timeout=60)
    assert node.returncode == 2
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and message in lines[0] and 'Traceback' not in err


def test_launch_file_names_the_executable_and_a_parameter_file_that_parses():
    source = (ROOT / 'launch' / 'train_rough.launch.py').read_text()
    tree = ast.parse(source)
    constants = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)}
    setup = (ROOT / 'setup.py').read_text()
    assert f"{constants['EXECUTABLE']} = train_rough_ros.ros.node:main" in setup
    assert constants['PACKAGE'] == 'train_rough_ros'
    params = yaml.safe_load((ROOT / 'config' / 'node.yaml').read_text())
    declared = params['/**']['ros__parameters']
    assert 'vehicle_file' in declared and 'q_p_m2' in declared
    assert (ROOT / 'config' / 'node.yaml').relative_to(ROOT).as_posix() == \
        constants['PARAMS_FILE'].replace(os.sep, '/')
