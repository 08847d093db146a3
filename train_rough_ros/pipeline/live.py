"""The live pipeline, without ROS: front end, estimator, defect detectors, level monitors.

:class:`LiveEstimator` is what the node talks to: its intake only buffers samples in the
shared :class:`~train_rough_ros.estimation.frontend.FrontEnd`; :meth:`LiveEstimator.process`
(the node's timer) takes the complete instants, feeds them to the shared
:class:`~train_rough_ros.estimation.estimator.RoughnessEstimator` and passes the finished bins
to the defect detectors and the level monitors. Offline processing runs the same front end
and estimator on a file (:mod:`train_rough_ros.app.process`), so the streamed bins are the
same by construction.

Faults handled and counted (see :class:`Health`): NaN/inf readings, samples older than what
was processed (late or out of order), duplicates, a sensor missing from an instant (the DKF
updates with the others), a gap in all sensors (the filter restarts), a backward time jump
(a looped bag: everything restarts), odometry silence (samples wait, then are dropped after
``odom_timeout_s``), a stopped train (nothing binned).

The model (parameter ``calibration``): :mod:`.live_calibration`.
"""
from dataclasses import dataclass, field
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from ..analysis.defects import Defect, DetectorParams
from ..analysis.plausibility import LevelMonitor
from ..estimation.binning import Bins, merge_bins
from ..estimation.estimator import RoughnessEstimator
from ..estimation.frontend import FrontEnd, FrontEndCounters
from ..estimation.params import EstimatorParams
from ..model.adjustable import value_of, VEHICLE_VALUES
from ..model.track_file import load_track
from ..model.vehicle import Vehicle
from .consumers import BinConsumers
from .live_calibration import AutoCalibration, AutoSettings, calibration_file_model
from .support import SupportStage
from .track_watch import TrackWatch
from .uncertainty_stage import UncertaintyStage
from .wheel_watch import at_flat_strike, WheelWatch

LATENCY_WINDOW = 1000          # latencies kept for the percentiles in /diagnostics

SPEED_TRACK_M = 500.0     # the odometry speed by chainage kept for the bins' std


@dataclass
class Health(FrontEndCounters):
    """Counters and gauges for ``/diagnostics``: the front end's, and the rest.

    The front end counts into this object itself (received, invalid, late, duplicates,
    odometry received, time jumps); the live pipeline adds what follows.
    """

    odometry_late: int = 0
    dropped_no_odometry: int = 0
    bins_published: int = 0
    defects: int = 0
    latencies_s: List[float] = field(default_factory=list)
    last_sample_s: Optional[float] = None
    last_odometry_s: Optional[float] = None

    @property
    def resets_time_jump(self) -> int:
        """Restarts after the stamps jumped back."""
        return self.time_jumps


