"""``train-rough tune``: choose the input noise ``Q_p`` by the L-curve, as the seed study did.

For each ``Q_p`` on a log grid the steady-state DKF runs over the bag's samples; the L-curve
plots the residual norm ``||y - C x - D p||`` (how well the data are explained) against the
roughness norm ``||r||`` of the band-passed estimate (how large the solution is). Small
``Q_p`` over-smooths (large residual), large ``Q_p`` fits noise (large roughness). Here the
band-limiting removes the noise the filter fits at large ``Q_p`` (it lies above
``BAND_FRACTION_OF_FS`` = 0.32 fs, lower under a lower anti-alias cut-off: ``band_rate_hz``,
where the model ends), so past the corner the curve is
flat: the roughness has converged. The corner (largest
curvature in log-log coordinates) is reported; the proposal is the smallest ``Q_p`` whose
roughness norm is within 1 % of the plateau, i.e. just past the corner.
"""
from dataclasses import replace
from pathlib import Path
from typing import Callable, Dict, Optional

import numpy as np
from scipy import signal

from ..errors import UserError
from ..estimation.estimator import RoughnessEstimator
from ..estimation.frontend import FrontEnd
from ..estimation.params import EstimatorParams
from ..estimation.preprocess import BiasRemover
from ..io.bag import imu_topic
from ..model.discretize import BAND_FRACTION_OF_FS, band_rate_hz
from ..pipeline.sensor_defaults import for_recording
from ..model.vehicle import Vehicle
from .process import open_recording


def l_curve(bag_dir, vehicle: Vehicle, params: EstimatorParams, q_p_values=None,
            max_samples: int = 30000,
            progress: Optional[Callable[[float], None]] = None) -> Dict:
    """Residual and roughness norms over ``q_p_values``; returns them and the corner."""
    q_p_values = np.geomspace(1e-15, 1e-8, 15) if q_p_values is None else np.asarray(q_p_values)
    params, _ = for_recording(params, bag_dir)     # the sensor's cut-off and noise, as process
    t_s, table, speed = _complete_samples(Path(bag_dir), vehicle, params, max_samples)
    fs_hz = 1.0 / float(np.median(np.diff(t_s)))
    y = BiasRemover(table.shape[1], params.bias_time_constant_s, fs_hz).apply(table)
    skip = int(2 * fs_hz)           # start-up of bias removal and filter
    band = [max(speed / params.longest_wavelength_m, 0.5),
            BAND_FRACTION_OF_FS * band_rate_hz(fs_hz, params.anti_alias_cutoff_hz)]
    sos = signal.butter(4, band, 'bandpass', fs=fs_hz, output='sos')
    residual, roughness = [], []
    for i, q_p in enumerate(q_p_values):
        estimator = RoughnessEstimator(vehicle, replace(params, q_p_m2=float(q_p),
                                                        filter='steady_state'),
                                       fs_hz, r_mps2_sq=params.default_r_mps2_sq,
                                       max_speed_mps=speed)
        r, e = estimator.filter.run_with_residuals(y)
        residual.append(float(np.sqrt(np.mean(e[skip:] ** 2))))
        roughness.append(float(np.sqrt(np.mean(signal.sosfiltfilt(sos, r, axis=0)[skip:] ** 2))))
        if progress:
            progress((i + 1) / len(q_p_values))
    x, yv = np.log10(residual), np.log10(roughness)
    curvature = _curvature(x, yv)
    corner = int(np.nanargmax(curvature))
    plateau = max(roughness)
    proposal = next(i for i, r in enumerate(roughness) if r >= 0.99 * plateau)
    return {'q_p_m2': [float(q) for q in q_p_values], 'residual_rms_mps2': residual,
            'roughness_rms_m': roughness, 'curvature': [float(c) for c in curvature],
            'corner_q_p_m2': float(q_p_values[corner]), 'corner_index': corner,
            'proposed_q_p_m2': float(q_p_values[proposal]), 'proposed_index': proposal}


def _complete_samples(bag_dir: Path, vehicle: Vehicle, params: EstimatorParams,
                      max_samples: int):
    """Read the first ``max_samples`` complete instants through the streaming front end.

    Returns their times (s), readings (n, n_sensors) and the median odometry speed (m/s,
    20 if the recording has none so far); reading stops once enough are in.
    """
    stream = open_recording(bag_dir, vehicle)
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    front = FrontEnd(len(topics), params.stamp_tolerance_s)
    times, tables, speeds, count = [], [], [], 0
    for batch in stream.batches():
        for i, topic in enumerate(topics):
            block = batch.imu.get(topic)
            if block is not None and len(block.stamp_ns):
                front.add_imu(i, block.stamp_ns, block.accel_z_mps2)
        if batch.odom is not None and len(batch.odom.stamp_ns):
            front.add_odometry(batch.odom.stamp_ns, batch.odom.distance_m, batch.odom.speed_mps)
            speeds.append(np.asarray(batch.odom.speed_mps, dtype=float))
        count += _keep_complete(front.take(), times, tables)
        if count >= max_samples:
            break
    else:
        _keep_complete(front.take(flush=True), times, tables)
    if sum(len(t) for t in times) < 2:
        raise UserError(f'{bag_dir}: too few complete sample instants for the L-curve')
    speed = float(np.median(np.concatenate(speeds))) if speeds else 20.0
    return (np.concatenate(times)[:max_samples], np.vstack(tables)[:max_samples], speed)


def _keep_complete(taken, times: list, tables: list) -> int:
    """Append the instants every sensor has a sample of; return how many."""
    complete = np.all(np.isfinite(taken.accel_mps2), axis=1)
    times.append(taken.t_s[complete])
    tables.append(taken.accel_mps2[complete])
    return int(complete.sum())


def _curvature(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Curvature of the parametric curve (x(t), y(t)) at each point (ends NaN)."""
    dx, dy = np.gradient(x), np.gradient(y)
    ddx, ddy = np.gradient(dx), np.gradient(dy)
    with np.errstate(invalid='ignore', divide='ignore'):
        k = (dx * ddy - dy * ddx) / (dx ** 2 + dy ** 2) ** 1.5
    k[[0, -1]] = np.nan
    return np.abs(k)


def l_curve_figure(result: Dict, path: Path) -> Path:
    """Plot the L-curve with the proposed corner."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.loglog(result['residual_rms_mps2'], np.array(result['roughness_rms_m']) * 1e6, 'o-')
    for q, x, y in zip(result['q_p_m2'], result['residual_rms_mps2'], result['roughness_rms_m']):
        ax.annotate(f'{q:.0e}', (x, y * 1e6), fontsize=7, xytext=(4, 2),
                    textcoords='offset points')
    c = result['corner_index']
    ax.loglog(result['residual_rms_mps2'][c], result['roughness_rms_m'][c] * 1e6, 'ks', ms=9,
              mfc='none', label=f"corner (max curvature) Q_p = {result['corner_q_p_m2']:.0e}")
    c = result['proposed_index']
    ax.loglog(result['residual_rms_mps2'][c], result['roughness_rms_m'][c] * 1e6, 'r*', ms=14,
              label=f"proposed Q_p = {result['proposed_q_p_m2']:.0e} m^2 (plateau reached)")
    ax.set_xlabel('residual rms ||y - C x - D p|| (m/s^2)')
    ax.set_ylabel('band-passed roughness rms (um)')
    ax.set_title('L-curve over the input noise Q_p')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
