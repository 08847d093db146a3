"""``train-rough import``: measurement-campaign files -> one rosbag2 MCAP bag.

The files (:mod:`.campaign_files`) are read in the order given, a block of rows at a time,
and become one run in the documented topics (docs/interfaces.md, "Recordings"): each mapped
sensor column a ``sensor_msgs/msg/Imu`` topic ``/<sensor>/imu/data_raw`` (one message per
row, specific force in m/s^2 with gravity, REP 145), and ``/odom`` every ``k``-th row of the
run, ``k = round(rate / odometry_rate_hz)``, with that row's distance and speed (never
interpolated). What the mapping (:mod:`.campaign_mapping`) says about the sensors goes into
``metadata.yaml`` (:mod:`~train_rough_ros.io.sensor_description`).

Rules (docs/interfaces.md, "Import mapping file"):

- Stamps: ``start_time_unix_s`` + the time column, which must increase from row to row and
  from each file to the next (one time base for all files); a gap in it stays a gap, no sample
  is invented. Without a time column, row ``i`` of the run is at ``i / sampling_rate_hz``: the
  files follow each other without a gap.
- A NaN (or empty) sensor cell drops that sensor's sample and is counted; a NaN distance or
  speed on a row that carries ``/odom`` drops that odometry message and is counted.
- Distance without speed: speed at each odometry row is the central difference of the
  distance over the neighbouring odometry rows (one-sided at the ends and beside a gap).
  Speed without distance: distance is the trapezoidal integral of the speed over every row
  (gaps bridged with the speeds on either side), starting at 0.
- Distance across files is taken as written (it must not go back by more than 1 m at a
  file's start); with ``distance_restarts: true`` each file's distance is shifted to go on
  from the previous file's last value, bridging the gap at the last speed.
"""
from dataclasses import dataclass
import math
from pathlib import Path
import shutil
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..errors import UserError
from ..io import cdr
from ..io.bag import IMU_TYPE, ODOM_TYPE, BagWriter, imu_topic
from ..io.sensor_description import SensorDescription
from ..io.yamlio import dump_yaml
from ..model.vehicle import Vehicle
from .campaign_files import Block, open_campaign_file
from .campaign_mapping import load_mapping, Mapping, STANDARD_GRAVITY_MPS2

SLICE_ROWS = 10_000          # rows encoded at a time: ~30 MB of Imu messages with 8 sensors
GAP_FACTOR = 1.5             # a step longer than this many sampling periods is a gap
MAX_DISTANCE_BACK_M = 1.0    # a file starting further back than this: its distance restarts


@dataclass
class _Where:
    """The file and first row of the rows at hand (for messages)."""

    path: Path
    first_row: int

    def row(self, index: int) -> str:
        return f'{self.path}: row {self.first_row + index}'


def _text(value) -> str:
    """Write a cell's number as the file has it: integers whole, doubles in full."""
    return str(int(value)) if isinstance(value, (int, np.integer)) else repr(float(value))


class _Clock:
    """Row stamps (ns since the epoch): from the time column or the sampling rate."""

    def __init__(self, mapping: Mapping):
        self.mapping = mapping
        self.t0_ns = int(round(mapping.start_time_unix_s * 1e9))
        self.rows = 0                      # rows of the run so far
        self.period_ns = None if mapping.sampling_rate_hz is None else \
            1e9 / mapping.sampling_rate_hz
        self.last_ns: Optional[int] = None
        self.first_ns: Optional[int] = None
        self.last_value = None
        self.last_where: Optional[Path] = None
        self.gaps_s: List[float] = []

    def stamps(self, values: Optional[np.ndarray], n: int, where: _Where) -> np.ndarray:
        """Stamps of the next ``n`` rows (``values``: their time column)."""
        if values is None:
            # Rounded to whole ns before the epoch offset is added (a double holds ~0.2 us).
            stamp = self.t0_ns + np.round((self.rows + np.arange(n)) * self.period_ns).astype(
                np.int64)
        else:
            stamp = self._from_column(values, where)
        if self.period_ns is None:
            if n < 2:
                raise UserError(f'{where.path}: too few rows ({n}) to find the sampling rate')
            self.period_ns = float(np.median(np.diff(stamp)))
        step = np.diff(stamp) if self.last_ns is None else np.diff(stamp, prepend=self.last_ns)
        long = step > GAP_FACTOR * self.period_ns
        self.gaps_s.extend(((step[long] - self.period_ns) * 1e-9).tolist())
        if self.first_ns is None:
            self.first_ns = int(stamp[0])
        self.rows += n
        self.last_ns = int(stamp[-1])
        return stamp

    def _from_column(self, values: np.ndarray, where: _Where) -> np.ndarray:
        column, unit = self.mapping.time.column, self.mapping.time.unit
        factor = self.mapping.time.factor
        if values.dtype.kind == 'i':
            stamp = self.t0_ns + values * int(factor)
        else:
            bad = np.flatnonzero(~np.isfinite(values))
            if len(bad):
                raise UserError(f'{where.row(bad[0])}, column {column!r}: no time (empty or '
                                f'not finite: {_text(values[bad[0]])})')
            stamp = self.t0_ns + np.round(values * factor).astype(np.int64)
        before = stamp[0] - 1 if self.last_ns is None else self.last_ns
        back = np.flatnonzero(np.diff(stamp, prepend=before) <= 0)
        if len(back):
            i = int(back[0])
            previous = values[i - 1] if i else self.last_value
            where_prev = "the previous row's" if i or where.first_row > 1 else \
                f'the last of {self.last_where}:'
            raise UserError(f'{where.row(i)}, column {column!r}: time {_text(values[i])} {unit} '
                            f'is not after {where_prev} {_text(previous)} {unit} (times must '
                            'increase, also from one file to the next)')
        self.last_value, self.last_where = values[-1], where.path
        return stamp


