"""Offline processing of a bag: the streaming estimator fed from a file, outputs on disk.

Writes ``roughness.csv``, ``summary.json`` and ``roughness.png`` into ``OUT_DIR`` (written to a
temporary folder first and moved in place at the end, so a failed run leaves no output that
looks complete).
"""
from dataclasses import asdict
import json
from pathlib import Path
import shutil
import sys
import time
from typing import Callable, Dict, Optional

import numpy as np

from ..io.bag import imu_topic, read_bag
from ..estimation.dkf import warm_up
from ..errors import UserError
from ..estimation.estimator import Bins, RoughnessEstimator
from ..analysis.defects import (Defect, defect_scores, defect_zones, DetectorParams, detect,
                                read_truth_defects, write_defects_csv)
from ..evaluation.accuracy import compare, evaluation_bands, load_profile_csv, weld_separability
from ..estimation.params import EstimatorParams
from ..analysis.plausibility import plausibility_warnings, worst_band_excess_db
from ..estimation.preprocess import group_samples
from ..analysis.spectra import format_wavelength, section_levels_db
from ..model.vehicle import Vehicle

CHUNK_SAMPLES = 5000           # offline; the node pushes whatever arrived


def load_inputs(bag_dir, vehicle: Vehicle, stamp_tolerance_s: float):
    """Read the bag's sensor topics for ``vehicle``.

    Returns the sample instants (ns), the (n, n_sensors) table of readings (NaN where a sensor
    has no valid sample), the bag's contents and the number of NaN/inf readings dropped.
    """
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    bag = read_bag(bag_dir, imu_topics=None)
    missing = [t for t in topics if t not in bag.imu]
    if not bag.imu:
        raise UserError(f'{bag_dir}: no sensor_msgs/msg/Imu topics in the bag')
    if missing:
        raise UserError(f'{bag_dir}: the vehicle file {vehicle.source} names sensor topic '
                        f'{missing[0]}, which the bag does not have (it has '
                        f"{', '.join(sorted(bag.imu))})")
    if bag.odom is None:
        raise UserError(f'{bag_dir}: no /odom (nav_msgs/msg/Odometry) topic in the bag')
    series = [bag.imu[t] for t in topics]
    finite = [np.isfinite(s.accel_z_mps2) for s in series]
    invalid = int(sum((~f).sum() for f in finite))
    instants, table = group_samples([s.stamp_ns[f] for s, f in zip(series, finite)],
                                    [s.accel_z_mps2[f] for s, f in zip(series, finite)],
                                    int(stamp_tolerance_s * 1e9))
    return instants, table, bag, invalid


