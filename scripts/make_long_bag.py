"""Make long recordings for the benchmark: a 6 km loop simulated once, repeated for an hour.

Usage: python scripts/make_long_bag.py [--cache /tmp/h6] [--laps 1 12] [--regenerate]

The simulator (``train-rough simulate``) is the source of truth, but it runs ~5 simulated s per
wall s: an hour would cost ~12 min. So one 5-minute run of the default vehicle is simulated
(``loop_6km``: the default scenario on a 6 km track at 20 m/s, its 8 welds and squats repeated
every kilometre) and cached; a long recording is that run repeated: **a train going round a
6 km loop N times**, with continuous time stamps (the loop's last sample, at 300 s, is the
next lap's first) and a continuous odometry distance (lap k adds k x 6 km). Each lap is the
same rails, the same bias and the same noise; only the seam at each lap start (the run-in's
smooth rail after the last metre's roughness) is not physical.

The recordings are written like ``ros2 bag record -s mcap --max-bag-duration 900``: one
``.mcap`` file per 15 minutes of data (zstd chunks), listed in ``metadata.yaml``, messages of
all topics interleaved in time order, by the package's own
:class:`~train_rough_ros.io.bag.BagWriter`. Messages are encoded (:mod:`~train_rough_ros.io.cdr`)
and written lap by lap, ``BLOCK_S`` of data at a time: the generator's memory is the lap's
series and one block, whatever the length.
No ``truth/`` folder is written: the long bag is like a recording made outside the project.
"""
import argparse
from pathlib import Path
import shutil
import subprocess
import sys
import time

import numpy as np

from train_rough_ros.io import cdr
from train_rough_ros.io.bag import BagWriter, IMU_TYPE, ODOM_TYPE, read_bag
from train_rough_ros.io.yamlio import dump_yaml, load_yaml
from train_rough_ros.paths import config_path

LOOP_LENGTH_M = 6000.0          # one lap: 300 s at 20 m/s
MAX_FILE_DURATION_S = 900.0     # ros2 bag record --max-bag-duration 900
BLOCK_S = 10.0                  # data written per step: bounds the generator's memory
DEFAULT_CACHE = Path('/tmp/h6')
NS = 1_000_000_000


