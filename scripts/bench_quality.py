"""Where the estimate holds: the start-up length and the wheel-flight flags, measured.

1. Start-up. The default coach's 1 km run is filtered from its start and again from 10, 20
   and 30 s in; the bins of the late start are compared with those of the run already under
   way at the same chainage (no truth needed: the difference is the start-up transient, the
   band-pass's edge included), as a share of the signal's rms, against the distance from the
   late start. ``estimation/quality.py`` flags 0.25 s and 1.3 longest wavelengths (3.9 m).
2. Wheel flight. Simulated runs where the wheels leave the rail (the study's 4-sensor layout
   at 27 m/s at ISO 3095 -4, -4.5, -5 dB; the default coach at its squats) are processed;
   ``summary.json: quality_accuracy`` scores ``quality.csv`` against ``truth/contact_loss.csv``.

Writes ``docs/quality_results.md``. Bags are cached under ``/tmp/bench_quality``.

    python scripts/bench_quality.py
"""
import argparse
from dataclasses import replace
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import code_state, command_line, document_head, markdown_table, ROOT  # noqa

CACHE = Path('/tmp/bench_quality')
FLIGHT_RUNS = (('brief_flights', -4.0), ('brief_flights', -4.5), ('brief_flights', -5.0),
               ('default', None))
LATE_STARTS_S = (10.0, 20.0, 30.0)
DISTANCES_M = (1.0, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 10.0, 20.0)


def _bag(name: str, level_db, length_m=None) -> Path:
    """Simulate (once) scenario ``name`` at ``level_db`` (None: its own); return the bag."""
    from train_rough_ros.sim.output import write_simulation
    from train_rough_ros.sim.scenario import load_scenario
    from train_rough_ros.sim.simulate import simulate
    tag = f'{name}_{level_db}' if level_db is not None else name
    bag = CACHE / tag / 'bag'
    if not (bag / 'metadata.yaml').is_file():
        scenario = load_scenario(name)
        if level_db is not None:
            scenario = replace(scenario, level_offset_db=level_db)
        if length_m is not None:
            scenario = replace(scenario, length_m=length_m)
        write_simulation(simulate(scenario), bag)
    return bag


def _run_from(vehicle, contents, t0_s: float):
    """Return the left rail's streamed bins, the estimator started ``t0_s`` into the run."""
    from train_rough_ros.estimation.binning import merge_bins
    from train_rough_ros.estimation.estimator import RoughnessEstimator
    from train_rough_ros.estimation.params import EstimatorParams
    from train_rough_ros.io.bag import imu_topic
    series = [contents.imu[imu_topic(s.name)] for s in vehicle.sensors]
    t = series[0].stamp_ns * 1e-9
    accel = np.column_stack([s.accel_z_mps2 for s in series])
    odom = contents.odom
    params = EstimatorParams(sensor_delay_s=0.001039447, scale_calibration=False)
    est = RoughnessEstimator(vehicle, params, 1000.0, max_speed_mps=20.0)
    est.push_odometry(odom.stamp_ns * 1e-9, odom.distance_m, odom.speed_mps)
    first = int(np.searchsorted(t - t[0], t0_s))
    out = {}
    for a in range(first, len(t), 5000):
        out = merge_bins(out, est.push_imu(t[a:a + 5000], accel[a:a + 5000]))
    return merge_bins(out, est.finish())['left']


def startup_table():
    """Rows: late start (s) and the share of the signal's rms left per distance from it."""
    from train_rough_ros.io.bag import read_bag
    from train_rough_ros.model.vehicle import load_vehicle
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml')
    contents = read_bag(_bag('default', None))
    reference = _run_from(vehicle, contents, -1.0)
    signal = np.nanstd(reference.roughness_m)
    rows = []
    for t0 in LATE_STARTS_S:
        late = _run_from(vehicle, contents, t0)
        at = np.searchsorted(reference.chainage_m, late.chainage_m - 1e-6)
        difference = late.roughness_m - reference.roughness_m[at]
        into = late.chainage_m - late.chainage_m[0]
        cells = []
        for d in DISTANCES_M:
            near = (into >= d - 0.5) & (into < d + 0.5)
            cells.append(f'{np.sqrt(np.nanmean(difference[near] ** 2)) / signal:.3f}')
        rows.append([f'{t0:g}'] + cells)
    return rows


def flight_table():
    """Rows: run, contact lost, truth flights > 2 cm, flagged, flagged without truth."""
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import load_params
    from train_rough_ros.model.vehicle import load_vehicle
    params = load_params(ROOT / 'config' / 'estimator.yaml')
    rows = []
    for name, level in FLIGHT_RUNS:
        bag = _bag(name, level)
        vehicle = load_vehicle(bag / 'truth' / 'vehicle.yaml')      # the exact file
        out = bag.parent / 'out'
        summary = process_bag(bag, vehicle, out, params, figure=False)
        truth = (bag / 'truth' / 'scenario.yaml').read_text()
        lost = next((line.split(':')[1].strip() for line in truth.splitlines()
                     if line.strip().startswith('contact_loss_fraction')), '?')
        for rail, score in summary['quality_accuracy'].items():
            rows.append([f"{name}{'' if level is None else f' at {level:g} dB'}", rail,
                         f'{100 * float(lost):.2f} %', str(score['true_flights_longer_than_2cm']),
                         f"{100 * (score['flights_flagged'] or 0):.0f} %",
                         f"{100 * score['flight_flagged_without_truth']:.2f} %"])
    return rows


def main(argv=None) -> int:
    """Measure, print and write ``docs/quality_results.md``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    lines = document_head('Where the estimate holds: start-up and wheel flight (issue #13)',
                          command_line('bench_quality.py', argv), code_state())
    lines += ['## Start-up', '', 'Bins of a run started late against the run already under '
              'way, rms of the difference over the signal\'s rms, per distance (m) from the '
              'late start (default coach, 20 m/s; the band-pass edge included):', '']
    lines += markdown_table(['late start (s)'] + [f'{d:g} m' for d in DISTANCES_M],
                            startup_table())
    lines += ['', '## Wheel flight', '', '`quality.csv` against `truth/contact_loss.csv` '
              '(`summary.json: quality_accuracy`; bounds of the issue: >= 90 % flagged, '
              '<= 2 % flagged where the truth has none):', '']
    lines += markdown_table(['run', 'rail', 'contact lost', 'true flights > 2 cm',
                             'inside a flagged stretch', 'flagged without truth'],
                            flight_table())
    text = '\n'.join(lines) + '\n'
    print(text)
    (ROOT / 'docs' / 'quality_results.md').write_text(text, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