class _SpeedFromDistance:
    """Speed at the odometry rows from their distance: central differences, one row late.

    A row beside a gap (its neighbour further than ``GAP_FACTOR`` odometry periods away)
    takes the one-sided difference to its other neighbour; a row alone between two gaps
    has no speed (dropped and counted).
    """

    def __init__(self):
        self.t = np.empty(0, np.int64)     # the last emitted row (reference) + the pending one
        self.d = np.empty(0)
        self.emitted_ref = False           # t[0] is an emitted row, kept as a neighbour

    def push(self, t_ns: np.ndarray, d_m: np.ndarray, period_ns: float, final: bool = False):
        """Add rows; returns (t, d, v) of the rows whose speed is now known."""
        t, d = np.concatenate([self.t, t_ns]), np.concatenate([self.d, d_m])
        first = 1 if self.emitted_ref else 0
        last = len(t) if final else len(t) - 1
        if last <= first:
            self.t, self.d = t, d
            return t[:0], d[:0], d[:0]
        joined = np.diff(t) <= GAP_FACTOR * period_ns        # joined[i]: rows i and i+1
        i = np.arange(first, last)
        left = (i > 0) & np.concatenate([[False], joined])[i]
        right = (i + 1 < len(t)) & np.concatenate([joined, [False]])[i]
        lo, hi = np.where(left, i - 1, i), np.where(right, i + 1, i)
        dt = (t[hi] - t[lo]) * 1e-9
        with np.errstate(invalid='ignore', divide='ignore'):
            v = np.where(hi > lo, (d[hi] - d[lo]) / np.where(dt > 0, dt, 1.0), np.nan)
        self.t, self.d, self.emitted_ref = t[last - 1:], d[last - 1:], True
        return t[first:last], d[first:last], v

    def held_ns(self) -> Optional[int]:
        """Stamp of the first row held back (its speed waits for the next row), if any."""
        held = self.t[1:] if self.emitted_ref else self.t
        return int(held[0]) if len(held) else None


