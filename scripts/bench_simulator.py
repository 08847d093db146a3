"""Benchmark: simulator speed on a scenario, in simulated seconds per wall-clock second.

Usage: python scripts/bench_simulator.py [--scenario default]
"""
import argparse
import tempfile
import time

from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate


def main():
    """Time simulate() and write_simulation() and print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='default')
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    simulate(load_scenario('short'))             # JIT warm-up (cached on disk afterwards)
    t0 = time.perf_counter()
    result = simulate(scenario)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write_simulation(result, f'{tmp}/bag')
    t2 = time.perf_counter()
    data_s = result.duration_s
    messages = len(result.imu_time_s) * len(result.sensor_names) + len(result.odom_time_s)
    print(f'scenario {scenario.name}: {data_s:.1f} s of data, {len(result.sensor_names)} '
          f'sensors, internal rate {scenario.internal_rate_hz:g} Hz')
    print(f'simulate:  {t1 - t0:6.2f} s wall  -> {data_s / (t1 - t0):6.2f} simulated s per s')
    print(f'write bag: {t2 - t1:6.2f} s wall  -> {messages / (t2 - t1) / 1e3:6.1f} k messages/s')
    print(f'total:     {t2 - t0:6.2f} s wall  -> {data_s / (t2 - t0):6.2f} simulated s per s')


if __name__ == '__main__':
    main()
