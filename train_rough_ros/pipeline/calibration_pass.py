"""The self-calibration's pass over a recording: its first metres' spectra, then the fit.

The recording's batches go through the same :class:`~train_rough_ros.estimation.frontend.
FrontEnd` as the filter's pass, into a :class:`~train_rough_ros.estimation.spectral.
SegmentCollector`, until ``length_m`` of usable segments are in (or the recording ends); the
cross-spectra are then fitted (:func:`~train_rough_ros.estimation.model_calibration.
calibrate`). Reading stops there: on a long recording the calibration costs its first
kilometre, not the whole file.
"""
from typing import Callable, Optional, Set, Tuple

import numpy as np

from ..estimation.frontend import FrontEnd
from ..estimation.model_calibration import (calibrate, CalibrationResult, fit_band_hz,
                                            MIN_SEGMENTS)
from ..estimation.params import EstimatorParams
from ..estimation.spectral import (groups_by_wheelset, SegmentCollector,
                                   trimmed_cross_spectra)
from ..estimation.track_change import differs, TrackChangeMonitor
from ..io.bag import imu_topic
from ..io.mcap_stream import coalesced
from ..model.linear import Track
from ..model.vehicle import Vehicle
from .offline import given_variance, rounded_rate_hz, sensor_blocks, WARM_UP_INSTANTS

CALIBRATION_LENGTH_M = 1000.0     # the data the offline calibration uses (from the start)


def collect_segments(stream, vehicle: Vehicle, params: EstimatorParams,
                     length_m: float = CALIBRATION_LENGTH_M,
                     progress: Optional[Callable[[float], None]] = None) -> SegmentCollector:
    """Read the recording until ``length_m`` of usable segments are collected."""
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    front = FrontEnd(len(topics), params.stamp_tolerance_s)
    collector: Optional[SegmentCollector] = None
    waiting, variances = [], [0.0] * len(topics)
    for batch in coalesced(stream.batches(), 4):
        for i, block in sensor_blocks(batch, topics):
            front.add_imu(i, block.stamp_ns, block.accel_z_mps2)
            variances[i] = variances[i] or given_variance(block)
        if batch.odom is not None and len(batch.odom.stamp_ns):
            front.add_odometry(batch.odom.stamp_ns, batch.odom.distance_m,
                               batch.odom.speed_mps)
        taken = front.take()
        if collector is None:
            waiting.append(taken)
            collector = _build(waiting, len(topics), params.anti_alias_cutoff_hz)
            if collector is None:
                continue
        else:
            collector.push(taken.t_s, taken.accel_mps2, taken.odometry)
        if progress:
            progress(min(collector.distance_m() / length_m, 1.0))
        if collector.distance_m() >= length_m:
            break
    else:
        taken = front.take(flush=True)
        if collector is None:
            waiting.append(taken)
            collector = _build(waiting, len(topics), params.anti_alias_cutoff_hz, force=True)
        elif len(taken.t_s):
            collector.push(taken.t_s, taken.accel_mps2, taken.odometry)
    if collector is None:
        collector = SegmentCollector(len(topics), 1000.0, fit_band_hz(1000.0))
    collector.finish()
    # The measurement noise as the estimator takes it: given, else the bag's, else the default.
    known = all(v > 0 for v in variances)
    collector.noise_variance_mps2_sq = (params.r_mps2_sq or (
        float(np.mean(variances)) if known else params.default_r_mps2_sq))
    return collector


def _build(waiting, n_sensors: int, cutoff_hz: Optional[float],
           force: bool = False) -> Optional[SegmentCollector]:
    """Make the collector once the sampling rate is known, and give it what waited."""
    t_s = np.concatenate([w.t_s for w in waiting])
    if len(t_s) < (2 if force else WARM_UP_INSTANTS):
        return None
    fs_hz = rounded_rate_hz(1.0 / float(np.median(np.diff(t_s))))
    collector = SegmentCollector(n_sensors, fs_hz, fit_band_hz(fs_hz, cutoff_hz))
    for w in waiting:
        collector.push(w.t_s, w.accel_mps2, w.odometry)
    return collector


def recording_spectra(stream, vehicle: Vehicle, params: EstimatorParams, length_m: float,
                      progress: Optional[Callable[[float], None]] = None):
    """Collect the first ``length_m``'s segments; each wheelset's trimmed cross-spectra.

    Returns the collector, the sensor groups (by wheelset), the spectra and the sensors' noise
    PSD ``2 R / fs`` ((m/s^2)^2/Hz): what the calibration and the model check judge.
    """
    collector = collect_segments(stream, vehicle, params, length_m, progress)
    groups = list(groups_by_wheelset([s.wheelset for s in vehicle.sensors]).values())
    spectra = trimmed_cross_spectra(collector.segments, groups, collector.fs_hz,
                                    collector.window_power)
    return collector, groups, spectra, 2.0 * collector.noise_variance_mps2_sq / collector.fs_hz


def calibrate_recording(stream, vehicle: Vehicle, track: Optional[Track],
                        params: EstimatorParams, *, length_m: float = CALIBRATION_LENGTH_M,
                        track_choice: str = 'auto',
                        progress: Optional[Callable[[float], None]] = None
                        ) -> CalibrationResult:
    """Collect the first ``length_m`` of the recording and fit the model to it."""
    collector, groups, spectra, noise_psd = recording_spectra(stream, vehicle, params,
                                                              length_m, progress)
    result = calibrate(spectra, collector.f_hz, vehicle, track, track_choice=track_choice,
                       noise_psd=noise_psd)
    other = _other_track(collector, result) if result.applied else set()
    if other and len(collector.segments) - len(other) / len(groups) >= MIN_SEGMENTS:
        # A bridge, slab or soft stretch in the data distorts the fit of the line's track:
        # fit again without the windows the first fit says are on other track.
        spectra = trimmed_cross_spectra(collector.segments, groups, collector.fs_hz,
                                        collector.window_power, exclude=other)
        result = calibrate(spectra, collector.f_hz, vehicle, track, track_choice=track_choice,
                           noise_psd=noise_psd)
        result.warnings.append(
            f'calibration: {len(other)} of {len(collector.segments) * len(groups)} wheelset '
            'windows left out: their track differs from the rest')
    result.distance_m = collector.distance_m()
    result.fs_hz = collector.fs_hz
    return result


def _other_track(collector: SegmentCollector, result: CalibrationResult) -> Set[Tuple[int, int]]:
    """``(segment, group)`` pairs whose track differs from the fitted one (:mod:`track_change`)."""
    monitor = TrackChangeMonitor(result.vehicle, result.track, collector.fs_hz,
                                 result.criterion.reference_cubics(result.vehicle, result.track),
                                 collector.f_band_hz,
                                 segment_samples=collector.n)
    out = set()
    for i, segment in enumerate(collector.segments):
        for g, fit in enumerate(monitor.window_fits(segment)):
            if differs(fit.misfit):
                out.add((i, g))
    return out
