"""The streaming roughness estimator: sample instants in, finished roughness bins out.

One object serves offline processing, the live node and the benchmarks: push odometry and
axle-box instants (from :mod:`.frontend`) in any chunking, get back the bins of fused
roughness that became final. The bins do not depend on the chunking (to float rounding):
every stage is a recursion or a finite window, and the odometry scale changes only at fixed
chainages (every ``calibration_window_m`` passed by the trailing wheel).

    Imu rows ──► bias removal ──► DKF (Tustin model) ──► r_j(t) per wheel
    Odometry ──► chainage x_j(t) = x0 + d(t - delay)/(1 + s) + o_j  (s: calibrated scale)
                       └──► per-wheel grid ──► fusion per rail ──► FIR band-pass ──► bins

Offline, a :class:`~.history.History` keeps each instant's per-wheel roughness on disk, and
:meth:`RoughnessEstimator.refined` bins the run again with the final scale and band.

Changing the model while running (:meth:`RoughnessEstimator.switch_model`, the live
self-calibration): the new model's filter starts beside the old one on the same bias-free
samples, each with its own drift high-pass, and after ``SWITCH_WARM_UP_S`` (its start-up
transient has decayed, see ``prepare_model``) each wheel's roughness fades from the old filter's
to the new one's over ``SWITCH_FADE_S`` (a raised cosine, ``r = (1 - w) r_old + w r_new``),
before the old one is dropped. The fade acts on the high-passed roughness: the raw DKF outputs
carry each its own random-walk drift (double poles at ``z = 1``, :mod:`.dkf`), which a blend of
the raw values would pass on to the high-pass as a step; once the fade is over the output is
the new filter's exactly. Both are counted in samples, so the bins stay chunk-invariant.
The fusion weights stay the first model's: a calibration changes every wheelset's model alike,
and the fusion uses only their ratios.
"""
import copy
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from ..model import linear as mdl
from .chainage import OdometryBuffer, ScaleStage
from ..model.discretize import BAND_FRACTION_OF_FS, band_rate_hz, discrete_model, \
    leak_equalizer_taps
from .dsp import butter2_highpass_sos, sosfilt
from .dkf import Covariances, DualKalmanFilter, SteadyStateDKF
from .smoother import FixedLagSmoother
from .params import EstimatorParams
from .preprocess import BiasRemover
from .cache import cached
from .binning import bandpass_taps, Bins, ChainageBinner, merge_bins, rails_of_wheels
from .wheels import WheelEstimate, WheelParams
from .contact import deflection_readout, flight_deflection_m
from .leak import LeakEqualizer
from .history import History
from . import quality
from ..model.track_file import load_track
from ..model.vehicle import rail_of_wheel, Vehicle

SWITCH_WARM_UP_S = 2.0      # the new model's filter runs beside the old one this long first
SWITCH_FADE_S = 1.0         # then each wheel's roughness fades from the old to the new


@dataclass
class Counters:
    """What the estimator has seen and done (for summaries and diagnostics)."""

    samples: int = 0
    missing_values: int = 0      # a sensor absent from an instant
    invalid_values: int = 0      # NaN / inf readings
    late_samples: int = 0        # Imu instants not newer than what came before
    late_odometry: int = 0       # odometry samples not newer than the last one
    invalid_odometry: int = 0    # odometry samples with a NaN/inf field
    dropped_no_odometry: int = 0  # instants that waited for odometry longer than allowed
    resets: int = 0              # gaps that restarted the filter
    stopped_samples: int = 0     # below min_speed: nothing binned


