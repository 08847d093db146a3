"""The streaming front end: per-sensor samples in, complete sample instants out (no ROS).

One front end serves the node (samples from DDS, as they arrive) and offline processing
(samples from a file, chunk by chunk in log-time order), so both see the same instants:

- each sensor's samples are buffered as ``(stamp, value, arrival)``; NaN/inf readings are
  counted and dropped (the filter bridges the missing sample);
- :meth:`FrontEnd.take` groups the buffered samples into instants (stamps closer than
  ``stamp_tolerance_s`` form one), drops samples not newer than what was already handed out
  (late or out of order) and second copies of a stamp (duplicates), and hands out the instants
  every live sensor has delivered up to; a silent sensor is waited for ``hold_s`` of data time
  only, so the result depends on the data, not on how it was chunked or when it arrived;
- a backward jump of the stamps by more than ``time_jump_s`` (a looped bag, a clock reset) is
  reported so the caller can start again;
- odometry samples are handed out as they came, with the late ones counted downstream.

Times handed out are seconds since ``epoch_ns``: the first stamp seen, floored to a whole
second, so that the same data gives the same floats whichever topic came first.
"""
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from .preprocess import group_samples

NEVER_NS = -np.iinfo(np.int64).max


@dataclass
class FrontEndCounters:
    """What the front end saw, per sensor where it says so (for diagnostics and summaries)."""

    received: List[int] = field(default_factory=list)     # per sensor
    invalid: List[int] = field(default_factory=list)      # NaN / inf, per sensor
    late: List[int] = field(default_factory=list)         # not newer than handed out
    duplicates: List[int] = field(default_factory=list)   # a second sample of one instant
    odometry_received: int = 0
    time_jumps: int = 0                                   # backward jumps: restarts


@dataclass
class Instants:
    """Complete sample instants: times (s since the epoch), readings, arrival times."""

    t_s: np.ndarray            # (n,)
    accel_mps2: np.ndarray     # (n, n_sensors), NaN where a sensor has no sample
    arrival_s: np.ndarray      # (n, n_sensors), wall time of arrival, NaN if unknown
    odometry: np.ndarray       # (k, 3): t_s, distance_m, speed_mps, in arrival order
    time_jump: bool = False    # the stamps went back: everything before is to be dropped


