"""Benchmark: reduced vs full model, steady-state vs time-varying DKF, on one bag.

Usage: python scripts/bench_estimator.py [--bag BAG_DIR] [--repeat 5] [--track ballasted]

Without --bag the default scenario is simulated into a temporary folder first. Prints, per
variant: the filter's cost per sample (the DKF alone, best of --repeat), the real-time factor
of the whole offline run (read + estimate + detect + write, best and median of --repeat), the
accuracy against the bag's truth, and the reduced/full speed ratios (the seed study: 4.7x).
"""
import argparse
from dataclasses import replace
import tempfile
import time

import numpy as np

from train_rough_ros.estimation.estimator import filter_model, RoughnessEstimator
from train_rough_ros.estimation.params import load_params
from train_rough_ros.paths import config_path
from train_rough_ros.estimation.preprocess import BiasRemover
from train_rough_ros.app.process import process_bag
from train_rough_ros.io.bag import imu_topic, read_bag
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.model.vehicle import load_vehicle


def _filter_us_per_sample(bag, vehicle, params, repeat):
    contents = read_bag(bag)
    series = [contents.imu[imu_topic(s.name)] for s in vehicle.sensors]
    n_common = min(len(s.stamp_ns) for s in series)
    table = np.column_stack([s.accel_z_mps2[:n_common] for s in series])
    fs = 1e9 / float(np.median(np.diff(series[0].stamp_ns)))
    y = BiasRemover(table.shape[1], params.bias_time_constant_s, fs).apply(table)
    n = len(y) if params.filter == 'steady_state' else min(len(y), 10000)
    best = np.inf
    for _ in range(repeat):
        estimator = RoughnessEstimator(vehicle, params, fs, 0.0025, max_speed_mps=20.0)
        t0 = time.perf_counter()
        estimator.filter.run(y[:n])
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def main():
    """Run the variants and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag')
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--track', default='rigid',
                        help="the filter's track (rigid, ballasted; as the bag's scenario)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag
        if bag is None:
            bag = f'{tmp}/default'
            print('simulating the default scenario ...', flush=True)
            write_simulation(simulate(load_scenario('default')), bag)
        vehicle = load_vehicle(f'{bag}/truth/vehicle.yaml')
        base = replace(load_params(config_path('estimator.yaml')), track=args.track)
        rows = {}
        for model in ('reduced', 'full'):
            for kind in ('steady_state', 'time_varying'):
                params = replace(base, model=model, filter=kind)
                us = _filter_us_per_sample(bag, vehicle, params, args.repeat)
                times, summary = [], None
                for _ in range(args.repeat if kind == 'steady_state' else 1):
                    filter_model.cache_clear()     # every run builds its model, as the CLI
                    summary = process_bag(bag, vehicle, f'{tmp}/out', params, figure=False)
                    times.append(summary['processing_s'])
                rows[(model, kind)] = (us, summary['duration_s'] / min(times),
                                       summary['duration_s'] / float(np.median(times)), summary)
        print(f"\nbag {bag}: {summary['samples']} samples x {summary['sensors']} sensors, "
              f"{summary['duration_s']:.1f} s\n")
        print(f"{'model':8} {'filter':13} {'states':>6} {'us/sample':>10} {'RTF best':>8} "
              f"{'median':>7} {'corr L':>7} {'corr R':>7} {'max dL (dB)':>11}")
        for (model, kind), (us, rtf, rtf_median, s) in rows.items():
            acc = s['accuracy']
            print(f"{model:8} {kind:13} {s['model_states']:6d} {us:10.2f} {rtf:8.1f} "
                  f"{rtf_median:7.1f} "
                  f"{acc['left']['correlation']:7.4f} {acc['right']['correlation']:7.4f} "
                  f"{max(a['max_abs_level_error_db'] for a in acc.values()):11.2f}")
        for kind in ('steady_state', 'time_varying'):
            ratio = rows[('full', kind)][0] / rows[('reduced', kind)][0]
            print(f'reduced/full speed ratio, {kind} filter: {ratio:.2f}x')
        print('RTF: data seconds per wall second of `process` (read, model, estimate, detect, '
              'write; best and median of --repeat runs, time-varying: one run); the one-time '
              'start-up (numba loading the filter loop, ~0.15 s once per process) apart')


if __name__ == '__main__':
    main()