class LiveEstimator:
    """Front end, estimator and detectors for live use (see module docstring)."""

    def __init__(self, vehicle: Vehicle, params: EstimatorParams, fs_hz: float,
                 r_mps2_sq: Optional[float] = None, max_speed_mps: float = 40.0,
                 detector: Optional[DetectorParams] = None, hold_s: float = 0.2,
                 odom_timeout_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 auto: AutoSettings = AutoSettings()):
        self.given_vehicle = vehicle
        self.calibration_record: Optional[Dict] = None      # a calibration file's
        if params.calibration not in ('off', 'auto'):
            vehicle, params, self.calibration_record = calibration_file_model(vehicle, params)
        self.vehicle, self.params, self.fs_hz = vehicle, params, fs_hz
        self.r_mps2_sq, self.max_speed_mps = r_mps2_sq, max_speed_mps
        self.detector_params = detector or DetectorParams()
        self.odom_timeout_s, self.clock = odom_timeout_s, clock
        n = len(vehicle.sensors)
        self.health = Health(received=[0] * n, invalid=[0] * n, late=[0] * n,
                             duplicates=[0] * n)
        self.front = FrontEnd(n, params.stamp_tolerance_s, hold_s, counters=self.health)
        # The Imu covariance, where the messages carry it, is the measurement noise (as
        # offline): until the first instants, the estimator may be rebuilt with it.
        self._variances = [0.0] * len(vehicle.sensors)
        self._fed = False
        self._distance_m = 0.0                  # latest odometry distance
        self.auto: Optional[AutoCalibration] = None
        self._start()
        # Where the track differs from the calibrated one (a file's now, auto's once fitted).
        self.track_watch: Optional[TrackWatch] = None
        cubics = (self.calibration_record or {}).get('spectrum_cubic_db')
        if cubics:
            self.track_watch = TrackWatch(vehicle, self.estimator.track, fs_hz, cubics,
                                          params.anti_alias_cutoff_hz)
        if params.calibration == 'auto':
            self.auto = AutoCalibration(vehicle, self.estimator.track, fs_hz,
                                        lambda v, t: self.estimator.prepare_model(v, t), auto,
                                        cutoff_hz=params.anti_alias_cutoff_hz)

    def _start(self) -> None:
        self.estimator = RoughnessEstimator(self.vehicle, self.params, self.fs_hz,
                                            r_mps2_sq=self.r_mps2_sq,
                                            max_speed_mps=self.max_speed_mps)
        if self.auto is not None and self.auto.in_use is not self.auto.given:
            # A restart keeps the calibrated model (the same train); nothing is filtered yet.
            self.estimator.switch_model(self.estimator.prepare_model(*self.auto.in_use),
                                        fade=False)
        self.consumers = BinConsumers(sorted(self.estimator.rails), self.params.bin_m,
                                      self.estimator.taps, self.estimator.shortest_m,
                                      self.detector_params, section_m=self.params.section_m,
                                      keep_sections=False)
        # Each bin's std, after the sleeper line is out (as offline), at its speed.
        self.uncertainty = UncertaintyStage(self.estimator, self._speed_at)
        self._speed_track = (np.zeros(0), np.zeros(0))     # chainage (m), speed (m/s)
        # Sleeper passing out of the bins before the detectors and the topics (as offline).
        self.support = SupportStage.for_model(
            sorted(self.estimator.rails), self.params.bin_m, self.estimator.shortest_m,
            self.estimator.linear_model, load_track(self.params.track), keep=False, hold=False,
            section_m=self.params.section_m)
        # Each wheel's condition every 50 m; its flats once each, never as rail defects.
        self.wheels = WheelWatch(self.estimator, self.estimator.shortest_m)

    @property
    def levels(self) -> Dict[str, LevelMonitor]:
        """The rails' plausibility monitors (recent sections' worst band above ISO 3095)."""
        return self.consumers.levels

    def implausible_rails(self) -> List[str]:
        """Rails whose recent 100 m sections lie implausibly far above ISO 3095."""
        return self.consumers.implausible_rails()

    # ------------------------------------------------------------- callbacks
    def add_imu(self, sensor: int, stamp_ns: int, accel_z_mps2: float) -> None:
        """Buffer one sample (its arrival time: now)."""
        self.add_imu_batch(sensor, np.array([stamp_ns], np.int64), np.array([accel_z_mps2]))

    def add_imu_batch(self, sensor: int, stamp_ns: np.ndarray, accel_z_mps2: np.ndarray,
                      arrival_s: Optional[np.ndarray] = None,
                      variance_mps2_sq: Optional[float] = None) -> None:
        """Buffer samples of one sensor; ``arrival_s``: when each reached the node (wall s).

        Without ``arrival_s`` the samples arrived now. ``variance_mps2_sq``: the messages'
        ``linear_acceleration_covariance[8]`` (0 or None: not given).
        """
        if arrival_s is None:
            arrival_s = np.full(len(stamp_ns), self.clock())
        if variance_mps2_sq and not self._variances[sensor]:
            self._variances[sensor] = float(variance_mps2_sq)
        self.front.add_imu(sensor, stamp_ns, accel_z_mps2, arrival_s)

    def add_odometry(self, stamp_ns, distance_m, speed_mps) -> None:
        """Buffer odometry samples (scalars or arrays)."""
        self.front.add_odometry(stamp_ns, distance_m, speed_mps)

    # ------------------------------------------------------------- the timer
    def process(self, flush: bool = False) -> Dict:
        """Work through what arrived: ``{'bins': {rail: Bins}, 'defects', 'sections', 'quality'}``.

        ``quality``: the stretches ``(from_m, to_m, rail, reason)`` where the estimate does
        not hold, completed by these bins (:mod:`~train_rough_ros.estimation.quality`).
        """
        out = {'bins': {}, 'defects': [], 'sections': [], 'quality': [], 'wheel_flats': []}
        taken = self.front.take(flush)
        if taken.time_jump:
            self._start()
            self._fed = False
            if self.auto is not None:
                self.auto.restart()
        if len(taken.odometry):
            self._push_odometry(taken.odometry)
        if self.auto is not None and (len(taken.t_s) or len(taken.odometry)):
            self.auto.push(taken.t_s, taken.accel_mps2, taken.odometry,
                           self.params.start_chainage_m + self._distance_m)
        bins: Dict[str, Bins] = {}
        if self.track_watch is not None and len(taken.t_s):
            self.track_watch.push(taken.t_s, taken.accel_mps2, taken.odometry, self._chainage_m)
        if len(taken.t_s):
            self._first_instants()
            self.health.last_sample_s = float(taken.t_s[-1])
            # Bins filtered before the model's first calibration are flagged (quality.py).
            self.estimator.calibration_pending = self.auto is not None and \
                self.auto.fits == 0
            bins = self._filter(taken.t_s, taken.accel_mps2)
        if flush:
            bins = merge_bins(bins, self.estimator.finish())
        bins = self.uncertainty.push_all(self.support.push_all(bins, flush), flush)
        self.health.dropped_no_odometry += self.estimator.drop_waiting(self.odom_timeout_s)
        out['bins'] = bins
        self.health.bins_published += sum(len(b.chainage_m) for b in bins.values())
        out['defects'], out['sections'] = self.consumers.push(bins)
        if flush:
            defects, sections = self.consumers.finish()
            out['defects'] += defects
            out['sections'] += sections
        out['defects'] = self.support.screen(out['defects'])    # + voids, - welds within them
        out['wheel_flats'], out['defects'] = self._wheels(bins, out['defects'])
        out['quality'] = self.consumers.take_stretches(final=flush)
        self.health.defects += len(out['defects'])
        if any(len(b.chainage_m) for b in bins.values()) and len(taken.t_s):
            # The last instant processed completed the newest bins; it was complete when
            # the last of its sensors' samples arrived.
            arrived = taken.arrival_s[-1]
            if np.isfinite(arrived).any():
                self.health.latencies_s.append(self.clock() - np.nanmax(arrived))
                del self.health.latencies_s[:-LATENCY_WINDOW]
        return out

    def _wheels(self, bins: Dict[str, Bins], defects: List) -> Tuple[List, List]:
        """Return the new wheel flats (``(wheel, Flat)``) and the rail defects not at them."""
        ends = [float(b.chainage_m[-1]) for b in bins.values() if len(b.chainage_m)]
        flats = self.wheels.update(max(ends)) if ends else []
        kept = [d for d in defects if d.kind == 'void' or
                not at_flat_strike(d.chainage_m, d.rail, self.wheels.conditions)]
        return flats, kept

    def _speed_at(self, chainage_m: np.ndarray) -> np.ndarray:
        """Return the odometry's speed at the bins' chainage (the last ``SPEED_TRACK_M``)."""
        x, v = self._speed_track
        if not len(x):
            return np.full(len(chainage_m), self.max_speed_mps)
        return np.interp(chainage_m, x, v)

    def _filter(self, t_s: np.ndarray, accel_mps2: np.ndarray) -> Dict[str, Bins]:
        """Push the instants to the estimator; switch model where a fit is due (module doc)."""
        bins: Dict[str, Bins] = {}
        while self.auto is not None:
            k = self.auto.due(t_s)
            if k is None:
                break
            bins = merge_bins(bins, self.estimator.push_imu(t_s[:k], accel_mps2[:k]))
            model = self.auto.outcome()
            if model is not None:
                self.estimator.switch_model(model)
                self._watch_track(self.auto.taken.result)
            t_s, accel_mps2 = t_s[k:], accel_mps2[k:]
        return merge_bins(bins, self.estimator.push_imu(t_s, accel_mps2))

    def _watch_track(self, result) -> None:
        """Watch the track against a fit just taken (its model and smooth rail spectrum)."""
        if result.criterion is not None:
            self.track_watch = TrackWatch(result.vehicle, result.track, self.fs_hz,
                                          result.criterion.reference_cubics(result.vehicle,
                                                                            result.track),
                                          self.params.anti_alias_cutoff_hz)

    def _chainage_m(self, t_s: float) -> float:
        """Return the odometry reference point's chainage at ``t_s`` (the scale known now)."""
        distance = float(self.estimator.odometry.at(np.array([t_s]))[0][0])
        return self.params.start_chainage_m + distance / (1.0 + self.estimator.scale_error)

    def _first_instants(self) -> None:
        """Before the first instants: take the measurement noise from the messages."""
        if self._fed:
            return
        self._fed = True
        if self.r_mps2_sq is None and all(v > 0 for v in self._variances):
            self.r_mps2_sq = float(np.mean(self._variances))
            odometry = self.estimator.odometry
            self._start()
            self.estimator.odometry = odometry

    def _push_odometry(self, odom: np.ndarray) -> None:
        before = self.estimator.counters.late_odometry
        self.estimator.push_odometry(odom[:, 0], odom[:, 1], odom[:, 2])
        self.health.odometry_late += self.estimator.counters.late_odometry - before
        x, v = self._speed_track
        new_x = self.params.start_chainage_m + odom[:, 1]
        forward = new_x > (x[-1] if len(x) else -np.inf)
        forward &= np.concatenate([[True], np.diff(new_x) > 0])
        x, v = np.concatenate([x, new_x[forward]]), np.concatenate([v, odom[forward, 2]])
        keep = x >= x[-1] - SPEED_TRACK_M if len(x) else slice(None)
        self._speed_track = (x[keep], v[keep])
        self.health.last_odometry_s = float(odom[-1, 0])
        self._distance_m = float(odom[-1, 1])

    # ------------------------------------------------------------- health
    @property
    def track_name(self) -> str:
        """The track the filter assumes now: the parameter's, or the calibration's type."""
        if self.auto is not None and self.auto.in_use is not self.auto.given:
            return ('rigid' if self.estimator.track is None else 'ballasted') + ' (calibrated)'
        return self.params.track

    def calibration_events(self) -> List[str]:
        """Take the lines to log about the calibration since the last call."""
        if self.auto is None:
            return []
        lines, self.auto.events = self.auto.events, []
        return lines

    def calibration_status(self) -> Tuple[bool, str, Dict[str, object]]:
        """Return ``(ok, message, values)`` of the model calibration, for ``/diagnostics``.

        A stretch of the last km whose track differs from the calibrated model (the track
        watch) makes it a warning, with the stretches among the values.
        """
        ok, message, values = self._model_status()
        if self.track_watch is None:
            return ok, message, values
        zones = self.track_watch.zones()
        values['track differs from the calibrated model (last km)'] = '; '.join(
            f"{z['from_m']:.0f}-{z['to_m']:.0f} m x{z['support_factor']:.2g}" for z in zones) \
            or 'nowhere'
        if zones:
            return False, (f"{message}; the track differs from the calibrated model at "
                           f"{zones[-1]['from_m']:.0f}-{zones[-1]['to_m']:.0f} m"), values
        return ok, message, values

    def _model_status(self) -> Tuple[bool, str, Dict[str, object]]:
        values: Dict[str, object] = {'mode': 'off' if self.params.calibration == 'off' else
                                     'auto' if self.auto is not None else 'file'}
        for item in VEHICLE_VALUES:
            given = value_of(self.given_vehicle, None, item)
            used = value_of(self.estimator.vehicle, None, item)
            values[f'{item.label}: given, in use'] = \
                f'{given:.4g}, {used:.4g} (x{used / given:.3f})'
        values['track'] = self.track_name
        if self.calibration_record is not None:
            record = self.calibration_record
            values.update({'file': self.params.calibration, 'applied': record.get('applied'),
                           'data (m)': record.get('data_m')})
            ok = bool(record.get('applied', True))
            return ok, ('the calibration file\'s values' if ok else
                        'the calibration file kept the given model'), values
        if self.auto is None:
            return True, 'off: the given model', values
        return self._auto_status(values)

    def _auto_status(self, values: Dict[str, object]) -> Tuple[bool, str, Dict[str, object]]:
        auto = self.auto
        values.update({'data collected (m)': round(auto.data_m, 1),
                       'next fit at (m of data)': round(auto.next_m, 1), 'fits': auto.fits})
        switches = self.estimator.switches
        if switches and switches[-1].chainage_m is not None:
            values['model switched at chainage (m)'] = round(switches[-1].chainage_m, 1)
        if auto.last is not None:
            result = auto.last.result
            values.update({'last fit: scatter of the given model (dB)': result.scatter_given_db,
                           'last fit: scatter of the model then in use (dB)':
                           auto.last.scatter_in_use_db,
                           'last fit: scatter of the fit (dB)': result.chosen.scatter_db,
                           'last fit: time (s)': auto.last.fit_s,
                           'last fit: warnings': '; '.join(result.warnings)})
        if auto.state == 'collecting':
            return True, f'collecting: {auto.data_m:.0f} of {auto.settings.first_m:.0f} m', values
        if auto.state == 'fitting':
            return True, f'fitting on {auto.pending.data_m:.0f} m of data', values
        if auto.state == 'applied':
            where = values.get('model switched at chainage (m)')
            return True, ('applied' + (f' at chainage {where} m' if where is not None else
                                       ', switching')), values
        # Kept: fine for a re-fit no better than the model in use; a warning when the data
        # could not support a change of the given model (too little of it, or too smooth).
        warned = auto.state == 'failed' or (auto.taken is None and
                                            bool(auto.last.result.warnings))
        return not warned, f'{auto.state}: {auto.reason}', values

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


__all__ = ['Defect', 'EventLog', 'Health', 'LiveEstimator']
