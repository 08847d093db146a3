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

The model (parameter ``calibration``, :class:`AutoCalibration`): ``off``, the files given;
a calibration file (``train-rough calibrate``), its calibrated values and its track, from the
start; ``auto``, the given model until the first ``AUTO_FIRST_M`` of usable spectral segments
(:mod:`~train_rough_ros.estimation.spectral`) are in, then the fit's
(:func:`~train_rough_ros.estimation.model_calibration.calibrate`, on a worker thread), and a
re-fit on the last ``AUTO_WINDOW_M`` every ``AUTO_EVERY_M``, taken only if its spectral
scatter is below ``REFIT_GAIN`` times the model in use's on the same data (no flapping). A
fit requested at the end of the segment that completes its data applies at the first instant
``AUTO_APPLY_DELAY_S`` of data later, waiting for the worker there if it is not done (live,
at 1x, it has 3x the ~5 s it takes): the switch happens at a point of the data, not of the
wall clock, so the bins stay independent of the chunking; it runs without a jump
(:meth:`~train_rough_ros.estimation.estimator.RoughnessEstimator.switch_model`).
"""
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from ..analysis.defects import Defect, DetectorParams
from ..analysis.plausibility import LevelMonitor
from ..estimation.binning import Bins, merge_bins
from ..estimation.estimator import FilterModel, RoughnessEstimator
from ..estimation.frontend import FrontEnd, FrontEndCounters
from ..estimation.model_calibration import calibrate, CalibrationResult, fit_band_hz
from ..estimation.params import EstimatorParams
from ..estimation.spectral import groups_by_wheelset, SegmentCollector, trimmed_cross_spectra
from ..io.yamlio import load_yaml
from ..model.adjustable import calibrated_values, value_of, VEHICLE_VALUES
from ..model.linear import Track
from ..model.track_file import load_track
from ..model.vehicle import Vehicle
from .consumers import BinConsumers
from .support import SupportStage

LATENCY_WINDOW = 1000          # latencies kept for the percentiles in /diagnostics
AUTO_FIRST_M = 500.0           # calibration: auto fits first on this much usable data
AUTO_EVERY_M = 2000.0          # then again after each further 2 km of usable data
AUTO_WINDOW_M = 1000.0         # on the last ~1 km
AUTO_APPLY_DELAY_S = 15.0      # a fit applies this much data time after its data end
REFIT_GAIN = 0.8               # a re-fit is taken below this x the scatter of the model in use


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


def calibration_file_model(vehicle: Vehicle, params: EstimatorParams
                           ) -> Tuple[Vehicle, EstimatorParams, Dict]:
    """Apply a calibration file (``params.calibration``): its values and its track.

    Returns the vehicle with the file's calibrated values (when the file says ``applied``),
    the parameters with the file as the track, and the file's ``calibration:`` record.
    """
    record = load_yaml(params.calibration)['calibration']
    values = {name: row['calibrated'] for name, row in record.get('values', {}).items()} \
        if record.get('applied', True) else {}
    return calibrated_values(vehicle, values), replace(params, track=params.calibration), record


@dataclass(frozen=True)
class AutoSettings:
    """When ``calibration: auto`` fits, on what, and when a re-fit is taken (module doc)."""

    first_m: float = AUTO_FIRST_M
    every_m: float = AUTO_EVERY_M
    window_m: float = AUTO_WINDOW_M
    apply_delay_s: float = AUTO_APPLY_DELAY_S
    refit_gain: float = REFIT_GAIN


@dataclass
class FitOutcome:
    """A fit's result, the model in use's scatter on its data, and whether to switch."""

    result: CalibrationResult
    scatter_in_use_db: float
    switch: bool
    model: Optional[FilterModel] = None
    fit_s: float = 0.0             # wall time on the worker


@dataclass
class _Request:
    apply_t_s: float          # data time at which the outcome applies
    data_m: float             # data the fit runs on
    chainage_m: float         # about where the train was when its data were complete
    future: Future


class AutoCalibration:
    """``calibration: auto``: spectral segments in, fits on a worker, switches out (module doc).

    ``prepare(vehicle, track)`` builds the estimator's model for a fit's values (it runs on
    the worker too). The state, for ``/diagnostics``: ``collecting``, ``fitting``,
    ``applied``, ``kept`` (the fit was not taken: :attr:`reason`) or ``failed``.
    """

    def __init__(self, vehicle: Vehicle, track: Optional[Track], fs_hz: float,
                 prepare: Callable[[Vehicle, Optional[Track]], FilterModel],
                 settings: AutoSettings = AutoSettings()):
        self.given: Tuple[Vehicle, Optional[Track]] = (vehicle, track)
        self.in_use = self.given
        self.fs_hz, self.prepare, self.settings = fs_hz, prepare, settings
        self.n_sensors = len(vehicle.sensors)
        self.groups = list(groups_by_wheelset([s.wheelset for s in vehicle.sensors]).values())
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='calibration')
        self.fits = 0
        self.last: Optional[FitOutcome] = None          # the latest fit's outcome
        self.taken: Optional[FitOutcome] = None         # the fit whose model is in use
        self.events: List[str] = []                     # for the log, taken by the node
        self.restart()

    def restart(self) -> None:
        """Start collecting again (a restart of the stream); a pending fit is dropped."""
        self.collector = SegmentCollector(self.n_sensors, self.fs_hz, fit_band_hz(self.fs_hz))
        self.hop_s = 0.5 * self.collector.n / self.fs_hz
        # Memory bound: the fit window's segments at the slowest speed kept.
        self.collector.keep = int(np.ceil(self.settings.window_m / (
            self.collector.min_speed_mps * self.hop_s)))
        self.data_m = 0.0                   # usable data collected since the (re)start
        self.next_m = self.settings.first_m  # then first_m + k every_m
        self._seen_t_s = -np.inf
        self.pending: Optional[_Request] = None
        self.state, self.reason = ('collecting' if self.taken is None else 'applied'), ''

    def push(self, t_s: np.ndarray, accel_mps2: np.ndarray, odometry: np.ndarray,
             chainage_m: float) -> None:
        """Add instants and odometry rows; request a fit where the data reach the schedule."""
        self.collector.push(t_s, accel_mps2.reshape(len(t_s), self.n_sensors), odometry)
        segments = self.collector.segments
        new = 0
        while new < len(segments) and segments[-1 - new].t_mid_s > self._seen_t_s:
            new += 1
        for i in range(len(segments) - new, len(segments)):
            self.data_m += segments[i].speed_mps * self.hop_s
            self._seen_t_s = segments[i].t_mid_s
            if self.data_m >= self.next_m:
                while self.next_m <= self.data_m:
                    self.next_m += self.settings.every_m
                if self.pending is None:
                    self._request(segments[:i + 1], chainage_m)

    def _request(self, segments, chainage_m: float) -> None:
        """Submit a fit on the last ``window_m`` of ``segments``; it applies at a data time."""
        kept, data_m = [], 0.0
        for segment in reversed(segments):
            if data_m >= self.settings.window_m:
                break
            kept.insert(0, segment)
            data_m += segment.speed_mps * self.hop_s
        end_s = segments[-1].t_mid_s + self.hop_s
        c = self.collector
        job = self._worker.submit(self._fit, kept, (c.f_hz, c.window_power), self.in_use, data_m)
        self.pending = _Request(end_s + self.settings.apply_delay_s, data_m, chainage_m, job)
        self.state = 'fitting'
        self.fits += 1

    def _fit(self, segments, band, in_use, data_m: float) -> FitOutcome:
        """On the worker: fit the given model to the segments; decide against the one in use."""
        start_s = time.perf_counter()
        f_hz, window_power = band
        spectra = trimmed_cross_spectra(segments, self.groups, self.fs_hz, window_power)
        result = calibrate(spectra, f_hz, *self.given)
        result.distance_m, result.fs_hz = data_m, self.fs_hz
        scatter_in_use = result.criterion.scatter_db(*in_use) if result.criterion else np.nan
        first = in_use is self.given
        better = result.chosen.scatter_db < self.settings.refit_gain * scatter_in_use
        outcome = FitOutcome(result, scatter_in_use, result.applied and (first or better))
        if outcome.switch:
            outcome.model = self.prepare(result.vehicle, result.track)
        outcome.fit_s = time.perf_counter() - start_s
        return outcome

    def due(self, t_s: np.ndarray) -> Optional[int]:
        """Index of the first of these instants at which the pending fit applies, or None."""
        if self.pending is None or not len(t_s) or t_s[-1] < self.pending.apply_t_s:
            return None
        return int(np.searchsorted(t_s, self.pending.apply_t_s))

    def outcome(self) -> Optional[FilterModel]:
        """Wait for the pending fit (it is due); return the model to switch to, or None."""
        request, self.pending = self.pending, None
        try:
            outcome = request.future.result()
        except Exception as exc:  # noqa: BLE001 - a failed fit leaves the model in use
            self.state, self.reason = 'failed', f'{type(exc).__name__}: {exc}'
            self.events.append(f'calibration failed, the model in use is kept: {self.reason}')
            return None
        self.last = outcome
        result = outcome.result
        if outcome.switch:
            self.in_use, self.taken = (result.vehicle, result.track), outcome
            self.state, self.reason = 'applied', ''
            self.events.append(
                f'calibration on {request.data_m:.0f} m of data (to ~{request.chainage_m:.0f} '
                f'm): {result.chosen.track_type} track, scatter {outcome.scatter_in_use_db:.2f}'
                f' -> {result.chosen.scatter_db:.2f} dB; switching model')
            return outcome.model
        self.state = 'kept'
        self.reason = '; '.join(result.warnings) or (
            f'the fit ({result.chosen.scatter_db:.2f} dB) is not below {self.settings.refit_gain}'
            f' x the model in use ({outcome.scatter_in_use_db:.2f} dB) on the same data')
        self.events.append(f'calibration on {request.data_m:.0f} m of data: model kept '
                           f'({self.reason})')
        return None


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
        if params.calibration == 'auto':
            self.auto = AutoCalibration(vehicle, self.estimator.track, fs_hz,
                                        lambda v, t: self.estimator.prepare_model(v, t), auto)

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
                                      self.detector_params, keep_sections=False)
        # Sleeper passing out of the bins before the detectors and the topics (as offline).
        self.support = SupportStage.for_model(
            sorted(self.estimator.rails), self.params.bin_m, self.estimator.shortest_m,
            self.estimator.linear_model, load_track(self.params.track), keep=False)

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
        """Work through what arrived; returns ``{'bins': {rail: Bins}, 'defects', 'sections'}``."""
        out = {'bins': {}, 'defects': [], 'sections': []}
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
        if len(taken.t_s):
            self._first_instants()
            self.health.last_sample_s = float(taken.t_s[-1])
            bins = self._filter(taken.t_s, taken.accel_mps2)
        if flush:
            bins = merge_bins(bins, self.estimator.finish())
        bins = self.support.push_all(bins, flush)
        self.health.dropped_no_odometry += self.estimator.drop_waiting(self.odom_timeout_s)
        out['bins'] = bins
        self.health.bins_published += sum(len(b.chainage_m) for b in bins.values())
        out['defects'], out['sections'] = self.consumers.push(bins)
        if flush:
            defects, sections = self.consumers.finish()
            out['defects'] += defects
            out['sections'] += sections
        out['defects'] = self.support.screen(out['defects'])    # + voids, - welds within them
        self.health.defects += len(out['defects'])
        if any(len(b.chainage_m) for b in bins.values()) and len(taken.t_s):
            # The last instant processed completed the newest bins; it was complete when
            # the last of its sensors' samples arrived.
            arrived = taken.arrival_s[-1]
            if np.isfinite(arrived).any():
                self.health.latencies_s.append(self.clock() - np.nanmax(arrived))
                del self.health.latencies_s[:-LATENCY_WINDOW]
        return out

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
            t_s, accel_mps2 = t_s[k:], accel_mps2[k:]
        return merge_bins(bins, self.estimator.push_imu(t_s, accel_mps2))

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
        """Return ``(ok, message, values)`` of the model calibration, for ``/diagnostics``."""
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
