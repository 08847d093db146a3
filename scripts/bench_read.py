"""Benchmark: reading a long recording with BagStream, chunk by chunk: messages/s, peak RSS.

Usage: python scripts/bench_read.py [--bag BAG] [--minutes 10] [--out /tmp/h1/bench_read]
       [--max-file-s 150] [--regenerate] [--raw] [--no-crc]

Without ``--bag`` a recording of ``--minutes`` of 8 x 1 kHz Imu + 100 Hz odometry (synthetic
values, noise on ``linear_acceleration.z``) is written first with ``BagWriter`` (zstd chunks
of 4 MiB, one file per ``--max-file-s``), in a child process so that its memory is not
counted. Then the whole recording is read with ``BagStream.batches()`` (``--raw``:
``BagStream.messages()``, the raw bytes replay publishes) and the script prints messages/s
(wall), CPU time per message (both threads) and the peak resident memory of the process.
"""
import argparse
from pathlib import Path
import resource
import shutil
import subprocess
import sys
import time

import numpy as np

from train_rough_ros.io import cdr
from train_rough_ros.io.bag import BagWriter, IMU_TYPE, ODOM_TYPE, imu_topic
from train_rough_ros.io.mcap_stream import BagStream

SENSORS = [f'axlebox_{j}_{side}' for j in range(1, 5) for side in ('left', 'right')]
IMU_HZ, ODOM_HZ, SPEED_MPS = 1000, 100, 20.0
BLOCK_S = 10
T0_NS = 1_700_000_000_000_000_000


def generate(bag: Path, minutes: float, max_file_s: float) -> None:
    """Write the synthetic recording, ``BLOCK_S`` of data at a time."""
    rng = np.random.default_rng(0)
    if bag.exists():
        shutil.rmtree(bag)
    t0 = time.perf_counter()
    with BagWriter(bag, compression='zstd', max_file_duration_s=max_file_s) as writer:
        for start in range(0, int(minutes * 60), BLOCK_S):
            imu_ns = T0_NS + (start + np.arange(BLOCK_S * IMU_HZ) / IMU_HZ) * 1e9
            imu_ns = imu_ns.astype(np.int64)
            for name in SENSORS:
                accel = 9.81 + rng.normal(0.0, 0.5, len(imu_ns))
                writer.add(imu_topic(name), IMU_TYPE, imu_ns,
                           cdr.encode_imu(imu_ns, accel, name, 0.0025))
            odom_s = start + np.arange(BLOCK_S * ODOM_HZ) / ODOM_HZ
            odom_ns = (T0_NS + odom_s * 1e9).astype(np.int64)
            writer.add('/odom', ODOM_TYPE, odom_ns, cdr.encode_odometry(
                odom_ns, SPEED_MPS * odom_s, np.full(len(odom_ns), SPEED_MPS)))
            writer.write_until(T0_NS + (start + BLOCK_S) * 1_000_000_000 - 1)
    size_mb = sum(p.stat().st_size for p in bag.glob('*.mcap')) / 1e6
    print(f'wrote {bag}: {minutes:g} min, {len(list(bag.glob("*.mcap")))} files, '
          f'{size_mb:.0f} MB in {time.perf_counter() - t0:.1f} s', flush=True)


def read(bag: Path, raw: bool, verify_crc: bool = True) -> None:
    """Read the whole recording once and print the figures."""
    cpu0, t0 = time.process_time(), time.perf_counter()
    stream = BagStream(bag, verify_crc=verify_crc)
    n, batches = 0, 0
    if raw:
        for _ in stream.messages():
            n += 1
    else:
        for batch in stream.batches():
            batches += 1
            n += sum(len(b.stamp_ns) for b in batch.imu.values())
            n += len(batch.odom.stamp_ns) if batch.odom is not None else 0
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    duration_s = (stream.end_ns - stream.start_ns) * 1e-9
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'{bag}: {len(stream.files)} files, {stream.total_bytes / 1e6:.0f} MB, '
          f'{duration_s:.0f} s of data, {n} messages'
          + ('' if raw else f' in {batches} batches'))
    print(f'read {"raw messages" if raw else "decoded batches"}'
          f'{"" if verify_crc else " (CRCs not checked)"}: {wall:.2f} s wall = '
          f'{n / wall / 1e6:.2f} M messages/s ({duration_s / wall:.0f}x real time); '
          f'CPU {cpu * 1e6 / n:.3f} us/message (both threads); peak RSS {peak_mb:.0f} MB')
    for warning in stream.warnings:
        print('warning:', warning)


def main() -> None:
    """Generate the recording if needed (in a child process), then read it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag', type=Path, help='an existing recording to read')
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--out', type=Path, default=Path('/tmp/h1/bench_read'))
    parser.add_argument('--max-file-s', type=float, default=150.0)
    parser.add_argument('--regenerate', action='store_true')
    parser.add_argument('--raw', action='store_true', help='read raw messages (replay)')
    parser.add_argument('--no-crc', action='store_true', help='do not check chunk CRCs')
    parser.add_argument('--generate-only', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.generate_only:
        generate(args.out, args.minutes, args.max_file_s)
        return
    bag = args.bag
    if bag is None:
        bag = args.out
        if args.regenerate or not (bag / 'metadata.yaml').is_file():
            subprocess.run([sys.executable, __file__, '--generate-only', '--out', str(bag),
                            '--minutes', str(args.minutes), '--max-file-s',
                            str(args.max_file_s)], check=True)
    read(bag, args.raw, not args.no_crc)


if __name__ == '__main__':
    main()
