"""The live model calibration: a calibration file applied, or ``auto`` fitted as the train runs.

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
from dataclasses import dataclass, replace
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from ..estimation.estimator import FilterModel
from ..estimation.model_calibration import calibrate, CalibrationResult, fit_band_hz
from ..estimation.params import EstimatorParams
from ..estimation.spectral import groups_by_wheelset, SegmentCollector, trimmed_cross_spectra
from ..io.yamlio import load_yaml
from ..model.adjustable import calibrated_values
from ..model.linear import Track
from ..model.vehicle import Vehicle

AUTO_FIRST_M = 500.0           # calibration: auto fits first on this much usable data
AUTO_EVERY_M = 2000.0          # then again after each further 2 km of usable data
AUTO_WINDOW_M = 1000.0         # on the last ~1 km
AUTO_APPLY_DELAY_S = 15.0      # a fit applies this much data time after its data end
REFIT_GAIN = 0.8               # a re-fit is taken below this x the scatter of the model in use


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
                 settings: AutoSettings = AutoSettings(), cutoff_hz: Optional[float] = None):
        self.cutoff_hz = cutoff_hz           # the sensors' anti-alias cut-off (fit_band_hz)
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
        self.collector = SegmentCollector(self.n_sensors, self.fs_hz,
                                          fit_band_hz(self.fs_hz, self.cutoff_hz))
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
