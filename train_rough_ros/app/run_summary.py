"""The run's summary (``summary.json``): what was processed, how, how fast, what was found."""
from dataclasses import asdict
import json
from pathlib import Path
from typing import Dict

from ..analysis.plausibility import plausibility_warnings
from ..pipeline.sensor_defaults import assumption_lines, completed


def run_summary(bag_dir: Path, vehicle, params, run, stream, outputs, stages,
                startup_s: float, sensor: Dict) -> Dict:
    """Collect the summary of a processed run (``docs/interfaces.md`` lists the keys).

    ``sensor``: where the sensor's values came from (``pipeline.sensor_defaults``).
    """
    est = run.estimator
    duration = run.last_t_s - run.first_t_s
    processing = sum(stages.seconds.values())
    filter_s = stages.seconds.get('filter', processing)
    summary = {
        'bag': str(bag_dir),
        'files': [str(p) for p in stream.files],
        'vehicle': vehicle.name,
        'samples': int(est.counters.samples),
        'sensors': len(vehicle.sensors),
        'duration_s': round(duration, 3),
        'sampling_rate_hz': round(run.fs_hz, 3),
        'processing_s': round(processing, 3),
        'startup_s': round(startup_s, 3),
        'filter_s': round(filter_s, 3),
        'realtime_factor': round(duration / processing, 1) if processing else None,
        'filter_realtime_factor': round(duration / filter_s, 1) if filter_s else None,
        'stages_s': stages.seconds,
        'model': params.model,
        'track': params.track,
        'model_states': int(est.ss.n_states),
        'filter': params.filter,
        'discretization': params.discretization,
        'inputs': [vehicle.wheel_names()[w] for w in est.inputs],
        'rails': sorted(est.rails),
        'identifiable_band_m': [round(outputs.shortest_m, 4), params.longest_wavelength_m],
        'max_speed_mps': outputs.top_speed_mps,
        'odometry_scale_error': est.scale_error,
        'odometry_scale': {**est.scale_calibration_status(), 'error': est.scale_error},
        'odometry_scale_history': [[round(x, 2), s] for x, s in est.scale_history],
        'counters': {**vars(est.counters), **_intake(run.front.counters)},
        'measurement_variance_mps2_sq': est.covariances.r[0],
        'params': params.to_dict(),
        'defects_found': len(outputs.defects),
        'detector': asdict(outputs.detector_params),
        'recovered': stream.recovered,
    }
    summary['sensor'] = completed(sensor, params, run.fs_hz, run.r_from_bag,
                                  est.covariances.r[0])
    summary['assumed_defaults'] = assumed_defaults(summary)
    summary.update(outputs.section_summary())
    summary.update(outputs.quality_summary())
    summary['warnings'] = list(stream.warnings) + plausibility_warnings(
        outputs.levels, outputs.bands, params.track)
    return summary


def assumed_defaults(summary: Dict) -> list:
    """Every value the run assumed rather than took from the user or the data, in words.

    The sensor's delay and noise (:func:`~train_rough_ros.pipeline.sensor_defaults.
    assumption_lines`) and an odometry scale left uncorrected because it could not be found.
    """
    lines = assumption_lines(summary['sensor'], summary.get('max_speed_mps'))
    scale = summary['odometry_scale']
    if scale['status'] in ('impossible', 'no estimate'):
        lines.append(f"odometry scale not calibrated ({scale['status']}): {scale['reason']}")
    return lines


def _intake(counters) -> Dict:
    return {'late_per_sensor': list(counters.late),
            'duplicates': int(sum(counters.duplicates)),
            'received_per_sensor': list(counters.received)}


def write_summary(out_dir: Path, summary: Dict) -> None:
    """Write ``summary.json``."""
    with open(out_dir / 'summary.json', 'w', encoding='utf-8') as stream:
        json.dump(summary, stream, indent=2, default=float)
