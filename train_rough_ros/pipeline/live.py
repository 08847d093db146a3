"""The live side of the estimator, without ROS: message buffering, grouping, faults, health.

:class:`LiveEstimator` is what the node talks to. Its intake only appends
``(stamp, value, arrival)`` to per-sensor buffers; :meth:`LiveEstimator.process` (the node's
timer) groups the buffered samples into instants, drops late and duplicated ones, handles time
jumps, and feeds complete batches to the shared :class:`~train_rough_ros.estimation.estimator.
RoughnessEstimator` and the defect detectors. Offline processing uses the same estimator, so
live and offline give the same numbers (after the start-up transient).

Faults handled and counted (see :class:`Health`): NaN/inf readings, samples older than what
was processed (late or out of order), duplicates, a sensor missing from an instant (the DKF
updates with the others), a gap in all sensors (the filter restarts), a backward time jump
(a looped bag: everything restarts), odometry silence (samples wait, then are dropped after
``odom_timeout_s``), a stopped train (nothing binned).
"""
from dataclasses import dataclass, field
import time
from typing import Callable, Dict, List, Optional

import numpy as np

from ..analysis.defects import Defect, DefectDetector, DetectorParams
from ..estimation.estimator import Bins, RoughnessEstimator
from ..evaluation.accuracy import evaluation_bands
from ..estimation.params import EstimatorParams
from ..analysis.plausibility import LevelMonitor
from ..estimation.preprocess import group_samples
from ..model.vehicle import Vehicle


@dataclass
class Health:
    """Counters and gauges for ``/diagnostics``."""

    received: List[int] = field(default_factory=list)     # per sensor
    invalid: List[int] = field(default_factory=list)      # NaN / inf, per sensor
    late: List[int] = field(default_factory=list)         # older than processed, per sensor
    duplicates: List[int] = field(default_factory=list)
    odometry_received: int = 0
    odometry_late: int = 0
    dropped_no_odometry: int = 0
    resets_time_jump: int = 0
    bins_published: int = 0
    defects: int = 0
    latencies_s: List[float] = field(default_factory=list)
    last_sample_s: Optional[float] = None
    last_odometry_s: Optional[float] = None