def shortest_wavelength_m(params: EstimatorParams, fs_hz: float,
                          max_speed_mps: Optional[float]) -> float:
    """Short end of the identifiable band: ``v_max / (BAND_FRACTION_OF_FS f_b)`` unless set.

    ``2 v / fs`` is the Nyquist wavelength. Above 0.32 fs the sensors' anti-alias filter
    (-3 dB at 0.4 fs) and the axle-box-on-bearing modes above Nyquist make the model unreliable
    (``discretize.prewarped_model``), so the band ends there: 6.25 cm at 20 m/s and 1 kHz.
    ``f_b`` = :func:`~train_rough_ros.model.discretize.band_rate_hz`: ``fs``, or ``f_c / 0.4``
    for an anti-alias cut-off ``f_c`` (``params.anti_alias_cutoff_hz``) below 0.4 fs.
    """
    if params.shortest_wavelength_m:
        return params.shortest_wavelength_m
    speed = params.max_speed_mps or max_speed_mps
    if not speed:
        raise ValueError('max_speed_mps is needed to set the identifiable band')
    rate_hz = band_rate_hz(fs_hz, params.anti_alias_cutoff_hz)
    return max(speed / (BAND_FRACTION_OF_FS * rate_hz), 3 * params.bin_m)


@lru_cache(maxsize=8)
def filter_model(vehicle: Vehicle, model: str, fs_hz: float, discretization: str,
                 inputs: Tuple[int, ...], track: Optional[mdl.Track] = None):
    """Return the linear model (``full`` or ``reduced``) and its discrete state space.

    On ``track`` (a :class:`~train_rough_ros.model.linear.Track`) if given, else on rigid track.
    Memoised: the prewarped discretisation searches the bearing stiffness (~0.1 s; with a
    track also the rail mass, ~0.5 s), and ``tune`` and the tests ask for the same model again
    and again.
    """
    full = mdl.full_model(vehicle, track)
    linear = full if model == 'full' else mdl.reduced_model(full)
    ss = cached('discrete_model', (vehicle, model, fs_hz, discretization, inputs, track),
                lambda: discrete_model(linear, fs_hz, discretization, list(inputs)))
    for matrix in (ss.A, ss.B, ss.C, ss.D):
        matrix.setflags(write=False)        # shared by every estimator that asks for it
    return linear, ss


@dataclass(frozen=True)
class FilterModel:
    """A model to filter with: vehicle, track (None: rigid), linear model, discrete model.

    ``template``: a filter on it that has seen no data; the estimator starts copies of it.
    """

    vehicle: Vehicle = field(repr=False)
    track: Optional[mdl.Track]
    linear: object = field(repr=False)
    ss: object = field(repr=False)
    template: object = field(repr=False)
    flight_deflection_m: np.ndarray = field(repr=False)   # contact.flight_deflection_m


@dataclass
class ModelSwitch:
    """One change of model (:meth:`RoughnessEstimator.switch_model`), in sample indices.

    ``t_s`` and ``chainage_m``: the fade's middle sample and where the odometry reference point
    was then (each wheel passes the switch at its own offset); None until the data reach it.
    ``abrupt``: completed at once (a filter restart, or no data yet).
    """

    model: FilterModel = field(repr=False)
    begin: int
    fade_begin: int
    fade_end: int
    t_s: Optional[float] = None
    chainage_m: Optional[float] = None
    abrupt: bool = False


@dataclass
class _Switching:
    """A switch under way: its record, the new model's filter and its drift high-pass state."""

    record: ModelSwitch
    filter: object
    drift_zi: np.ndarray
    flight_zi: Optional[np.ndarray] = None     # the new filter's deflection high-pass state


def _middle(record: ModelSwitch) -> int:
    return (record.fade_begin + record.fade_end) // 2


def _fade_weight(index: np.ndarray, begin: int, length: int) -> np.ndarray:
    """Weight of the new model at sample ``index``: a raised cosine from 0 to 1 from ``begin``."""
    a = np.clip((index - begin + 1) / max(length, 1), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * a)


