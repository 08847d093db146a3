"""Benchmark: roughness_node live at 1x, 8 sensors at 1 kHz, for 60 s of data.

Usage: python scripts/bench_node.py [--seconds 60] [--track ballasted] [--calibration auto]
       [--param NAME:=VALUE ...]

Simulates the default scenario for the given duration, starts the node and the replay as
separate processes (DDS on localhost), and prints the node's CPU use (% of one core, from
/proc), its processing latency (arrival of the sample that completes a bin to the bin's
publication, p50/p99, from its diagnostics), how far behind the leading wheelset bins become
final (measured on the bins received), and the samples dropped. ``--track`` gives the node's
filter a track model (64 states instead of 32): its cost; the bag stays the default scenario's.
``--param`` passes more node parameters (e.g. ``wheel_separation:=false``: the wheel trackers'
cost by difference).
"""
import argparse
from dataclasses import replace
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main():
    """Run and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--track', default='rigid', help="the node's track parameter")
    parser.add_argument('--calibration', default='off', help="the node's calibration parameter")
    parser.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='another node parameter (repeatable)')
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID='77', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.update(ROS_DOMAIN_ID='77', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    with tempfile.TemporaryDirectory() as tmp:
        scenario = replace(load_scenario('default'), length_m=20.0 * args.seconds)
        print(f'simulating {args.seconds:.0f} s of the default scenario ...', flush=True)
        vehicle_offset = max(simulate(replace(scenario, length_m=1.0)).vehicle
                             .wheelset_offsets_m)
        write_simulation(simulate(scenario), f'{tmp}/bag')
        node = subprocess.Popen([sys.executable, '-m', 'train_rough_ros.ros.node', '--ros-args',
                                 '--params-file', str(ROOT / 'config' / 'node.yaml'),
                                 '-p', 'scale_calibration:=false', '-p', f'track:={args.track}',
                                 '-p', f'calibration:={args.calibration}',
                                 *[a for p in args.param for a in ('-p', p)]],
                                env=env)
        rclpy.init()
        probe = rclpy.create_node('bench_probe')
        lags, diag, odom = [], {}, {'d': 0.0}
        probe.create_subscription(Odometry, '/odom',
                                  lambda m: odom.update(d=m.pose.pose.position.x), 100)
        probe.create_subscription(
            PointStamped, '/roughness_node/roughness/left',
            lambda m: lags.append(odom['d'] + vehicle_offset - m.point.x),
            QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))

        p99_s = []

        def on_diag(msg):
            for s in msg.status:
                diag[s.name] = {kv.key: kv.value for kv in s.values}
                if s.name.endswith(': filter') and int(diag[s.name]['bins published']):
                    p99_s.append(float(diag[s.name]['latency p99 (s)']))
        probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
        end = time.monotonic() + 15
        while not diag and time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.1)
        replay = subprocess.Popen([sys.executable, '-m', 'train_rough_ros.app.cli', 'replay',
                                   f'{tmp}/bag', '--no-clock'], env=env)
        cpu0, wall0 = _cpu_seconds(node.pid), time.monotonic()
        while replay.poll() is None:
            rclpy.spin_once(probe, timeout_sec=0.05)
        cpu1, wall1 = _cpu_seconds(node.pid), time.monotonic()
        end = time.monotonic() + 3
        while time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.05)
        node.terminate()
        node.wait(timeout=10)
        probe.destroy_node()
        rclpy.shutdown()
    inputs = [v for k, v in diag.items() if ': input ' in k]
    received = sum(int(v['received']) for v in inputs)
    dropped = sum(int(v['late']) + int(v['invalid']) for v in inputs)
    expected = int(len(inputs) * (args.seconds * 1000 + 1))
    filt = diag.get('roughness_node: filter', {})
    print(f"\nnode CPU: {100 * (cpu1 - cpu0) / (wall1 - wall0):.1f} % of one core over "
          f'{wall1 - wall0:.1f} s of replay ({len(inputs)} sensors at 1 kHz)')
    print(f"processing latency: p50 {1e3 * float(filt.get('latency p50 (s)', 'nan')):.1f} ms, "
          f"p99 {1e3 * float(filt.get('latency p99 (s)', 'nan')):.1f} ms (last 10 s); worst "
          f'p99 of any 10 s window {1e3 * max(p99_s, default=float("nan")):.1f} ms')
    lags = np.array(lags[len(lags) // 10:])
    print(f'bins final behind the leading wheelset: median {np.median(lags):.1f} m, '
          f'max {lags.max():.1f} m')
    print(f"calibration: {diag.get('roughness_node: calibration')}")
    lost = sum(int(v.get('lost in transport', 0)) for v in inputs)
    print(f'samples: {received} received of {expected} sent ({expected - received} missing; '
          f'the node counted {lost} sequence gaps), {dropped} dropped by the node')


if __name__ == '__main__':
    main()