class LiveEstimator:
    """Streaming front end: per-sensor buffers in, bins and defects out (see module doc)."""

    def __init__(self, vehicle: Vehicle, params: EstimatorParams, fs_hz: float,
                 r_mps2_sq: Optional[float] = None, max_speed_mps: float = 40.0,
                 detector: Optional[DetectorParams] = None, hold_s: float = 0.2,
                 odom_timeout_s: float = 1.0, clock: Callable[[], float] = time.monotonic):
        self.vehicle, self.params, self.fs_hz = vehicle, params, fs_hz
        self.r_mps2_sq, self.max_speed_mps = r_mps2_sq, max_speed_mps
        self.detector_params = detector or DetectorParams()
        self.hold_s, self.odom_timeout_s, self.clock = hold_s, odom_timeout_s, clock
        n = len(vehicle.sensors)
        self.health = Health(received=[0] * n, invalid=[0] * n, late=[0] * n,
                             duplicates=[0] * n)
        self._stamps: List[List[int]] = [[] for _ in range(n)]
        self._values: List[List[float]] = [[] for _ in range(n)]
        self._arrivals: List[List[float]] = [[] for _ in range(n)]
        self._odom: List[tuple] = []
        self._t0_ns: Optional[int] = None
        self._processed_ns = -np.iinfo(np.int64).max
        self._watermark = np.full(n, -np.iinfo(np.int64).max, dtype=np.int64)
        self._start()

    def _start(self) -> None:
        self.estimator = RoughnessEstimator(self.vehicle, self.params, self.fs_hz,
                                            r_mps2_sq=self.r_mps2_sq,
                                            max_speed_mps=self.max_speed_mps)
        self.detectors = {rail: DefectDetector(rail, self.params.bin_m, self.estimator.taps,
                                               self.detector_params)
                          for rail in self.estimator.rails}
        bands = evaluation_bands(self.estimator.shortest_m)
        self.levels = {rail: LevelMonitor(bands, self.params.bin_m)
                       for rail in self.estimator.rails}

    def implausible_rails(self) -> List[str]:
        """Rails whose recent 100 m sections lie implausibly far above ISO 3095."""
        return [rail for rail, monitor in sorted(self.levels.items()) if monitor.implausible]

    # ------------------------------------------------------------- callbacks
    def add_imu(self, sensor: int, stamp_ns: int, accel_z_mps2: float) -> None:
        """Buffer one sample (its arrival time: now)."""
        self.add_imu_batch(sensor, np.array([stamp_ns], np.int64), np.array([accel_z_mps2]))

    def add_imu_batch(self, sensor: int, stamp_ns: np.ndarray, accel_z_mps2: np.ndarray,
                      arrival_s: Optional[np.ndarray] = None) -> None:
        """Buffer samples of one sensor; ``arrival_s``: when each reached the node (wall s).

        NaN/inf readings are counted and dropped here; everything else waits for
        :meth:`process`. Without ``arrival_s`` the samples arrived now.
        """
        n = len(stamp_ns)
        self.health.received[sensor] += n
        finite = np.isfinite(accel_z_mps2)
        self.health.invalid[sensor] += n - int(finite.sum())
        if arrival_s is None:
            arrival_s = np.full(n, self.clock())
        self._stamps[sensor].extend(np.asarray(stamp_ns)[finite].tolist())
        self._values[sensor].extend(np.asarray(accel_z_mps2)[finite].tolist())
        self._arrivals[sensor].extend(np.asarray(arrival_s)[finite].tolist())

    def add_odometry(self, stamp_ns: int, distance_m: float, speed_mps: float) -> None:
        """Buffer one odometry sample."""
        self.health.odometry_received += 1
        self._odom.append((stamp_ns, distance_m, speed_mps))

    # ------------------------------------------------------------- the timer
    def process(self, flush: bool = False) -> Dict:
        """Work through what arrived; returns ``{'bins': {rail: Bins}, 'defects': [...]}``."""
        out = {'bins': {}, 'defects': []}
        stamps = [np.asarray(s, dtype=np.int64) for s in self._stamps]
        values = [np.asarray(v, dtype=float) for v in self._values]
        arrivals = [np.asarray(a, dtype=float) for a in self._arrivals]
        self._stamps = [[] for _ in stamps]
        self._values = [[] for _ in values]
        self._arrivals = [[] for _ in arrivals]
        odom, self._odom = self._odom, []
        if odom:
            self._push_odometry(np.array(odom))
        if not any(len(s) for s in stamps):
            return out
        newest = max(int(s.max()) for s in stamps if len(s))
        if self._t0_ns is not None and newest < self._processed_ns - int(1e9):
            self._time_jump()
        for i, s in enumerate(stamps):
            if len(s):
                self._watermark[i] = max(self._watermark[i], int(s.max()))
        instants, table, arrived = self._group(stamps, values, arrivals)
        if self._t0_ns is None and len(instants):
            self._t0_ns = int(instants[0])
        # An instant is ready once every live sensor has delivered up to it (callbacks of
        # different topics arrive in bursts); a silent sensor is waited for ``hold_s`` only.
        hold_ns = int(self.hold_s * 1e9)
        alive = self._watermark >= newest - hold_ns
        complete_to = self._watermark[alive].min() if alive.any() else newest
        ready = (instants <= complete_to) | (instants <= newest - hold_ns)
        if not flush and len(ready):
            last_ready = np.flatnonzero(~ready)
            cut = last_ready[0] if len(last_ready) else len(instants)
            self._requeue(instants[cut:], table[cut:], arrived[cut:])
            instants, table, arrived = instants[:cut], table[:cut], arrived[:cut]
        if len(instants):
            self._processed_ns = int(instants[-1])
            self.health.last_sample_s = (instants[-1] - self._t0_ns) * 1e-9
            t_s = (instants - self._t0_ns) * 1e-9
            bins = self.estimator.push_imu(t_s, table)
            if flush:
                bins = _merge(bins, self.estimator.finish())
            self._drop_stale()
            out['bins'] = bins
            for rail, b in bins.items():
                self.health.bins_published += len(b.chainage_m)
                out['defects'] += self.detectors[rail].push(b.chainage_m, b.roughness_m)
                self.levels[rail].push(b.chainage_m, b.roughness_m)
            if flush:
                for detector in self.detectors.values():
                    out['defects'] += detector.flush()
            self.health.defects += len(out['defects'])
            if any(len(b.chainage_m) for b in bins.values()):
                # The last instant processed completed the newest bins; it was complete when
                # the last of its sensors' samples arrived.
                self.health.latencies_s.append(self.clock() - np.nanmax(arrived[-1]))
                del self.health.latencies_s[:-1000]
        return out

    def _push_odometry(self, odom: np.ndarray) -> None:
        if self._t0_ns is None:
            self._t0_ns = int(odom[0, 0])
        t_s = (odom[:, 0] - self._t0_ns) * 1e-9
        before = self.estimator.counters.late_samples
        self.estimator.push_odometry(t_s, odom[:, 1], odom[:, 2])
        self.health.odometry_late += self.estimator.counters.late_samples - before
        self.health.last_odometry_s = float(t_s[-1])

    def _group(self, stamps, values, arrivals):
        """Instants from the per-sensor samples; late samples and duplicates counted, dropped.

        Returns the instants (n,), the values (n, sensors) and their arrival times (n, sensors).
        """
        kept_s, kept_v, kept_a = [], [], []
        for i, (s, v, a) in enumerate(zip(stamps, values, arrivals)):
            late = s <= self._processed_ns
            self.health.late[i] += int(late.sum())
            s, v, a = s[~late], v[~late], a[~late]
            order = np.argsort(s, kind='stable')
            s, v, a = s[order], v[order], a[order]
            unique = np.concatenate([[True], np.diff(s) > 0]) if len(s) else np.zeros(0, bool)
            self.health.duplicates[i] += int((~unique).sum())
            kept_s.append(s[unique])
            kept_v.append(v[unique])
            kept_a.append(a[unique])
        tolerance = int(self.params.stamp_tolerance_s * 1e9)
        return group_samples(kept_s, kept_v, tolerance, kept_a)

    def _requeue(self, instants: np.ndarray, table: np.ndarray, arrived: np.ndarray) -> None:
        for i in range(table.shape[1]):
            present = np.isfinite(table[:, i])
            self._stamps[i] = instants[present].tolist() + self._stamps[i]
            self._values[i] = table[present, i].tolist() + self._values[i]
            self._arrivals[i] = arrived[present, i].tolist() + self._arrivals[i]

    def _drop_stale(self) -> None:
        """Give up samples that waited for odometry longer than ``odom_timeout_s``."""
        est = self.estimator
        if not len(est._pending_t):
            return
        latest_odom = est.odometry.latest_s
        horizon = float(est._pending_t[-1]) - self.odom_timeout_s
        stale = (est._pending_t < horizon) & (est._pending_t > latest_odom)
        if stale.any():
            self.health.dropped_no_odometry += int(stale.sum())
            est._pending_t, est._pending_r = est._pending_t[~stale], est._pending_r[~stale]

    def _time_jump(self) -> None:
        """Time went backwards (a looped bag, a clock reset): start again from scratch."""
        self.health.resets_time_jump += 1
        self._t0_ns = None
        self._processed_ns = -np.iinfo(np.int64).max
        self._watermark[:] = -np.iinfo(np.int64).max
        self._start()

    # ------------------------------------------------------------- health
    def odometry_silent(self) -> bool:
        """Tell whether samples arrive but odometry has not for ``odom_timeout_s``."""
        h = self.health
        return (h.last_sample_s is not None and
                (h.last_odometry_s is None
                 or h.last_sample_s - h.last_odometry_s > self.odom_timeout_s))