def process_bag(bag_dir, vehicle: Vehicle, out_dir, params: EstimatorParams,
                progress: Optional[Callable[[float], None]] = None,
                figure: bool = True, detector_params: Optional[DetectorParams] = None,
                section_m: float = 100.0) -> Dict:
    """Run the estimator over a bag and write the outputs; returns the summary."""
    detector_params = detector_params or DetectorParams()
    # One-time start-up, like the imports: numba loads the compiled filter loop (~0.2 s).
    # Timed apart (startup_s) so that realtime_factor is the processing's throughput.
    t_startup = time.perf_counter()
    warm_up()
    startup_s = time.perf_counter() - t_startup
    t_start = time.perf_counter()
    stages = _Stages()
    bag_dir, out_dir = Path(bag_dir), Path(out_dir)
    instants_ns, table, bag, invalid = load_inputs(bag_dir, vehicle, params.stamp_tolerance_s)
    stages.done('read')
    if len(instants_ns) < 1000:
        raise UserError(f'{bag_dir}: only {len(instants_ns)} samples, too short to process')
    t0_ns = int(instants_ns[0])
    t_s = (instants_ns - t0_ns) * 1e-9
    fs_hz = _rounded_rate_hz(1.0 / float(np.median(np.diff(t_s))))
    variances = [bag.imu[imu_topic(s.name)].variance_mps2_sq for s in vehicle.sensors]
    r_from_bag = float(np.mean(variances)) if all(variances) else None
    odom = bag.odom
    odom_t = (odom.stamp_ns - t0_ns) * 1e-9
    max_speed = float(np.percentile(odom.speed_mps, 99)) if len(odom.speed_mps) else None
    estimator = RoughnessEstimator(vehicle, params, fs_hz, r_mps2_sq=r_from_bag,
                                   max_speed_mps=max_speed, keep_history=True,
                                   stream_output=not params.scale_calibration)
    stages.done('model')
    estimator.push_odometry(odom_t, odom.distance_m, odom.speed_mps)
    estimator.counters.invalid_values += invalid
    streamed = {rail: [] for rail in estimator.rails}
    for start in range(0, len(t_s), CHUNK_SAMPLES):
        stop = min(start + CHUNK_SAMPLES, len(t_s))
        _collect(streamed, estimator.push_imu(t_s[start:stop], table[start:stop]))
        if progress:
            progress(stop / len(t_s))
    _collect(streamed, estimator.finish())
    filter_s = stages.done('filter')            # odometry and axle-box samples through
    final = estimator.rebinned() if params.scale_calibration else {
        rail: Bins(np.concatenate([b.chainage_m for b in parts]),
                   np.concatenate([b.roughness_m for b in parts]))
        for rail, parts in streamed.items()}
    stages.done('rebin')
    tmp = out_dir.with_name(out_dir.name + '.partial')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        grid = write_roughness_csv(tmp / 'roughness.csv', final, params.bin_m)
        stages.done('write')
        # The two rails' detectors are independent and numpy/scipy release the GIL.
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=2) as pool:
            found = pool.map(lambda rail: detect(grid['chainage_m'], grid[f'{rail}_m'], rail,
                                                 estimator.taps, detector_params),
                             sorted(estimator.rails))
        defects = [d for per_rail in found for d in per_rail]
        defects.sort(key=lambda d: d.chainage_m)
        write_defects_csv(tmp / 'defects.csv', defects)
        stages.done('detect')
        duration = float(t_s[-1] - t_s[0])
        processing = time.perf_counter() - t_start    # read, estimate, detect, write
        summary = {
            'bag': str(bag_dir),
            'vehicle': vehicle.name,
            'samples': int(len(t_s)),
            'sensors': len(vehicle.sensors),
            'duration_s': round(duration, 3),
            'sampling_rate_hz': round(fs_hz, 3),
            'processing_s': round(processing, 3),
            'startup_s': round(startup_s, 3),
            'filter_s': round(filter_s, 3),
            'realtime_factor': round(duration / processing, 1),
            'filter_realtime_factor': round(duration / filter_s, 1),
            'stages_s': stages.seconds,
            'model': params.model,
            'track': params.track,
            'model_states': int(estimator.ss.n_states),
            'filter': params.filter,
            'discretization': params.discretization,
            'inputs': [vehicle.wheel_names()[w] for w in estimator.inputs],
            'rails': sorted(estimator.rails),
            'identifiable_band_m': [round(estimator.shortest_m, 4),
                                    params.longest_wavelength_m],
            'odometry_scale_error': estimator.scale_error,
            'odometry_scale_history': [[round(x, 2), s] for x, s in estimator.scale_history],
            'counters': vars(estimator.counters),
            'measurement_variance_mps2_sq': estimator.covariances.r[0],
            'params': params.to_dict(),
            'defects_found': len(defects),
            'detector': asdict(detector_params),
        }
        bridge = defect_zones(grid['chainage_m'], defects)
        bands = evaluation_bands(estimator.shortest_m)
        starts, levels = {}, {}
        for rail in estimator.rails:
            starts[rail], levels[rail] = section_levels_db(
                grid['chainage_m'], grid[f'{rail}_m'], section_m, bands, bridge)
        write_sections_csv(tmp / 'sections.csv', starts, levels, bands)
        with np.errstate(invalid='ignore'):
            exceeding = {rail: int(np.sum(worst_band_excess_db(levels[rail], bands) > 0))
                         for rail in levels}
        summary['sections'] = {'section_m': section_m, 'bands_m': [float(b) for b in bands],
                               'sections_exceeding_iso3095': exceeding}
        summary['warnings'] = plausibility_warnings(levels, bands, params.track)
        truth_dir = bag_dir / 'truth'
        if (truth_dir / 'contact_roughness.csv').is_file():
            truth = load_profile_csv(truth_dir / 'contact_roughness.csv')
            true_defects = read_truth_defects(truth_dir / 'defects.csv')
            # The random roughness's spectrum is judged with every defect bridged, found or
            # not: a squat the detector missed would otherwise stand in both profiles.
            known = bridge | defect_zones(grid['chainage_m'], [
                Defect(d['chainage_m'], d['rail'], d['kind'], d['depth_m'], d['length_m'], 1.0)
                for d in true_defects])
            summary['accuracy'] = compare(grid, truth, estimator.shortest_m,
                                          params.longest_wavelength_m, exclude=known)
            welds = [d for d in true_defects if d['kind'] == 'weld']
            summary['defect_accuracy'] = defect_scores(
                defects, true_defects, float(grid['chainage_m'][-1] - grid['chainage_m'][0]),
                min_squat_length_m=2 * max_speed / fs_hz if max_speed else 0.0,
                weld_separability=weld_separability(truth, welds, estimator.shortest_m,
                                                    params.longest_wavelength_m))
        if figure:
            from .figures import roughness_figure, sections_figure
            roughness_figure(grid, tmp / 'roughness.png', summary,
                             truth_dir if truth_dir.is_dir() else None,
                             detected=[asdict(d) for d in defects])
            sections_figure(starts, levels, bands, tmp / 'sections.png')
        summary['total_s'] = round(time.perf_counter() - t_start, 3)
        with open(tmp / 'summary.json', 'w', encoding='utf-8') as stream:
            json.dump(summary, stream, indent=2, default=float)
        if figure:
            from .report import write_report
            write_report(tmp)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    skipped = estimator.counters.invalid_values
    if skipped:
        print(f'process: skipped {skipped} NaN/inf sensor values', file=sys.stderr)
    return summary