def loop_scenario(path: Path) -> Path:
    """Write the 6 km loop's scenario: ``default.yaml`` with its defects repeated per km."""
    data = load_yaml(config_path('scenarios', 'default.yaml'))
    defects = [dict(d, chainage_m=d['chainage_m'] + 1000.0 * km)
               for km in range(int(LOOP_LENGTH_M // 1000)) for d in data['defects']]
    data.update(name='loop_6km', length_m=LOOP_LENGTH_M, defects=defects,
                vehicle=str(config_path('vehicles', 'manchester_coach.yaml')),
                description='default scenario on a 6 km loop (benchmark lap: 300 s at '
                            '20 m/s), defects of the default repeated every km')
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_yaml(data, path)
    return path


def simulated_loop(cache: Path, regenerate: bool = False) -> Path:
    """Simulate the 5-minute lap once with ``train-rough simulate``; reuse the cached bag."""
    bag = cache / 'sim_loop_6km'
    if (bag / 'metadata.yaml').is_file() and not regenerate:
        return bag
    if bag.exists():
        shutil.rmtree(bag)
    scenario = loop_scenario(cache / 'loop_6km.yaml')
    print(f'simulating {scenario} into {bag} (1-2 min) ...', flush=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', 'simulate', '--scenario',
                    str(scenario), '--out', str(bag), '--quiet'], check=True)
    print(f'simulated in {time.perf_counter() - t0:.0f} s', flush=True)
    return bag


class _Lap:
    """The simulated lap, cut to one period: stamps in ``[t0, t0 + period)``."""

    def __init__(self, bag: Path):
        contents = read_bag(bag)
        odom = contents.odom
        self.t0_ns = int(odom.stamp_ns[0])
        self.period_ns = int(odom.stamp_ns[-1]) - self.t0_ns
        self.lap_m = float(odom.distance_m[-1] - odom.distance_m[0])
        keep = odom.stamp_ns < self.t0_ns + self.period_ns
        self.odom = (odom.stamp_ns[keep] - self.t0_ns, odom.distance_m[keep],
                     odom.speed_mps[keep])
        self.imu = {}
        for topic, series in sorted(contents.imu.items()):
            keep = series.stamp_ns < self.t0_ns + self.period_ns
            self.imu[topic] = (series.stamp_ns[keep] - self.t0_ns, series.accel_z_mps2[keep],
                               series.frame_id, series.variance_mps2_sq or 0.0)


def _blocks(lap: _Lap, laps: int):
    """Yield (end ns, ``[(topic, msgtype, stamp_ns, rows)]``) per ``BLOCK_S`` of data."""
    block_ns = int(BLOCK_S * NS)
    for k in range(laps):
        offset_ns = lap.t0_ns + k * lap.period_ns
        for start in range(0, lap.period_ns, block_ns):
            stop = min(start + block_ns, lap.period_ns)
            out = []
            for topic, (rel_ns, accel, frame, variance) in lap.imu.items():
                i, j = np.searchsorted(rel_ns, [start, stop])
                stamps = rel_ns[i:j] + offset_ns
                out.append((topic, IMU_TYPE, stamps,
                            cdr.encode_imu(stamps, accel[i:j], frame, variance)))
            rel_ns, distance, speed = lap.odom
            i, j = np.searchsorted(rel_ns, [start, stop])
            stamps = rel_ns[i:j] + offset_ns
            out.append(('/odom', ODOM_TYPE, stamps, cdr.encode_odometry(
                stamps, distance[i:j] + k * lap.lap_m, speed[i:j])))
            yield offset_ns + stop, out


def long_bag(cache: Path, laps: int, regenerate: bool = False,
             resimulate: bool = False) -> Path:
    """Return the cached bag of ``laps`` laps (5 min each), writing it first if needed."""
    bag = cache / f'loop_{laps * 5}min'
    if (bag / 'metadata.yaml').is_file() and not regenerate:
        return bag
    lap = _Lap(simulated_loop(cache, resimulate))
    print(f'writing {bag}: a train going round a {lap.lap_m / 1000:g} km loop {laps} times '
          f'({laps * lap.period_ns / NS / 60:g} min, {len(lap.imu)} sensors + /odom) ...',
          flush=True)
    partial = cache / f'{bag.name}.partial'          # the bag appears whole, or not at all
    for stale in (partial, bag):
        if stale.exists():
            shutil.rmtree(stale)
    t0 = time.perf_counter()
    with BagWriter(partial / bag.name, compression='zstd',
                   max_file_duration_s=MAX_FILE_DURATION_S) as writer:
        for end_ns, block in _blocks(lap, laps):
            for topic, msgtype, stamp_ns, rows in block:
                writer.add(topic, msgtype, stamp_ns, rows)
            writer.write_until(end_ns - 1)
    (partial / bag.name).rename(bag)
    partial.rmdir()
    size_mb = sum(p.stat().st_size for p in bag.glob('*.mcap')) / 1e6
    print(f'wrote {bag} in {time.perf_counter() - t0:.0f} s: '
          f"{len(list(bag.glob('*.mcap')))} files, {size_mb:.0f} MB", flush=True)
    return bag


def main():
    """Make (or find in the cache) the 5-minute and 60-minute recordings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cache', type=Path, default=DEFAULT_CACHE,
                        help=f'simulated lap and bags go here (default {DEFAULT_CACHE})')
    parser.add_argument('--laps', type=int, nargs='+', default=[1, 12],
                        help='recordings to make, in 5-minute laps (default: 1 12)')
    parser.add_argument('--regenerate', action='store_true', help='ignore the cache')
    args = parser.parse_args()
    for i, laps in enumerate(args.laps):
        print(long_bag(args.cache, laps, args.regenerate, resimulate=args.regenerate and i == 0))


if __name__ == '__main__':
    main()