class EventLog:
    """Rate-limited log lines for counted events and changes of state.

    :meth:`lines` takes the current counters (``{what: total}``) and states (``{what: on}``)
    and returns what to log now: a counter that grew, at most once per ``period_s`` each,
    with the number since its last line; a state when it turns on or off. A counter that
    went down (the estimator restarted) starts again from its new value, silently.
    """

    def __init__(self, period_s: float = 10.0):
        self.period_s = period_s
        self._logged: Dict[str, int] = {}
        self._when: Dict[str, float] = {}
        self._states: Dict[str, bool] = {}

    def lines(self, counters: Dict[str, int], states: Dict[str, bool], now_s: float) -> List[str]:
        """Return the log lines due at ``now_s`` (s, any monotonic clock)."""
        out = []
        for what, total in counters.items():
            last = self._logged.get(what, 0)
            if total < last:
                self._logged[what] = total
            elif total > last and now_s - self._when.get(what, -np.inf) >= self.period_s:
                out.append(f'{total - last} {what} (total {total})')
                self._logged[what], self._when[what] = total, now_s
        for what, on in states.items():
            if on != self._states.get(what, False):
                out.append(f'{what}' if on else f'{what}: over')
            self._states[what] = on
        return out


def _merge(a: Dict[str, Bins], b: Dict[str, Bins]) -> Dict[str, Bins]:
    out = dict(a)
    for rail, bins in b.items():
        if rail in out:
            out[rail] = Bins(np.concatenate([out[rail].chainage_m, bins.chainage_m]),
                             np.concatenate([out[rail].roughness_m, bins.roughness_m]))
        else:
            out[rail] = bins
    return out


__all__ = ['Defect', 'EventLog', 'Health', 'LiveEstimator']