class FrontEnd:
    """Buffers per-sensor samples and hands out complete instants (see module docstring)."""

    def __init__(self, n_sensors: int, stamp_tolerance_s: float, hold_s: float = 0.2,
                 time_jump_s: float = 1.0, counters: Optional[FrontEndCounters] = None):
        self.n_sensors = n_sensors
        self.tolerance_ns = int(round(stamp_tolerance_s * 1e9))
        self.hold_ns = int(round(hold_s * 1e9))
        self.time_jump_ns = int(round(time_jump_s * 1e9))
        # ``counters``: where to count (the live pipeline's health, which extends them).
        self.counters = counters or FrontEndCounters(
            received=[0] * n_sensors, invalid=[0] * n_sensors, late=[0] * n_sensors,
            duplicates=[0] * n_sensors)
        self.epoch_ns: Optional[int] = None
        self._stamps: List[List[np.ndarray]] = [[] for _ in range(n_sensors)]
        self._values: List[List[np.ndarray]] = [[] for _ in range(n_sensors)]
        self._arrivals: List[List[np.ndarray]] = [[] for _ in range(n_sensors)]
        self._odom: List[np.ndarray] = []
        self._restart_state()

    def _restart_state(self) -> None:
        self._handed_ns = NEVER_NS            # newest instant handed out
        self._watermark = np.full(self.n_sensors, NEVER_NS, dtype=np.int64)

    # ------------------------------------------------------------------ intake
    def add_imu(self, sensor: int, stamp_ns, accel_z_mps2, arrival_s=None) -> None:
        """Buffer samples of one sensor (stamps in ns); ``arrival_s``: wall time of each."""
        stamp_ns = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        value = np.atleast_1d(np.asarray(accel_z_mps2, dtype=float))
        finite = np.isfinite(value)
        self.counters.received[sensor] += len(value)
        self.counters.invalid[sensor] += int((~finite).sum())
        arrival = np.full(len(value), np.nan) if arrival_s is None else \
            np.atleast_1d(np.asarray(arrival_s, dtype=float))
        self._stamps[sensor].append(stamp_ns[finite])
        self._values[sensor].append(value[finite])
        self._arrivals[sensor].append(arrival[finite])

    def add_odometry(self, stamp_ns, distance_m, speed_mps) -> None:
        """Buffer odometry samples: stamps (ns), distance travelled (m), speed (m/s)."""
        stamp_ns = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        self.counters.odometry_received += len(stamp_ns)
        self._odom.append(np.column_stack([stamp_ns.astype(float),
                                           np.atleast_1d(distance_m),
                                           np.atleast_1d(speed_mps)]))
        self._set_epoch(int(stamp_ns.min()) if len(stamp_ns) else None)

    def _set_epoch(self, stamp_ns: Optional[int]) -> None:
        if self.epoch_ns is None and stamp_ns is not None:
            self.epoch_ns = stamp_ns // 1_000_000_000 * 1_000_000_000

    # ------------------------------------------------------------------ output
    def take(self, flush: bool = False) -> Instants:
        """Hand out the instants complete now (all of them with ``flush``)."""
        stamps, values, arrivals = self._drain()
        odometry = self._drain_odometry()
        present = [s for s in stamps if len(s)]
        jump = False
        if present:
            self._set_epoch(min(int(s.min()) for s in present))
            newest = max(int(s.max()) for s in present)
            if self._handed_ns != NEVER_NS and newest < self._handed_ns - self.time_jump_ns:
                jump = True
                self.counters.time_jumps += 1
                self._restart_state()
            for i, s in enumerate(stamps):
                if len(s):
                    self._watermark[i] = max(self._watermark[i], int(s.max()))
        instants, table, arrived = self._group(stamps, values, arrivals)
        if len(instants) and not flush:
            cut = self._complete_count(instants)
            self._requeue(instants[cut:], table[cut:], arrived[cut:])
            instants, table, arrived = instants[:cut], table[:cut], arrived[:cut]
        if len(instants):
            self._handed_ns = int(instants[-1])
        t_s = (instants - (self.epoch_ns or 0)) * 1e-9
        return Instants(t_s, table, arrived, odometry, jump)

    def _drain(self):
        out = []
        for buffers in (self._stamps, self._values, self._arrivals):
            out.append([np.concatenate(b) if b else np.zeros(0) for b in buffers])
            for b in buffers:
                b.clear()
        out[0] = [s.astype(np.int64) for s in out[0]]
        return out

    def _drain_odometry(self) -> np.ndarray:
        if not self._odom:
            return np.zeros((0, 3))
        odom = np.vstack(self._odom)
        self._odom.clear()
        odom[:, 0] = (odom[:, 0] - (self.epoch_ns or 0)) * 1e-9
        return odom

    def _complete_count(self, instants: np.ndarray) -> int:
        """How many leading instants every live sensor has delivered (or waited out)."""
        newest = int(self._watermark.max())
        alive = self._watermark >= newest - self.hold_ns
        complete_to = int(self._watermark[alive].min())
        ready = (instants <= complete_to) | (instants <= newest - self.hold_ns)
        not_ready = np.flatnonzero(~ready)
        return int(not_ready[0]) if len(not_ready) else len(instants)

    def _group(self, stamps, values, arrivals) -> Tuple[np.ndarray, ...]:
        """Instants of the buffered samples; late samples and duplicates counted, dropped."""
        kept = ([], [], [])
        for i, (s, v, a) in enumerate(zip(stamps, values, arrivals)):
            late = s <= self._handed_ns
            self.counters.late[i] += int(late.sum())
            order = np.argsort(s[~late], kind='stable')
            s, v, a = s[~late][order], v[~late][order], a[~late][order]
            unique = np.concatenate([[True], np.diff(s) > 0]) if len(s) else np.zeros(0, bool)
            self.counters.duplicates[i] += int((~unique).sum())
            for column, series in zip(kept, (s, v, a)):
                column.append(series[unique])
        stamps = kept[0]
        if len(stamps) > 1 and len(stamps[0]) and all(
                np.array_equal(stamps[0], s) for s in stamps[1:]):
            # Every sensor sampled at the same stamps (the usual case): the instants are
            # those stamps, as group_samples would find them, at a fraction of its cost.
            return stamps[0], np.column_stack(kept[1]), np.column_stack(kept[2])
        return group_samples(stamps, kept[1], self.tolerance_ns, kept[2])

    def _requeue(self, instants: np.ndarray, table: np.ndarray, arrived: np.ndarray) -> None:
        """Put back instants not yet complete, ahead of anything newer."""
        for i in range(table.shape[1]):
            present = np.isfinite(table[:, i])
            self._stamps[i].insert(0, instants[present])
            self._values[i].insert(0, table[present, i])
            self._arrivals[i].insert(0, arrived[present, i])