class _Odometry:
    """Distance and speed at every row; the ``/odom`` messages of every ``k``-th row."""

    def __init__(self, mapping: Mapping):
        self.mapping = mapping
        self.k: Optional[int] = None
        self.offset_m = 0.0
        self.last_ns: Optional[int] = None      # the run's last row: stamp, distance, speed
        self.last_m = 0.0
        self.last_mps = math.nan
        self.derive = None if mapping.speed else _SpeedFromDistance()
        self.skipped = 0
        self.count = 0

    def slice(self, stamp: np.ndarray, block: Block, file_start: bool, where: _Where,
              first_row_of_run: int, period_ns: float):
        """Return the odometry messages (t_ns, distance_m, speed_mps) of these rows."""
        m = self.mapping
        speed = None if m.speed is None else block.columns[m.speed.column] * m.speed.factor
        if m.distance is None:
            distance = self._integrated(stamp, speed)
        else:
            distance = block.columns[m.distance.column] * m.distance.factor
            if file_start and self.last_ns is not None:
                self._seam(stamp, distance, speed, where)
            distance = distance + self.offset_m
        finite = np.flatnonzero(np.isfinite(distance))
        self.last_m = float(distance[finite[-1]]) if len(finite) else self.last_m
        if speed is not None:
            finite = np.flatnonzero(np.isfinite(speed))
            self.last_mps = float(speed[finite[-1]]) if len(finite) else self.last_mps
        self.last_ns = int(stamp[-1])
        if self.k is None:
            self.k = max(1, int(round(1e9 / period_ns / m.odometry_rate_hz)))
        keep = (first_row_of_run + np.arange(len(stamp))) % self.k == 0
        return self._emit(stamp[keep], distance[keep], None if speed is None else speed[keep],
                          period_ns)

    def finish(self, period_ns: float):
        """Return the messages still held back (the last row, its speed differentiated)."""
        if self.derive is None or self.k is None:
            return None
        return self._emit(np.empty(0, np.int64), np.empty(0), None, period_ns, final=True)

    def _emit(self, t, d, v, period_ns: float, final: bool = False):
        if self.derive is not None:
            good = np.isfinite(d)
            self.skipped += int((~good).sum())
            t, d, v = self.derive.push(t[good], d[good], self.k * period_ns, final)
            finite = np.flatnonzero(np.isfinite(v))
            self.last_mps = float(v[finite[-1]]) if len(finite) else self.last_mps
        good = np.isfinite(d) & np.isfinite(v)
        self.skipped += int((~good).sum())
        self.count += int(good.sum())
        return t[good], d[good], v[good]

    def _seam(self, stamp, distance, speed, where: _Where) -> None:
        """Go on from the last distance at a new file's start, or check that it does."""
        valid = np.flatnonzero(np.isfinite(distance))
        if not len(valid):
            return
        first = float(distance[valid[0]])
        if self.mapping.distance_restarts:
            speeds = [self.last_mps, math.nan if speed is None else float(speed[valid[0]])]
            v = float(np.nanmean(speeds)) if np.isfinite(speeds).any() else 0.0
            bridge_m = v * (int(stamp[valid[0]]) - self.last_ns) * 1e-9
            self.offset_m = self.last_m + bridge_m - first
        elif first + self.offset_m < self.last_m - MAX_DISTANCE_BACK_M:
            raise UserError(f'{where.row(int(valid[0]))}, column '
                            f'{self.mapping.distance.column!r}: distance {first:g} m is back '
                            f"from the previous file's last {self.last_m:g} m; if each file "
                            'starts again, set distance_restarts: true')

    def _integrated(self, stamp: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Trapezoidal integral of the speed over the rows (a NaN cell: the last finite one)."""
        idx = np.where(np.isfinite(speed), np.arange(len(speed)), -1)
        np.maximum.accumulate(idx, out=idx)
        filled = np.where(idx >= 0, speed[np.maximum(idx, 0)], self.last_mps)
        filled = np.where(np.isfinite(filled), filled, 0.0)
        if self.last_ns is None:
            t_prev, v_prev, d_prev = stamp[0], filled[0], 0.0
        else:
            t_prev, d_prev = self.last_ns, self.last_m
            v_prev = self.last_mps if math.isfinite(self.last_mps) else filled[0]
        dt_s = np.diff(stamp, prepend=t_prev) * 1e-9
        return d_prev + np.cumsum(0.5 * (filled + np.concatenate([[v_prev], filled[:-1]]))
                                  * dt_s)


class _Run:
    """One import: files in, messages out to the bag writer, counts kept."""

    def __init__(self, mapping: Mapping, writer: BagWriter, progress, sizes: Dict[Path, int]):
        self.mapping, self.writer, self.progress = mapping, writer, progress
        self.sizes, self.done_bytes = sizes, 0
        self.total_bytes = max(sum(sizes.values()), 1)
        self.clock = _Clock(mapping)
        self.odometry = _Odometry(mapping)
        self.gravity_mps2 = 0.0 if mapping.gravity_included else STANDARD_GRAVITY_MPS2
        noise = mapping.sensor.noise_std_mps2
        self.variance = 0.0 if noise is None else noise ** 2
        self.warnings: List[str] = []              # the readers' (a cut last row)
        self.samples = {s.name: 0 for s in mapping.sensors}
        self.skipped = {s.name: 0 for s in mapping.sensors}
        for s in mapping.sensors:                  # topics in the mapping's order, odom last
            writer.add(imu_topic(s.name), IMU_TYPE, np.empty(0, np.int64), [])
        writer.add('/odom', ODOM_TYPE, np.empty(0, np.int64), [])

    def read(self, path: Path) -> None:
        """Import one file, block by block."""
        m = self.mapping
        source = open_campaign_file(path, m.read, m.format)
        names = list(m.columns())
        integer = [m.time.column] if m.time is not None and m.time.unit == 'ns' else []
        file_start = True
        try:
            for block in source.blocks(names, integer=integer):
                for a in range(0, len(block), SLICE_ROWS):      # an empty block: none
                    part = Block(block.first_row + a, {n: v[a:a + SLICE_ROWS]
                                                       for n, v in block.columns.items()},
                                 block.fraction)
                    self._slice(part, _Where(path, part.first_row), file_start)
                    file_start = False
                if self.progress:
                    self.progress((self.done_bytes + block.fraction * self.sizes[path])
                                  / self.total_bytes)
        finally:
            source.close()
        self.warnings += source.warnings
        self.done_bytes += self.sizes[path]

    def _slice(self, part: Block, where: _Where, file_start: bool) -> None:
        m, n = self.mapping, len(part)
        stamp = self.clock.stamps(None if m.time is None else part.columns[m.time.column], n,
                                  where)
        for s in m.sensors:
            accel = part.columns[s.column] * s.factor + self.gravity_mps2
            ok = np.isfinite(accel)
            t, a = (stamp, accel) if ok.all() else (stamp[ok], accel[ok])
            self.samples[s.name] += len(t)
            self.skipped[s.name] += n - len(t)
            self.writer.add(imu_topic(s.name), IMU_TYPE, t,
                            cdr.encode_imu(t, a, s.name, self.variance))
        self._odometry(self.odometry.slice(stamp, part, file_start, where, self.clock.rows - n,
                                           self.clock.period_ns))
        held = None if self.odometry.derive is None else self.odometry.derive.held_ns()
        # An odometry row held back must still go out in log-time order.
        self.writer.write_until(int(stamp[-1]) if held is None else
                                min(int(stamp[-1]), held - 1))

    def _odometry(self, messages) -> None:
        if messages is not None and len(messages[0]):
            t, d, v = messages
            self.writer.add('/odom', ODOM_TYPE, t, cdr.encode_odometry(t, d, v))

    def finish(self, paths: Sequence[Path]) -> None:
        """Write what is held back."""
        if self.clock.last_ns is None:
            raise UserError(f"{', '.join(map(str, paths))}: no data rows")
        self._odometry(self.odometry.finish(self.clock.period_ns))

    def summary(self) -> dict:
        """Return what was imported (``BAG/import/summary.yaml``, the console lines)."""
        m, clock, odo = self.mapping, self.clock, self.odometry
        gaps = clock.gaps_s
        return {
            'rows': clock.rows,
            'sampling_rate_hz': round(1e9 / clock.period_ns, 6),
            'start_unix_s': clock.first_ns * 1e-9,
            'duration_s': round((clock.last_ns - clock.first_ns) * 1e-9, 9),
            'distance_m': round(odo.last_m, 6),
            'gaps': {'count': len(gaps), 'total_s': round(float(sum(gaps)), 6),
                     'longest_s': round(float(max(gaps, default=0.0)), 6)},
            'sensors': {s.name: {'column': s.column, 'samples': self.samples[s.name],
                                 'skipped_nan': self.skipped[s.name]} for s in m.sensors},
            'odometry': {'messages': odo.count, 'every_rows': odo.k,
                         'rate_hz': round(1e9 / clock.period_ns / odo.k, 6),
                         'skipped_nan': odo.skipped,
                         'distance': 'column' if m.distance else 'integrated from the speed',
                         'speed': 'column' if m.speed else 'differentiated from the distance'},
        }


def sensor_description(mapping: Mapping) -> SensorDescription:
    """Return what the mapping says of the sensors, as the bag's ``custom_data`` has it."""
    noise = mapping.sensor.noise_std_mps2
    return SensorDescription(delay_s=mapping.sensor.delay_s,
                             anti_alias_cutoff_hz=mapping.sensor.cutoff_hz,
                             noise_variance_mps2_sq=None if noise is None else noise ** 2,
                             anti_alias=mapping.sensor.anti_alias, source=mapping.source)


def _check_out(out: Path) -> None:
    if (out / 'metadata.yaml').exists():
        raise UserError(f'{out}: a bag is already there; remove it or choose another --out')
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f'{out}: exists and is not an empty folder; choose another --out')