def _rounded_rate_hz(fs_hz: float) -> float:
    """Round the sampling rate to 9 digits: 1 kHz in ns stamps gives 999.9999999999998 or 1000.

    One value for one rate keeps the cache of
    :func:`~train_rough_ros.estimation.estimator.filter_model` useful.
    """
    return float(f'{fs_hz:.9g}') if fs_hz > 0 else fs_hz


class _Stages:
    """Wall time of each stage of :func:`process_bag` (``summary.json: stages_s``)."""

    def __init__(self):
        self.seconds: Dict[str, float] = {}
        self._last = time.perf_counter()

    def done(self, name: str) -> float:
        """End stage ``name`` now; returns its duration (s)."""
        now = time.perf_counter()
        elapsed, self._last = now - self._last, now
        self.seconds[name] = round(elapsed, 4)
        return elapsed


def _collect(streamed, bins: Dict[str, Bins]) -> None:
    for rail, b in bins.items():
        streamed[rail].append(b)


def write_roughness_csv(path: Path, bins: Dict[str, Bins], bin_m: float) -> Dict:
    """Write both rails on one uniform grid (empty cell where a rail has no value)."""
    starts = [b.chainage_m[0] for b in bins.values() if len(b.chainage_m)]
    stops = [b.chainage_m[-1] for b in bins.values() if len(b.chainage_m)]
    if not starts:
        raise UserError('no roughness could be estimated (is the train moving?)')
    first = min(starts)
    n = int(round((max(stops) - first) / bin_m)) + 1
    grid = {'chainage_m': first + bin_m * np.arange(n)}
    for rail in ('left', 'right'):
        column = np.full(n, np.nan)
        if rail in bins and len(bins[rail].chainage_m):
            index = np.round((bins[rail].chainage_m - first) / bin_m).astype(int)
            column[index] = bins[rail].roughness_m
        grid[f'{rail}_m'] = column
    # One format over all values: ~2.5x faster than np.savetxt's row-by-row loop.
    values = np.column_stack([grid['chainage_m'], grid['left_m'], grid['right_m']])
    text = ('%.3f,%.4e,%.4e\n' * n) % tuple(values.ravel().tolist())
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('chainage_m,left_m,right_m\n')
        stream.write(text.replace('nan', ''))                # empty cell: rail not estimated
    return grid


def write_sections_csv(path: Path, starts: Dict, levels: Dict, bands: np.ndarray) -> None:
    """Section levels: ``section_start_m,rail,L_<band>...,max_excess_db`` (dB re 1 um)."""
    names = [f"L_{format_wavelength(b).replace(' ', '')}_db" for b in bands]
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(','.join(['section_start_m', 'rail'] + names + ['max_excess_db']) + '\n')
        for rail in sorted(levels):
            excesses = worst_band_excess_db(levels[rail], bands)
            for x0, row, excess in zip(starts[rail], levels[rail], excesses):
                cells = ['' if not np.isfinite(v) else f'{v:.2f}' for v in row]
                tail = '' if not np.isfinite(excess) else f'{excess:.2f}'
                stream.write(','.join([f'{x0:.1f}', rail] + cells + [tail]) + '\n')
