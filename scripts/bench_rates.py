"""Accuracy and cost of `process` at sensor rates from 500 Hz to 10 kHz (docs/rates_results.md).

The `default` scenario (20 m/s, 8 sensors, rigid track) cut to `--length-m`, simulated with
its sensors at each rate; the anti-alias filter is the simulator's 4th-order Butterworth at
min(400 Hz, 0.4 rate), as a logger keeps one filter while its rate changes. Each bag carries
its sensor description (delay, cut-off, noise), so the band follows the filter, not the rate.
The simulator stops at 10 kHz (its internal step): the 25 kHz row is the 10 kHz run
resampled by 5/2 (``scipy.signal.resample_poly``: zero phase, so the delay and the truth stay
the simulator's), the rate a campaign logger may record at.

    python scripts/bench_rates.py [--length-m 400] [--rates 500 1000 2000 5000 10000]
                                  [--upsampled-hz 25000]
"""
import argparse
from dataclasses import replace
from fractions import Fraction
from pathlib import Path
import shutil
import sys
import tempfile

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import (code_state, command_line, document_head, markdown_table,  # noqa: E402
                          ROOT, write_document)

from train_rough_ros.app.process import process_bag  # noqa: E402
from train_rough_ros.io import cdr  # noqa: E402
from train_rough_ros.io.bag import (IMU_TYPE, imu_topic, ODOM_TYPE, TopicData,  # noqa: E402
                                    write_bag)
from train_rough_ros.estimation.params import load_params  # noqa: E402
from train_rough_ros.model.vehicle import load_vehicle  # noqa: E402
from train_rough_ros.sim.output import sensor_description, write_simulation  # noqa: E402
from train_rough_ros.sim.scenario import load_scenario  # noqa: E402
from train_rough_ros.sim.simulate import simulate  # noqa: E402

DOC = ROOT / 'docs' / 'rates_results.md'


def simulated(rate_hz: float, length_m: float, work: Path):
    """Simulate the scenario at ``rate_hz`` into ``work/bag_<rate>``; returns bag and result."""
    scenario = load_scenario('default')
    sensors = replace(scenario.sensors, rate_hz=rate_hz, aa_cutoff_hz=min(400.0, 0.4 * rate_hz))
    scenario = replace(scenario, length_m=length_m, sensors=sensors,
                       internal_rate_hz=max(scenario.internal_rate_hz, 2 * rate_hz))
    result = simulate(scenario)
    bag = work / f'bag_{rate_hz:g}'
    write_simulation(result, bag)
    return bag, result


def upsampled(result, bag: Path, rate_hz: float) -> Path:
    """Resample the run of ``bag`` to ``rate_hz``: a new bag with the same truth."""
    factor = Fraction(rate_hz / result.scenario.sensors.rate_hz).limit_denominator(100)
    accel = signal.resample_poly(result.accel_mps2, factor.numerator, factor.denominator, axis=0)
    t0_ns = int(round(result.scenario.start_time_unix_s * 1e9))
    imu_ns = t0_ns + np.round(np.arange(len(accel)) / rate_hz * 1e9).astype(np.int64)
    topics = [TopicData(imu_topic(name), IMU_TYPE, imu_ns, cdr.encode_imu(
        imu_ns, accel[:, i], name, result.noise_variance_mps2_sq))
        for i, name in enumerate(result.sensor_names)]
    odom_ns = t0_ns + np.round(result.odom_time_s * 1e9).astype(np.int64)
    topics.append(TopicData('/odom', ODOM_TYPE, odom_ns, cdr.encode_odometry(
        odom_ns, result.odom_distance_m, result.odom_speed_mps)))
    out = bag.with_name(f'bag_{rate_hz:g}')
    write_bag(out, topics, custom_data=sensor_description(result).to_custom_data())
    shutil.copytree(bag / 'truth', out / 'truth')
    return out


def row(bag: Path, rate_hz: float, cutoff_hz: float, work: Path) -> dict:
    """Process ``bag``; the numbers of one row."""
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')
    summary = process_bag(bag, vehicle, work / f'out_{rate_hz:g}',
                          load_params(ROOT / 'config' / 'estimator.yaml'), figure=False)
    accuracy = summary['accuracy'].values()
    return {'rate': rate_hz, 'cutoff': cutoff_hz,
            'band_cm': summary['identifiable_band_m'][0] * 100,
            'correlation': min(a['correlation'] for a in accuracy),
            'worst_db': max(a['max_abs_level_error_db'] for a in accuracy),
            'filter_us': 1e6 * summary['filter_s'] / summary['samples'],
            'realtime': summary['filter_realtime_factor'],
            'delay_ms': summary['sensor']['delay_s']['value'] * 1e3,
            'assumed': summary['sensor']['assumed']}


def main(argv=None) -> int:
    """Run the rates and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--length-m', type=float, default=400.0)
    parser.add_argument('--rates', type=float, nargs='+',
                        default=[500.0, 1000.0, 2000.0, 5000.0, 10000.0])
    parser.add_argument('--upsampled-hz', type=float, default=25000.0,
                        help='the last rate resampled to this (0: none)')
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.rates:
            bag, result = simulated(rate, args.length_m, Path(tmp))
            rows.append(row(bag, rate, result.scenario.sensors.cutoff_hz, Path(tmp)))
            print(rows[-1], file=sys.stderr, flush=True)
        if args.upsampled_hz:
            bag = upsampled(result, bag, args.upsampled_hz)
            rows.append(row(bag, args.upsampled_hz, result.scenario.sensors.cutoff_hz,
                            Path(tmp)))
            rows[-1]['rate_text'] = f'{args.upsampled_hz:g} (from {rate:g})'
            print(rows[-1], file=sys.stderr, flush=True)
    lines = document_head('Sampling rates: accuracy and cost of `process`',
                          command_line('bench_rates.py', argv), code_state())
    lines += [f'The `default` scenario cut to {args.length_m:g} m (20 m/s, 8 sensors, rigid '
              'track), its sensors at each rate behind a 4th-order Butterworth at min(400 Hz, '
              '0.4 rate); the bag describes its sensors, so `process` assumes nothing '
              '(`assumed` empty). Band: the short end, `v / (0.32 min(fs, f_c / 0.4))`; '
              'accuracy: the worse rail against the truth, defect zones bridged; cost: the '
              'filter stage per instant of 8 samples (with its set-up, which weighs on the '
              'short 500 Hz run).', '']
    header = ['rate (Hz)', 'cut-off (Hz)', 'delay (ms)', 'band from (cm)', 'correlation',
              'worst band (dB)', 'filter (µs per instant)', 'filter × real time', 'assumed']
    lines += markdown_table(header, [
        [r.get('rate_text') or f"{r['rate']:g}", f"{r['cutoff']:g}", f"{r['delay_ms']:.3f}",
         f"{r['band_cm']:.2f}", f"{r['correlation']:.3f}", f"{r['worst_db']:.2f}",
         f"{r['filter_us']:.1f}", f"{r['realtime']:g}", ', '.join(r['assumed']) or 'none']
        for r in rows])
    write_document(DOC, '\n'.join(lines) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