def import_campaign(files: Sequence, mapping_path, vehicle: Vehicle, out_dir,
                    progress: Optional[Callable[[float], None]] = None) -> dict:
    """Import ``files`` (one run, in this order) with the mapping into the new bag ``out_dir``.

    Written to ``OUT.partial`` and moved in place at the end; a bag already at ``out_dir`` is
    refused. Returns the summary (also ``OUT/import/summary.yaml``, beside a copy of the
    mapping; rosbag readers ignore the folder).
    """
    mapping = load_mapping(mapping_path, vehicle)
    paths = [Path(f) for f in files]
    if not paths:
        raise UserError('no files to import')
    for path in paths:              # every file's columns checked before anything is written
        source = open_campaign_file(path, mapping.read, mapping.format)
        try:
            source.require(mapping.columns())
        finally:
            source.close()
    out = Path(out_dir)
    _check_out(out)
    tmp = out.with_name(out.name + '.partial')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        bag = tmp / out.name
        description = sensor_description(mapping)
        with BagWriter(bag, custom_data=description.to_custom_data()) as writer:
            run = _Run(mapping, writer, progress, {p: p.stat().st_size for p in paths})
            for path in paths:
                run.read(path)
            run.finish(paths)
        summary = {'bag': str(out), 'mapping': mapping.source,
                   'files': [str(p) for p in paths], **run.summary(),
                   'sensor_description': {k: v for k, v in vars(description).items()},
                   'warnings': list(mapping.warnings) + run.warnings}
        (bag / 'import').mkdir()
        shutil.copyfile(mapping.source, bag / 'import' / 'mapping.yaml')
        dump_yaml(summary, bag / 'import' / 'summary.yaml')
        if out.exists():
            out.rmdir()             # the empty folder _check_out let through
        bag.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if progress:
        progress(1.0)
    return summary


