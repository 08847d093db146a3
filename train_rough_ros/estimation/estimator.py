"""The streaming roughness estimator: samples in, finished roughness bins out.

One object serves offline processing, the live node and the benchmarks: push odometry and
axle-box samples in any chunking, get back the bins of fused roughness that became final.

    Imu rows ──► bias removal ──► DKF (Tustin model) ──► r_j(t) per wheel
    Odometry ──► chainage x_j(t) = x0 + d(t - delay)/(1 + s) + o_j  (s: calibrated scale)
                       └──► per-wheel grid ──► fusion per rail ──► FIR band-pass ──► bins
"""
from dataclasses import dataclass
from functools import lru_cache
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy import signal

from ..model import linear as mdl
from .chainage import OdometryBuffer, ScaleCalibrator
from ..model.discretize import discrete_model
from .dkf import Covariances, DualKalmanFilter, SteadyStateDKF
from .params import EstimatorParams
from .preprocess import BiasRemover
from .binning import apply_bandpass, bandpass_taps, RailFuser, rails_of_wheels, WheelGrid
from ..model.track_file import load_track
from ..model.vehicle import Vehicle


@dataclass
class Bins:
    """Finished bins of one rail: chainage (m) and band-limited roughness (m)."""

    chainage_m: np.ndarray
    roughness_m: np.ndarray


@dataclass
class Counters:
    """What the estimator has seen and done (for summaries and diagnostics)."""

    samples: int = 0
    missing_values: int = 0      # a sensor absent from an instant
    invalid_values: int = 0      # NaN / inf readings
    late_samples: int = 0        # not newer than what came before
    resets: int = 0              # gaps that restarted the filter
    stopped_samples: int = 0     # below min_speed: nothing binned


def shortest_wavelength_m(params: EstimatorParams, fs_hz: float,
                          max_speed_mps: Optional[float]) -> float:
    """Short end of the identifiable band: ``v_max / (0.32 fs)`` unless set.

    ``2 v / fs`` is the Nyquist wavelength. Above 0.32 fs the sensors' anti-alias filter
    (-3 dB at 0.4 fs) and the axle-box-on-bearing modes above Nyquist make the model unreliable
    (``discretize.prewarped_model``), so the band ends there: 6.25 cm at 20 m/s and 1 kHz.
    """
    if params.shortest_wavelength_m:
        return params.shortest_wavelength_m
    speed = params.max_speed_mps or max_speed_mps
    if not speed:
        raise ValueError('max_speed_mps is needed to set the identifiable band')
    return max(speed / (0.32 * fs_hz), 3 * params.bin_m)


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
    ss = discrete_model(linear, fs_hz, discretization, list(inputs))
    for matrix in (ss.A, ss.B, ss.C, ss.D):
        matrix.setflags(write=False)        # shared by every estimator that asks for it
    return linear, ss


