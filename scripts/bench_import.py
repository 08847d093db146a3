"""Benchmark: ``train-rough import`` of a long CSV campaign: wall time, MB/s, peak memory.

Usage: python scripts/bench_import.py [--files 6] [--minutes 10] [--rate-hz 1000]
       [--gap-s 0] [--out /tmp/bench_import] [--keep]

Writes ``--files`` CSV files of ``--minutes`` each (synthetic numbers, made block by block in
this process: a time column in s, distance in m, speed in km/h and one column per sensor of the
default coach in g without gravity, six decimals as a logger writes them), one run in
sequence (``--gap-s`` between files), with their mapping; then runs ``train-rough import`` on
them as a child process and prints its wall time, the CSV bytes read per second and its peak
resident memory (``getrusage(RUSAGE_CHILDREN).ru_maxrss``: the child's, not this script's).
The bar: peak RSS <= 1 GB for a 60-minute set (6 x 10 min at 1 kHz, 8 sensors).
"""
import argparse
from pathlib import Path
import resource
import shutil
import subprocess
import sys
import time

import numpy as np
import yaml

from bench_common import code_state, command_line, machine
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.paths import default_vehicle_path

BLOCK_S = 60
SPEED_MPS = 20.0
BAR_BYTES = 1e9


def _columns(vehicle):
    return ['time_s', 'distance_m', 'speed_kmh'] + [f'{s.name}_g' for s in vehicle.sensors]


def write_files(folder: Path, files: int, minutes: float, rate_hz: float, gap_s: float,
                vehicle) -> list:
    """Write the CSV set, ``BLOCK_S`` of rows at a time (pyarrow's CSV writer)."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    rng = np.random.default_rng(0)
    names = _columns(vehicle)
    paths, row0, t_start = [], 0, 0.0
    for k in range(files):
        path = folder / f'run_{k:03d}.csv'
        rows = int(minutes * 60 * rate_hz)
        with pcsv.CSVWriter(str(path), pa.schema([(n, pa.float64()) for n in names])) as out:
            for a in range(0, rows, int(BLOCK_S * rate_hz)):
                n = min(int(BLOCK_S * rate_hz), rows - a)
                t = t_start + (a + np.arange(n)) / rate_hz
                speed = SPEED_MPS + 2.0 * np.sin(2 * np.pi * t / 300.0)
                distance = SPEED_MPS * t - 2.0 * 300.0 / (2 * np.pi) * (
                    np.cos(2 * np.pi * t / 300.0) - 1.0)
                values = [np.round(t, 6), np.round(distance, 4), np.round(speed * 3.6, 4)] + [
                    np.round(rng.normal(0.0, 0.3, n), 6) for _ in vehicle.sensors]
                out.write_table(pa.table(dict(zip(names, values))))
        paths.append(path)
        row0 += rows
        t_start += rows / rate_hz + gap_s
    return paths


def write_mapping(path: Path, vehicle) -> None:
    """Write the import mapping of the set (the sensors by wheelset and side)."""
    mapping = {'time': {'column': 'time_s', 'unit': 's'}, 'start_time_unix_s': 1.7e9,
               'distance': {'column': 'distance_m', 'unit': 'm'},
               'speed': {'column': 'speed_kmh', 'unit': 'km/h'}, 'gravity_included': False,
               'sensor': {'delay_s': 0.00104, 'cutoff_hz': 400.0, 'noise_std_mps2': 0.05},
               'sensors': [{'column': f'{s.name}_g', 'wheelset': s.wheelset, 'side': s.side,
                            'unit': 'g'} for s in vehicle.sensors]}
    path.write_text(yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None))


def _train_rough() -> list:
    script = Path(sys.executable).parent / 'train-rough'
    return [str(script)] if script.exists() else [sys.executable, '-m',
                                                  'train_rough_ros.app.cli']


def main(argv=None) -> int:
    """Write the set, import it in a child process, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--files', type=int, default=6)
    parser.add_argument('--minutes', type=float, default=10.0, help='per file')
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    parser.add_argument('--gap-s', type=float, default=0.0, help='between files')
    parser.add_argument('--out', default='/tmp/bench_import')
    parser.add_argument('--keep', action='store_true', help='keep the files and the bag')
    args = parser.parse_args(argv)
    folder = Path(args.out)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    vehicle = load_vehicle(default_vehicle_path())
    t0 = time.perf_counter()
    paths = write_files(folder, args.files, args.minutes, args.rate_hz, args.gap_s, vehicle)
    write_mapping(folder / 'mapping.yaml', vehicle)
    csv_bytes = sum(p.stat().st_size for p in paths)
    print(f'wrote {len(paths)} CSV files, {csv_bytes / 1e6:.0f} MB, '
          f'{args.files * args.minutes:g} min at {args.rate_hz:g} Hz x {len(vehicle.sensors)} '
          f'sensors in {time.perf_counter() - t0:.1f} s', flush=True)
    command = _train_rough() + ['import', *map(str, paths), '--mapping',
                                str(folder / 'mapping.yaml'), '--out', str(folder / 'bag'),
                                '--quiet']
    t0 = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    if done.returncode:
        print(done.stderr, file=sys.stderr)
        return done.returncode
    peak_bytes = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    bag_bytes = sum(p.stat().st_size for p in (folder / 'bag').glob('*.mcap'))
    print(done.stdout.strip())
    print(f'\n{command_line("bench_import.py", argv)} on {machine()}, code {code_state()}:\n'
          f'import of {csv_bytes / 1e6:.0f} MB of CSV ({args.files * args.minutes:g} min) in '
          f'{wall_s:.1f} s: {csv_bytes / 1e6 / wall_s:.1f} MB/s, '
          f'{args.files * args.minutes * 60 / wall_s:.0f}x real time; bag {bag_bytes / 1e6:.0f} '
          f'MB; peak RSS of the import {peak_bytes / 1e6:.0f} MB '
          f"({'within' if peak_bytes <= BAR_BYTES else 'ABOVE'} the 1 GB bar)")
    if not args.keep:
        shutil.rmtree(folder)
    return 0 if peak_bytes <= BAR_BYTES else 1


if __name__ == '__main__':
    sys.exit(main())