class RoughnessEstimator:
    """Streaming DKF roughness estimation for one vehicle (see module docstring)."""

    def __init__(self, vehicle: Vehicle, params: EstimatorParams, fs_hz: float,
                 r_mps2_sq: Optional[float] = None, max_speed_mps: Optional[float] = None,
                 history: Optional[History] = None, stream_output: bool = True):
        if params.sensor_delay_s is None:
            # Not resolved by the caller (pipeline.sensor_defaults reports what it assumes):
            # no correction.
            params = replace(params, sensor_delay_s=0.0)
        self.vehicle, self.params, self.fs_hz = vehicle, params, fs_hz
        self.inputs = [s.axle_box_index for s in vehicle.sensors]
        r = params.r_mps2_sq or r_mps2_sq or params.default_r_mps2_sq
        self.covariances = Covariances(q_p=np.full(len(self.inputs), params.q_p_m2),
                                       q_x=params.q_x, r=np.full(len(vehicle.sensors), r))
        self._set_model(self.prepare_model(vehicle, load_track(params.track)))
        self.filter = self._new_filter()
        self._start_stages()
        self._switch: Optional[_Switching] = None
        self.switches: List[ModelSwitch] = []
        steady = SteadyStateDKF(self.ss, self.covariances) if params.filter == 'time_varying' \
            else self.filter
        self.bias = BiasRemover(len(vehicle.sensors), params.bias_time_constant_s, fs_hz)
        # The random-walk input drifts by millimetres below ~2 Hz (ESTIMATION_NOTES.md); a
        # causal high-pass takes it out before the spatial band-pass, whose stop band
        # (-60 dB) would otherwise leak it at the level of the roughness itself.
        self._drift_sos = butter2_highpass_sos(params.drift_highpass_hz, fs_hz)
        self._drift_zi = np.zeros((self._drift_sos.shape[0], 2, len(self.inputs)))
        self._flight_zi = np.zeros_like(self._drift_zi)     # the contact deflection's
        self.odometry = OdometryBuffer(params.chainage_source)
        offsets = np.repeat(np.asarray(vehicle.wheelset_offsets_m), 2)
        self.offsets = {w: float(offsets[w]) for w in self.inputs}
        self.rails = rails_of_wheels(self.inputs)
        self.shortest_m = shortest_wavelength_m(params, fs_hz, max_speed_mps)
        self.taps = bandpass_taps(params.bin_m, params.longest_wavelength_m, self.shortest_m)
        self.origin_m = params.start_chainage_m + min(offsets) - 1.0
        self.weights = {w: 1.0 / steady.input_variance[i] for i, w in enumerate(self.inputs)}
        self.binner = self._new_binner(self.taps)
        self.scale_error = 0.0
        self.scale_history: List[tuple] = []     # (reference chainage m, estimate) per update
        self.scale = ScaleStage(self.inputs, self.offsets,
                                {w: rail_of_wheel(w) for w in self.inputs}, params.bin_m,
                                self.origin_m, params.max_gap_m, self.taps,
                                params.calibration_window_m,
                                params.start_chainage_m + max(offsets) - min(offsets))
        self.calibrating = params.scale_calibration and self.scale.active
        self.counters = Counters()
        self._pending_t = np.zeros(0)
        self._pending_r = np.zeros((0, len(self.inputs)))
        self._pending_flags = np.zeros((0, len(self.inputs)), np.uint8)
        self._last_t: Optional[float] = None
        self.history = history
        # Offline runs bin again at the end (refined) and need no streamed bins.
        self.stream_output = stream_output
        self._calibration_worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='scale') \
            if self.calibrating and not stream_output else None
        self._calibration_jobs: List = []

    def _start_stages(self) -> None:
        """Set up what follows the filter: the lags, the equaliser, the flags' counters."""
        self._index = 0                          # samples filtered so far
        self._since_start = 0                    # samples since the filter (re)started
        # One side instrumented: the other rail's leak through the wheelsets' roll equalised
        # (leak.py), the rows then come its delay later; its half taps settle with the start.
        taps = leak_equalizer_taps(self.linear_model, self.inputs, self.fs_hz) \
            if self.params.other_rail_equalizer else None
        self._equalizer = LeakEqualizer(taps) if taps is not None else None
        self._startup_n = int(round(quality.STARTUP_S * self.fs_hz)) + \
            (self._equalizer.delay if self._equalizer is not None else 0)
        self._lag_n = self._lag_samples()
        self._lag_t = np.full(self._lag_n, np.nan)       # stamps of the smoother's lag
        # Live, set by the model's self-calibration while it has not converged.
        self.calibration_pending = False

    def prepare_model(self, vehicle: Vehicle, track: Optional[mdl.Track]) -> FilterModel:
        """Build the filter's model of ``vehicle`` on ``track`` (None: rigid), gains included.

        The costly part of a change of model (discretisation and Riccati equations, 0.1-0.7 s),
        so that it may run on a worker thread while the estimator filters: it reads only
        the parameters and the covariances.
        """
        linear, ss = filter_model(vehicle, self.params.model, self.fs_hz,
                                  self.params.discretization, tuple(self.inputs), track)
        # The contact's deflection, for the model's own contact force (wheel flight).
        readout = deflection_readout(linear, ss, self.inputs)
        if self.params.filter == 'time_varying':
            template = DualKalmanFilter(ss, self.covariances, p0_var=1e-8, readout=readout)
        elif self.params.filter == 'smoother':
            template = FixedLagSmoother(ss, self.covariances, recover=int(1.5 * self.fs_hz),
                                        lag_samples=self._lag_samples(), readout=readout)
        else:
            # After a gap the error left in the filter decays with the 1 Hz drift high-pass
            # (tau ~0.16 s): 1.5 s brings a 20 mm disturbance below 2 um.
            template = SteadyStateDKF(ss, self.covariances, recover=int(1.5 * self.fs_hz),
                                      readout=readout)
        return FilterModel(vehicle, track, linear, ss, template, flight_deflection_m(
            linear, self.inputs, quality.FLIGHT_LOAD_FRACTION))

    def _lag_samples(self) -> int:
        """Return the smoother's lag in samples (0 for the filters)."""
        if self.params.filter != 'smoother':
            return 0
        return max(1, int(round(self.params.smoother_lag_s * self.fs_hz)))

    def _set_model(self, model: FilterModel) -> None:
        self.model = model
        self.vehicle, self.track = model.vehicle, model.track
        self.linear_model, self.ss = model.linear, model.ss

    def _new_filter(self, model: Optional[FilterModel] = None):
        return copy.deepcopy((model or self.model).template)

    def switch_model(self, model: FilterModel, fade: bool = True) -> ModelSwitch:
        """Filter with ``model`` from the next sample on, without a jump (module docstring).

        The new filter warms up beside the old one for ``SWITCH_WARM_UP_S``, then the output
        fades to it over ``SWITCH_FADE_S``; a switch still under way completes first. With
        ``fade=False`` the model changes at once (before any data, e.g. after a restart).
        """
        if self._switch is not None:
            self._switch.record.abrupt = True
            self._adopt()
        warm = int(round(SWITCH_WARM_UP_S * self.fs_hz))
        fade_n = int(round(SWITCH_FADE_S * self.fs_hz))
        record = ModelSwitch(model, self._index, self._index + warm, self._index + warm + fade_n)
        self.switches.append(record)
        self._switch = _Switching(record, self._new_filter(model), np.zeros_like(self._drift_zi),
                                  np.zeros_like(self._flight_zi))
        if not fade:
            record.abrupt = True
            self._adopt()
        return record

    def _adopt(self) -> None:
        """Drop the old filter: the new one (and its high-pass state) carries on alone."""
        switching, self._switch = self._switch, None
        self.filter, self._drift_zi = switching.filter, switching.drift_zi
        if switching.flight_zi is not None:
            self._flight_zi = switching.flight_zi
        self._set_model(switching.record.model)

    def _new_binner(self, taps: np.ndarray, shortest_m: Optional[float] = None) -> ChainageBinner:
        """Make the binner; with ``wheel_separation``, each wheel's periodic part taken out."""
        params = self.params
        circumference_m = 2 * np.pi * self.vehicle.contact.wheel_radius_m \
            if params.wheel_separation else None
        self.wheel_binner = ChainageBinner(
            self.inputs, self.offsets, self.weights, params.bin_m, self.origin_m,
            params.max_gap_m, taps, circumference_m,
            WheelParams(warmup_m=params.wheel_warmup_m,
                        flat_shortest_m=shortest_m or self.shortest_m))
        return self.wheel_binner

    def wheel_estimates(self) -> Dict[int, WheelEstimate]:
        """Each wheel's periodic part (input wheel index -> estimate) of the latest binning.

        Live, the streamed binner's; offline, after :meth:`refined`, the refinement's.
        """
        return self.wheel_binner.wheel_estimates()

    # ------------------------------------------------------------------ inputs
    def push_odometry(self, t_s, distance_m, speed_mps) -> None:
        """Odometry samples: stamps (s), distance travelled (m), speed (m/s)."""
        before = len(self.odometry.t_s)
        self.counters.late_odometry += self.odometry.push(np.atleast_1d(t_s),
                                                          np.atleast_1d(distance_m),
                                                          np.atleast_1d(speed_mps))
        self.counters.invalid_odometry = self.odometry.invalid
        if self.history is not None:
            odo = self.odometry
            self.history.add_odometry(odo.t_s[before:], odo.d_m[before:], odo.v_mps[before:])

    def push_imu(self, t_s: np.ndarray, accel_mps2: np.ndarray) -> Dict[str, Bins]:
        """Axle-box instants (n,) in s, specific force (n, n_sensors), NaN = missing.

        Columns follow the vehicle file's ``sensors``. Returns the bins finished by them.
        """
        t_s = np.asarray(t_s, dtype=float)
        accel = np.array(accel_mps2, dtype=float, ndmin=2)
        last = -np.inf if self._last_t is None else self._last_t
        newer = t_s > np.maximum.accumulate(np.concatenate([[last], t_s]))[:-1]
        self.counters.late_samples += int((~newer).sum())
        t_s, accel = t_s[newer], accel[newer]
        if len(t_s) == 0:
            return {}
        invalid = ~np.isfinite(accel) & ~np.isnan(accel)
        self.counters.invalid_values += int(invalid.sum())
        self.counters.missing_values += int(np.isnan(accel).sum())
        accel[invalid] = np.nan
        self.counters.samples += len(t_s)
        # A gap in all sensors restarts the filter: its state no longer fits the data.
        gaps = np.diff(np.concatenate([[t_s[0] if self._last_t is None else self._last_t],
                                       t_s])) > self.params.gap_reset_s
        out: Dict[str, Bins] = {}
        begin = 0
        for stop in list(np.flatnonzero(gaps)) + [len(t_s)]:
            if stop > begin:
                self._filter_chunk(t_s[begin:stop], accel[begin:stop])
            if stop < len(t_s):
                out = merge_bins(out, self._reset())
            begin = stop
        self._last_t = float(t_s[-1])
        return merge_bins(out, self._map_and_bin())

    def _filter_chunk(self, t_s: np.ndarray, accel: np.ndarray) -> None:
        y = self.bias.apply(accel)
        r, unknown, self._drift_zi = self._run_filter(self.filter, y, self._drift_zi)
        flight = self._flight(self.filter)
        index = self._index + np.arange(len(y))
        self._index += len(y)
        if self._switch is not None:
            r, unknown = self._blend(t_s, y, r, unknown, index)
            flight = self._switch_flight(flight, index)
        if self._lag_n:
            # The smoother's rows are the samples lag_n earlier: their stamps wait in a
            # queue (NaN: the start's padding, no sample behind it).
            stamps = np.concatenate([self._lag_t, t_s])
            self._lag_t, t_s = stamps[len(t_s):], stamps[:len(t_s)]
            real = np.isfinite(t_s)
            t_s, r, unknown, index = t_s[real], r[real], unknown[real], index[real] - self._lag_n
            flight = None if flight is None else flight[real]
        self._emit(t_s, r, unknown, flight, index)
        if self._switch is not None and self._index > max(self._switch.record.fade_end - 1,
                                                          _middle(self._switch.record)):
            self._adopt()

    def _flush_smoother(self) -> None:
        """Emit the smoother's last ``lag`` rows (each with the data that followed it)."""
        if not self._lag_n or not isinstance(self.filter, FixedLagSmoother):
            return
        raw = self.filter.flush(blank=False)
        stamps, self._lag_t = self._lag_t, np.full(self._lag_n, np.nan)
        t_s = stamps[len(stamps) - len(raw):]
        real = np.isfinite(t_s)
        if not real.any():
            return
        r, self._drift_zi = sosfilt(self._drift_sos, np.where(np.isfinite(raw), raw, 0.0),
                                    self._drift_zi)
        flight = self._flight(self.filter)
        index = self._index - len(raw) + np.arange(len(raw))
        self._emit(t_s[real], r[real], self.filter.last_unknown[real],
                   None if flight is None else flight[real], index[real])

    def _emit(self, t_s, r, unknown, flight, index) -> None:
        """Queue filtered instants for binning: the leak equalised, gaps blanked, flags set."""
        if self._equalizer is not None:
            t_s, r, unknown, flight, index = self._equalizer.run(t_s, r, unknown, flight, index)
        self._queue(t_s, r, unknown, flight, index)

    def _flush_equalizer(self) -> None:
        """Queue the equalizer's last rows (at a gap or the end of the data)."""
        if self._equalizer is not None:
            self._queue(*self._equalizer.flush())

    def _queue(self, t_s, r, unknown, flight, index) -> None:
        """Queue instants for binning: a gap's wheels blanked, flags set (see quality.py)."""
        if unknown.any():
            # The gap also disturbs the other wheel of the same wheelset (they share its
            # bounce and roll): leave both out meanwhile.
            for i, w in enumerate(self.inputs):
                partner = self.inputs.index(w ^ 1) if (w ^ 1) in self.inputs else None
                if partner is not None:
                    unknown[:, partner] |= unknown[:, i]
        r[unknown] = np.nan
        flags = self._flags(index, unknown, flight)
        self._pending_t = np.concatenate([self._pending_t, t_s - self.params.sensor_delay_s])
        self._pending_r = np.vstack([self._pending_r, r])
        self._pending_flags = np.vstack([self._pending_flags, flags])

    def _flight(self, dkf) -> Optional[np.ndarray]:
        """Where the model's contact force fell near zero in the last run (module quality).

        The deflection goes through the roughness's drift high-pass first: the filter's
        random-walk drift (and its restart transient) moves it by tens of um for seconds
        after a restart, and below 1 Hz the contact force of the lower part has nothing real.
        """
        deflection = getattr(dkf, 'last_readout', None)
        if deflection is None:
            return None
        dynamic, self._flight_zi = sosfilt(self._drift_sos, deflection, self._flight_zi)
        return dynamic < self.model.flight_deflection_m[None, :]

    def _flags(self, index: np.ndarray, unknown: np.ndarray,
               flight: Optional[np.ndarray]) -> np.ndarray:
        """Each sample's quality flags per wheel (:mod:`.quality`) for the samples ``index``."""
        since = self._since_start + np.arange(len(index))
        self._since_start += len(index)
        settling = since < self._startup_n
        flags = np.where(unknown, quality.BLANKED, 0).astype(np.uint8)
        flags[settling] |= quality.STARTUP
        if flight is not None:
            flags[flight] |= quality.WHEEL_FLIGHT
        return flags

    def _run_filter(self, dkf, y: np.ndarray, drift_zi: np.ndarray):
        """One filter and its drift high-pass on ``y``: roughness, unknown mask, new state."""
        if isinstance(dkf, (SteadyStateDKF, FixedLagSmoother)):
            # Keep the drift high-pass fed with the filter's values through a gap (a switch
            # to zeros and back would leave a step); blank the result instead.
            raw = dkf.run(y, blank=False)
            unknown = dkf.last_unknown.copy()
        else:
            raw = dkf.run(y)
            unknown = ~np.isfinite(raw)
        r, drift_zi = sosfilt(self._drift_sos, np.where(np.isfinite(raw), raw, 0.0), drift_zi)
        return r, unknown, drift_zi

    def _switch_flight(self, flight_old, index):
        """Flight flags during a switch: the new model's from the fade's middle sample on.

        Per sample, not per call: which filter's contact force counts must not depend on how
        the data were chunked (the old one's is adopted only at a call's end).
        """
        switching = self._switch
        deflection = getattr(switching.filter, 'last_readout', None)
        if deflection is None or flight_old is None:
            return flight_old
        dynamic, switching.flight_zi = sosfilt(self._drift_sos, deflection, switching.flight_zi)
        flight_new = dynamic < switching.record.model.flight_deflection_m[None, :]
        new = (index >= _middle(switching.record))[:, None]
        return np.where(new, flight_new, flight_old)

    def _blend(self, t_s, y, r_old, unknown_old, index):
        """Run the new model's filter too; fade the roughness to it (module docstring)."""
        switching = self._switch
        record = switching.record
        r_new, unknown_new, switching.drift_zi = self._run_filter(switching.filter, y,
                                                                  switching.drift_zi)
        w = _fade_weight(index, record.fade_begin, record.fade_end - record.fade_begin)
        middle = _middle(record)
        if index[0] <= middle <= index[-1]:
            record.t_s = float(t_s[middle - index[0]] - self.params.sensor_delay_s)
        unknown = (unknown_old & (w < 1.0)[:, None]) | (unknown_new & (w > 0.0)[:, None])
        return r_old + w[:, None] * (r_new - r_old), unknown

    def _reset(self) -> Dict[str, Bins]:
        """Restart the filter after a gap; returns the bins that what came before finished."""
        self.counters.resets += 1
        self._flush_smoother()
        self._flush_equalizer()
        out = self._map_and_bin()
        if self._switch is not None:      # the restart ends the fade: the new model now
            self._switch.record.abrupt = True
            self._adopt()
        self.filter = self._new_filter()
        self._drift_zi[:] = 0.0
        self._flight_zi[:] = 0.0
        self._since_start = 0
        self.binner.break_gap()
        self.scale.break_gap()
        if self.history is not None:
            self.history.mark_restart()
        return out

    def drop_waiting(self, timeout_s: float) -> int:
        """Give up instants that waited for odometry longer than ``timeout_s``; return count."""
        if not len(self._pending_t):
            return 0
        horizon = float(self._pending_t[-1]) - timeout_s
        stale = (self._pending_t < horizon) & (self._pending_t > self.odometry.latest_s)
        count = int(stale.sum())
        if count:
            self._pending_t, self._pending_r = self._pending_t[~stale], self._pending_r[~stale]
            self._pending_flags = self._pending_flags[~stale]
            self.counters.dropped_no_odometry += count
        return count

    # ------------------------------------------------------------------ chainage
    def _chainage(self, d_m: np.ndarray, scale_error: float) -> np.ndarray:
        return self.params.start_chainage_m + d_m / (1.0 + scale_error)

    def _map_and_bin(self, flush: bool = False) -> Dict[str, Bins]:
        """Place the instants the odometry covers on the track, bin them; returns new bins."""
        ready = self._pending_t <= self.odometry.latest_s
        if flush and len(self.odometry.t_s):
            ready[:] = True
        n = int(ready.sum())
        if not n:
            return {}
        t, r, flags = self._pending_t[:n], self._pending_r[:n], self._pending_flags[:n]
        self._pending_t, self._pending_r = self._pending_t[n:], self._pending_r[n:]
        self._pending_flags = self._pending_flags[n:]
        if self.history is not None:
            self.history.add_samples(t, r, flags)
        d, v = self.odometry.at(t)
        for record in self.switches:
            if record.chainage_m is None and record.t_s is not None and \
                    t[0] <= record.t_s <= t[-1]:
                record.chainage_m = float(self._chainage(np.interp(record.t_s, t, d),
                                                         self.scale_error))
        moving = v >= self.params.min_speed_mps
        self.counters.stopped_samples += int((~moving).sum())
        x_raw = self._chainage(d, 0.0)
        start = 0
        while start < n:
            cross = self.scale.crossing_at(x_raw[start:]) if self.calibrating else None
            stop = n if cross is None else start + cross + 1
            part = slice(start, stop)
            if self.stream_output:
                self.binner.add(self._chainage(d[part], self.scale_error), r[part], moving[part],
                                flags[part] | self._calibration_flag())
            if self.calibrating:
                self._calibration(x_raw[part], r[part], moving[part], cross is not None)
            start = stop
        self.odometry.forget_before(self._pending_t[0] if len(self._pending_t) else t[-1])
        if not self.stream_output:
            return {}
        return self.binner.advance(float(self._chainage(d[-1:], self.scale_error)[0]))

    def _calibration_flag(self) -> int:
        """Live, before the odometry scale (or the model) is calibrated: flagged bins."""
        pending = (self.calibrating and not self.scale_history) or self.calibration_pending
        return quality.CALIBRATION if pending else 0

    def _calibration(self, x_raw_m: np.ndarray, r_m: np.ndarray, moving: np.ndarray,
                     window_done: bool) -> None:
        """Feed the calibration; where a window completes, update the scale.

        Offline (no streamed bins) nothing waits for the scale until the end, so the work
        goes to a worker thread, in order (the result is the same), beside the filter.
        """
        if self._calibration_worker is None:
            self._calibrate_part(x_raw_m, r_m, moving, window_done)
        else:
            self._calibration_jobs.append(self._calibration_worker.submit(
                self._calibrate_part, x_raw_m, r_m, moving, window_done))
            while self._calibration_jobs and self._calibration_jobs[0].done():
                self._calibration_jobs.pop(0).result()      # raise what went wrong, if any

    def _calibrate_part(self, x_raw_m, r_m, moving, window_done: bool) -> None:
        self.scale.add(x_raw_m, r_m, moving)
        if window_done:
            estimate = self.scale.calibrate()
            if estimate is not None:
                self.scale_error = estimate
                self.scale_history.append((float(x_raw_m[-1]), float(estimate)))

    # ------------------------------------------------------------------ outputs
    def finish(self) -> Dict[str, Bins]:
        """Flush: everything received is final now (end of a bag)."""
        self._flush_smoother()
        self._flush_equalizer()
        out = self._map_and_bin(flush=True)
        if self._calibration_worker is not None:
            for job in self._calibration_jobs:
                job.result()
            self._calibration_jobs = []
        return merge_bins(out, self.binner.flush()) if self.stream_output else out

    def scale_calibration_status(self) -> Dict[str, object]:
        """Whether the odometry scale was calibrated, and if not, why (for the summary).

        ``status``: ``calibrated`` (``scale_error`` is the estimate), ``off`` (the
        parameter), ``impossible`` (no two instrumented wheels on one rail, > 1 m apart:
        nothing to correlate) or ``no estimate`` (too short, or no window whole); the last
        three leave the odometry as it is (``scale_error`` 0).
        """
        if not self.params.scale_calibration:
            return {'status': 'off', 'reason': 'scale_calibration is false'}
        if not self.scale.active:
            return {'status': 'impossible',
                    'reason': 'it needs two instrumented wheels on one rail more than 1 m '
                              'apart (two wheelsets); the odometry is used as it is'}
        if not self.scale_history:
            return {'status': 'no estimate',
                    'reason': f'no calibration window of {self.params.calibration_window_m:g} '
                              'm was complete on both wheelsets; the odometry is used as it is'}
        return {'status': 'calibrated', 'reason': ''}

    def refined(self, shortest_m: Optional[float] = None) -> Iterator[Dict[str, Bins]]:
        """Offline: bin the whole run again with the final scale (and band), block by block.

        Needs the :class:`History`; the same :class:`ChainageBinner` as the streamed pass, fed
        from disk, so memory stays bounded. ``shortest_m``: the band's short end (default:
        the streamed pass's).
        """
        if self.history is None:
            raise RuntimeError('refined() needs a History')
        taps = self.taps if shortest_m is None else bandpass_taps(
            self.params.bin_m, self.params.longest_wavelength_m, shortest_m)
        binner = self._new_binner(taps, shortest_m)
        odometry = self.history.odometry()
        for t, r, flags, restart in self.history.blocks():
            if restart:
                binner.break_gap()
            d = np.interp(t, odometry[:, 0], odometry[:, 1])
            moving = np.interp(t, odometry[:, 0], odometry[:, 2]) >= self.params.min_speed_mps
            x = self._chainage(d, self.scale_error)
            binner.add(x, r, moving, flags)
            yield binner.advance(float(x[-1]))
        yield binner.flush()