def format_import_summary(summary: dict) -> List[str]:
    """Return the console lines of an import: what was written, gaps, sensors, NaN cells."""
    odo, gaps = summary['odometry'], summary['gaps']
    sensors = summary['sensors']
    samples = sorted({s['samples'] for s in sensors.values()})
    lines = [f"imported {len(summary['files'])} file(s) into {summary['bag']}: "
             f"{summary['rows']} rows at {summary['sampling_rate_hz']:g} Hz, "
             f"{summary['duration_s']:.1f} s, {summary['distance_m']:.0f} m; {len(sensors)} "
             f"sensors x {'/'.join(map(str, samples))} samples, {odo['messages']} odometry "
             f"messages at {odo['rate_hz']:g} Hz (every {odo['every_rows']} rows; distance: "
             f"{odo['distance']}, speed: {odo['speed']})",
             'gaps: none' if not gaps['count'] else
             f"gaps: {gaps['count']} ({gaps['total_s']:.3f} s in all, longest "
             f"{gaps['longest_s']:.3f} s), kept as gaps"]
    lines.append('sensor description: ' + describe_sensor(summary['sensor_description']))
    skipped = {name: s['skipped_nan'] for name, s in sensors.items() if s['skipped_nan']}
    if skipped or odo['skipped_nan']:
        lines.append('skipped NaN cells: ' + ', '.join(
            [f'{name} {n}' for name, n in skipped.items()]
            + ([f"odometry {odo['skipped_nan']}"] if odo['skipped_nan'] else [])))
    lines += [f'warning: {w}' for w in summary['warnings']]
    return lines


def describe_sensor(description: dict) -> str:
    """Describe the sensors in words; what is missing is said to be assumed by process."""
    delay, variance = description.get('delay_s'), description.get('noise_variance_mps2_sq')
    parts = [f'anti-alias delay {delay * 1e3:.3f} ms' if delay is not None else
             'anti-alias delay not given (process assumes it unless sensor_delay_s is set)',
             f'noise {math.sqrt(variance):.4g} m/s^2 (also the Imu covariance)'
             if variance is not None else
             'noise not given (Imu covariance 0: process assumes it unless r_mps2_sq is set)']
    cutoff = description.get('anti_alias_cutoff_hz')
    parts.append(f'cut-off {cutoff:g} Hz' if cutoff is not None else
                 'cut-off not given (process assumes 0.4 x the rate unless anti_alias_cutoff_hz '
                 'is set)')
    if description.get('anti_alias'):
        parts.append(f"filter {description['anti_alias']}")
    return ', '.join(parts) + f" (from {description.get('source')})"