class RoughnessEstimator:
    """Streaming DKF roughness estimation for one vehicle (see module docstring)."""

    def __init__(self, vehicle: Vehicle, params: EstimatorParams, fs_hz: float,
                 r_mps2_sq: Optional[float] = None, max_speed_mps: Optional[float] = None,
                 keep_history: bool = False, stream_output: bool = True):
        self.vehicle, self.params, self.fs_hz = vehicle, params, fs_hz
        self.inputs = [s.axle_box_index for s in vehicle.sensors]
        self.linear_model, self.ss = filter_model(vehicle, params.model, fs_hz,
                                                  params.discretization, tuple(self.inputs),
                                                  load_track(params.track))
        r = params.r_mps2_sq or r_mps2_sq or params.default_r_mps2_sq
        self.covariances = Covariances(q_p=np.full(len(self.inputs), params.q_p_m2),
                                       q_x=params.q_x, r=np.full(len(vehicle.sensors), r))
        self.filter = self._new_filter()
        steady = SteadyStateDKF(self.ss, self.covariances) if params.filter == 'time_varying' \
            else self.filter
        variance = steady.input_variance
        self.bias = BiasRemover(len(vehicle.sensors), params.bias_time_constant_s, fs_hz)
        # The random-walk input drifts by millimetres below ~2 Hz (ESTIMATION_NOTES.md); a
        # causal high-pass takes it out before the spatial band-pass, whose stop band
        # (-60 dB) would otherwise leak it at the level of the roughness itself.
        self._drift_sos = signal.butter(2, params.drift_highpass_hz, 'highpass', fs=fs_hz,
                                        output='sos')
        self._drift_zi = np.zeros((self._drift_sos.shape[0], 2, len(self.inputs)))
        self.odometry = OdometryBuffer(params.chainage_source)
        offsets = np.repeat(np.asarray(vehicle.wheelset_offsets_m), 2)
        self.offsets = {w: float(offsets[w]) for w in self.inputs}
        self.rails = rails_of_wheels(self.inputs)
        self.shortest_m = shortest_wavelength_m(params, fs_hz, max_speed_mps)
        self.taps = bandpass_taps(params.bin_m, params.longest_wavelength_m, self.shortest_m)
        self.origin_m = params.start_chainage_m + min(offsets) - 1.0
        weights = {w: 1.0 / variance[i] for i, w in enumerate(self.inputs)}
        self._weights = weights
        self.grids = {w: WheelGrid(params.bin_m, self.origin_m, params.max_gap_m)
                      for w in self.inputs}
        self.fusers = {rail: RailFuser(ws, weights, params.bin_m, self.origin_m, self.taps)
                       for rail, ws in self.rails.items()}
        self.scale_error = 0.0
        self.scale_history: List[tuple] = []     # (reference chainage m, estimate) per update
        self.calibrator = ScaleCalibrator(self.offsets, {w: 'left' if w % 2 == 0 else 'right'
                                                         for w in self.inputs}, params.bin_m)
        self._calib = {w: _GrowingGrid() for w in self.inputs}
        self._calib_grids = {w: WheelGrid(params.bin_m, self.origin_m, params.max_gap_m)
                             for w in self.inputs}
        self._calib_done_m = params.start_chainage_m + max(offsets) - min(offsets)
        self.counters = Counters()
        self._pending_t = np.zeros(0)
        self._pending_r = np.zeros((0, len(self.inputs)))
        self._last_t: Optional[float] = None
        self.keep_history = keep_history
        # Offline runs that re-bin the whole history at the end need no streamed bins.
        self.stream_output = stream_output
        self._history: List[np.ndarray] = []
        self._history_t: List[np.ndarray] = []

    # ------------------------------------------------------------------ inputs
    def _new_filter(self):
        if self.params.filter == 'time_varying':
            return DualKalmanFilter(self.ss, self.covariances, p0_var=1e-8)
        # After a gap the error left in the filter decays with the 1 Hz drift high-pass
        # (tau ~0.16 s): 1.5 s brings a 20 mm disturbance below 2 um.
        return SteadyStateDKF(self.ss, self.covariances, recover=int(1.5 * self.fs_hz))

    def push_odometry(self, t_s, distance_m, speed_mps) -> None:
        """Odometry samples: stamps (s), distance travelled (m), speed (m/s)."""
        self.counters.late_samples += self.odometry.push(np.atleast_1d(t_s),
                                                         np.atleast_1d(distance_m),
                                                         np.atleast_1d(speed_mps))

    def push_imu(self, t_s: np.ndarray, accel_mps2: np.ndarray) -> Dict[str, Bins]:
        """Axle-box samples: instants (n,) in s, specific force (n, n_sensors), NaN = missing.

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
        nan_like = np.isnan(accel)
        self.counters.invalid_values += int(invalid.sum())
        self.counters.missing_values += int(nan_like.sum())
        accel[invalid] = np.nan
        self.counters.samples += len(t_s)
        # A gap in all sensors restarts the filter: its state no longer fits the data.
        gaps = np.diff(np.concatenate([[t_s[0] if self._last_t is None else self._last_t],
                                       t_s])) > self.params.gap_reset_s
        out: Dict[str, Bins] = {}
        starts = list(np.flatnonzero(gaps)) + [len(t_s)]
        begin = 0
        for stop in starts:
            if stop > begin:
                self._filter_chunk(t_s[begin:stop], accel[begin:stop])
            if stop < len(t_s):
                self._reset()
            begin = stop
        self._last_t = float(t_s[-1])
        return self._map_and_bin(out)

    def _filter_chunk(self, t_s: np.ndarray, accel: np.ndarray) -> None:
        y = self.bias.apply(accel)
        if isinstance(self.filter, SteadyStateDKF):
            # Keep the drift high-pass fed with the filter's values through a gap (a switch
            # to zeros and back would leave a step); blank the result instead.
            raw = self.filter.run(y, blank=False)
            unknown = self.filter.last_unknown.copy()
        else:
            raw = self.filter.run(y)
            unknown = ~np.isfinite(raw)
        if unknown.any():
            # The gap also disturbs the other wheel of the same wheelset (they share its
            # bounce and roll): leave both out meanwhile.
            for i, w in enumerate(self.inputs):
                partner = self.inputs.index(w ^ 1) if (w ^ 1) in self.inputs else None
                if partner is not None:
                    unknown[:, partner] |= unknown[:, i]
        r, self._drift_zi = signal.sosfilt(self._drift_sos, np.where(np.isfinite(raw), raw, 0.0),
                                           axis=0, zi=self._drift_zi)
        r[unknown] = np.nan
        self._pending_t = np.concatenate([self._pending_t, t_s - self.params.sensor_delay_s])
        self._pending_r = np.vstack([self._pending_r, r])

    def _reset(self) -> None:
        self.counters.resets += 1
        self.filter = self._new_filter()
        self._drift_zi[:] = 0.0
        self._map_and_bin({})
        for grid in list(self.grids.values()) + list(self._calib_grids.values()):
            grid.break_gap()

    # ------------------------------------------------------------------ chainage
    def _chainage(self, d_m: np.ndarray, scale_error: float) -> np.ndarray:
        return self.params.start_chainage_m + d_m / (1.0 + scale_error)

    def _map_and_bin(self, out: Dict[str, Bins], flush: bool = False) -> Dict[str, Bins]:
        ready = self._pending_t <= self.odometry.latest_s
        if flush and len(self.odometry.t_s):
            ready[:] = True
        n = int(ready.sum())
        if n:
            t, r = self._pending_t[:n], self._pending_r[:n]
            self._pending_t, self._pending_r = self._pending_t[n:], self._pending_r[n:]
            if self.keep_history:
                self._history_t.append(t)
                self._history.append(r)
            d, v = self.odometry.at(t)
            moving = v >= self.params.min_speed_mps
            self.counters.stopped_samples += int((~moving).sum())
            x_ref = self._chainage(d, self.scale_error)
            x_raw = self._chainage(d, 0.0)
            passes = ((self.grids, x_ref, self._add_fused),) if self.stream_output else ()
            if self.params.scale_calibration:
                passes += ((self._calib_grids, x_raw, self._add_calib),)
            for i, w in enumerate(self.inputs):
                for grids, x, sink in passes:
                    for a, b in _runs(moving):
                        first, values = grids[w].add(x[a:b] + self.offsets[w], r[a:b, i])
                        sink(w, first, values)
            self._calibrate(x_raw[-1])
            latest_ref = x_ref[-1]
        elif not flush:
            return out
        else:
            latest_ref = None
        for rail, fuser in (self.fusers.items() if self.stream_output else ()):
            if latest_ref is None:
                final_bin = fuser.raw_final if fuser.raw_final is not None else 0
            else:
                trailing = latest_ref + min(self.offsets[w] for w in self.rails[rail])
                final_bin = int(np.floor((trailing - self.origin_m) / self.params.bin_m)) - 1
            x, values = fuser.advance(final_bin, flush=flush)
            if len(x):
                out[rail] = Bins(x, values)
        self.odometry.forget_before(self._pending_t[0] if len(self._pending_t) and
                                    not self.keep_history else -np.inf)
        return out

    def _add_fused(self, wheel: int, first: int, values: np.ndarray) -> None:
        rail = 'left' if wheel % 2 == 0 else 'right'
        self.fusers[rail].add(wheel, first, values)

    def _add_calib(self, wheel: int, first: int, values: np.ndarray) -> None:
        if self.params.scale_calibration:
            self._calib[wheel].put(first, values)

    def _calibrate(self, x_raw_latest: float) -> None:
        """Every ``calibration_window_m`` of track seen by all wheels, update the scale."""
        if not self.params.scale_calibration or not self.calibrator.pairs:
            return
        window = self.params.calibration_window_m
        trailing = x_raw_latest + min(self.offsets.values())
        if trailing - self._calib_done_m < window:
            return
        lo = int(np.floor((self._calib_done_m - self.origin_m) / self.params.bin_m))
        hi = int(np.floor((trailing - self.origin_m) / self.params.bin_m))
        margin = len(self.taps) // 2
        wheels = list(self._calib)
        segments = np.array([self._calib[w].get(lo - margin, hi + margin) for w in wheels])
        filtered = apply_bandpass(segments, self.taps)[:, margin:-margin]   # all in one go
        estimate = self.calibrator.update(dict(zip(wheels, filtered)))
        if estimate is not None:
            self.scale_error = estimate
            self.scale_history.append((float(x_raw_latest), float(estimate)))
        self._calib_done_m = trailing
        for grid in self._calib.values():
            grid.drop_before(lo - margin)

    # ------------------------------------------------------------------ outputs
    def finish(self) -> Dict[str, Bins]:
        """Flush: everything received is final now (end of a bag)."""
        return self._map_and_bin({}, flush=True)

    def rebinned(self) -> Dict[str, Bins]:
        """Offline only: the whole run binned again with the final scale estimate."""
        if not self.keep_history:
            raise RuntimeError('rebinned() needs keep_history=True')
        t = np.concatenate(self._history_t) if self._history_t else np.zeros(0)
        r = np.vstack(self._history) if self._history else np.zeros((0, len(self.inputs)))
        d, v = self.odometry.at(t)
        moving = v >= self.params.min_speed_mps
        x_ref = self._chainage(d, self.scale_error)
        fusers = {rail: RailFuser(ws, self._weights, self.params.bin_m, self.origin_m,
                                  self.taps) for rail, ws in self.rails.items()}
        for i, w in enumerate(self.inputs):
            grid = WheelGrid(self.params.bin_m, self.origin_m, self.params.max_gap_m)
            rail = 'left' if w % 2 == 0 else 'right'
            for a, b in _runs(moving):
                grid.break_gap()
                first, values = grid.add(x_ref[a:b] + self.offsets[w], r[a:b, i])
                fusers[rail].add(w, first, values)
        out = {}
        for rail, fuser in fusers.items():
            final = fuser.end if fuser.end is not None else 0
            x, values = fuser.advance(final, flush=True)
            out[rail] = Bins(x, values)
        return out

    def identifiable_band_m(self):
        """(shortest, longest) wavelength of the output, m."""
        return self.shortest_m, self.params.longest_wavelength_m


class _GrowingGrid:
    """A NaN-initialised array over bin indices that grows forward and forgets the past."""

    def __init__(self):
        self.base = None
        self.values = np.zeros(0)

    def put(self, first: int, values: np.ndarray) -> None:
        if not len(values):
            return
        if self.base is None:
            self.base = first
        stop = first + len(values) - self.base
        if stop > len(self.values):
            self.values = np.concatenate([self.values, np.full(stop - len(self.values),
                                                               np.nan)])
        start = first - self.base
        if start < 0:
            values, start = values[-start:], 0
        self.values[start:start + len(values)] = values

    def get(self, lo: int, hi: int) -> np.ndarray:
        out = np.full(hi - lo, np.nan)
        if self.base is None:
            return out
        a, b = max(lo, self.base), min(hi, self.base + len(self.values))
        if b > a:
            out[a - lo:b - lo] = self.values[a - self.base:b - self.base]
        return out

    def drop_before(self, index: int) -> None:
        if self.base is not None and index > self.base:
            cut = min(index - self.base, len(self.values))
            self.values = self.values[cut:]
            self.base += cut


def _runs(mask: np.ndarray):
    """(start, stop) of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
