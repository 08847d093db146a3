"""Offline processing of a recording: stream it through the estimator, write the outputs.

1. :func:`~train_rough_ros.pipeline.offline.first_pass`: the recording, chunk by chunk in
   log-time order, through the node's front end and estimator; each instant's per-wheel
   roughness to a scratch file.
2. The refinement: the run binned again from that file with the final odometry scale and the
   band of the run's top speed (:meth:`~train_rough_ros.estimation.estimator.
   RoughnessEstimator.refined`, the node's binning code), block by block into the outputs
   (:class:`~train_rough_ros.app.outputs.RunOutputs`: roughness.csv, defects, sections,
   the overview for the figures), each a streaming consumer.
3. summary.json, figures, report; with a simulator's ``truth/`` beside the bag, the
   comparison (:mod:`train_rough_ros.evaluation`), a step of its own.

Everything is written to ``OUT_DIR.partial`` and moved in place at the end, so a failed run
leaves no output that looks complete. Memory stays bounded whatever the recording's length.
"""
from dataclasses import replace
from pathlib import Path
import shutil
import sys
import time
from typing import Callable, Dict, Optional

import numpy as np

from .outputs import RunOutputs
from .run_summary import run_summary
from ..analysis.defects import DetectorParams
from ..errors import UserError
from ..estimation.dkf import warm_up
from ..estimation.estimator import shortest_wavelength_m
from ..estimation.params import EstimatorParams
from ..io.bag import imu_topic, ODOM_TYPE
from ..io.mcap_stream import BagStream
from ..model.vehicle import Vehicle
from ..pipeline.offline import first_pass
from ..pipeline.sensor_defaults import for_recording

ODOM_TOPIC = '/odom'


class Stages:
    """Wall time of each stage of :func:`process_bag` (``summary.json: stages_s``)."""

    def __init__(self):
        self.seconds: Dict[str, float] = {}
        self._last = time.perf_counter()

    def done(self, name: str) -> float:
        """End stage ``name`` now; returns its duration (s)."""
        now = time.perf_counter()
        elapsed, self._last = now - self._last, now
        self.seconds[name] = round(self.seconds.get(name, 0.0) + elapsed, 4)
        return elapsed


def open_recording(bag_dir: Path, vehicle: Vehicle) -> BagStream:
    """Open the recording for ``vehicle``'s sensors; one-line errors for what is missing."""
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    # Chunk CRCs are checked in files cut short (where a chunk may be half written), not in
    # intact ones: a third of the reading's time, as mcap's and rosbag2's readers do.
    stream = BagStream(bag_dir, imu_topics=None, odom_topic=ODOM_TOPIC, verify_crc=False)
    types = stream.topic_types
    imu = sorted(t for t, kind in types.items() if kind == 'sensor_msgs/msg/Imu')
    if not imu:
        raise UserError(f'{bag_dir}: no sensor_msgs/msg/Imu topics in the recording')
    missing = [t for t in topics if t not in imu]
    if missing:
        raise UserError(f'{bag_dir}: the vehicle file {vehicle.source} names sensor topic '
                        f"{missing[0]}, which the bag does not have (it has "
                        f"{', '.join(imu)})")
    if types.get(ODOM_TOPIC) != ODOM_TYPE:
        raise UserError(f'{bag_dir}: no {ODOM_TOPIC} ({ODOM_TYPE}) topic in the recording')
    stream.select_imu(topics)             # the vehicle's sensors only, from one index
    return stream


def process_bag(bag_dir, vehicle: Vehicle, out_dir, params: EstimatorParams,
                progress: Optional[Callable[[float], None]] = None,
                figure: bool = True, detector_params: Optional[DetectorParams] = None,
                section_m: Optional[float] = None) -> Dict:
    """Run the estimator over a recording and write the outputs; returns the summary.

    ``section_m`` replaces ``params.section_m``. The sensor's delay, cut-off and noise come
    from the parameters, the data or the recording's description, else are assumed and said
    (:mod:`~train_rough_ros.pipeline.sensor_defaults`).
    """
    # One-time start-up, like the imports: numba loads the compiled filter loop (~0.2 s).
    # Timed apart (startup_s) so that realtime_factor is the processing's throughput.
    t_startup = time.perf_counter()
    warm_up()
    startup_s = time.perf_counter() - t_startup
    stages = Stages()
    bag_dir, out_dir = Path(bag_dir), Path(out_dir)
    stream = open_recording(bag_dir, vehicle)
    if section_m is not None:
        params = replace(params, section_m=float(section_m))
    params, sensor = for_recording(params, bag_dir)
    tmp = out_dir.with_name(out_dir.name + '.partial')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        vehicle, params, calibration = _calibrated(bag_dir, vehicle, params, tmp, stages)
        run = first_pass(stream, vehicle, params, tmp / '.history', progress,
                         _monitor_factory(vehicle, params, calibration))
        stages.done('filter')
        support, changes = _track_changes(run, vehicle, params)
        outputs = _refine(run, tmp, params, detector_params or DetectorParams())
        outputs.support = support
        stages.done('refine')
        if calibration:      # the summary names the file in the output folder
            params = replace(params, track=calibration['track_file'])
        summary = run_summary(bag_dir, vehicle, params, run, stream, outputs, stages,
                              startup_s, sensor)
        _complete(summary, outputs, calibration, changes,
                  _model_check(bag_dir, vehicle, params, calibration))
        outputs.write_tables(tmp, summary)
        stages.done('write')
        _finish(bag_dir, tmp, summary, outputs, figure, stages)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for line in summary['warnings']:
        print(f'process: warning: {line}', file=sys.stderr)
    for line in summary['assumed_defaults']:
        print(f'process: assumed: {line}', file=sys.stderr)
    skipped = summary['counters']['invalid_values']
    if skipped:
        print(f'process: skipped {skipped} NaN/inf sensor values', file=sys.stderr)
    return summary


def _model_check(bag_dir: Path, vehicle: Vehicle, params: EstimatorParams, calibration):
    """Without a calibration, judge whether the given model leaves a spectrum a rail can have."""
    if calibration:
        return None           # the calibration judged the model (and chose the track type)
    from ..model.track_file import load_track
    from ..pipeline.model_check import check_model
    return check_model(open_recording(bag_dir, vehicle), vehicle, load_track(params.track),
                       params)


def _complete(summary: Dict, outputs: RunOutputs, calibration, changes, check) -> None:
    """Add the model's checks to the summary: calibration, model check, support, changes."""
    from ..pipeline.model_check import model_check_warnings
    summary['calibration'] = calibration or {'mode': 'off'}
    summary['sleepers'] = outputs.sleepers.summary()
    summary['wheels'] = outputs.wheel_summary()
    summary['warnings'] += outputs.wheel_warnings()
    if check is not None:
        summary['model_check'] = check
        summary['warnings'] += model_check_warnings(check, summary['track'])
    if changes is not None:
        summary['track_changes'] = changes
        summary['warnings'] += [track_change_warning(z) for z in changes]


def _calibrated(bag_dir: Path, vehicle: Vehicle, params: EstimatorParams, tmp: Path,
                stages: Stages):
    """Apply ``params.calibration``: a file's values, or a calibration on this recording.

    Returns the vehicle and parameters to process with and the summary's record (None: off).
    """
    if params.calibration == 'off':
        return vehicle, params, None
    if params.calibration != 'auto':
        from ..pipeline.live_calibration import calibration_file_model
        vehicle, params, record = calibration_file_model(vehicle, params)
        return vehicle, params, {'mode': 'file', 'file': params.calibration,
                                 'track_file': params.calibration, **record}
    from .calibrate import calibration_record, format_calibration, write_calibration
    from ..model.track_file import load_track
    from ..pipeline.calibration_pass import calibrate_recording
    result = calibrate_recording(open_recording(bag_dir, vehicle), vehicle,
                                 load_track(params.track), params)
    write_calibration(result, tmp / 'calibration.yaml', str(bag_dir))
    from .calibration_figure import calibration_figure
    calibration_figure(result, tmp / 'calibration.png')
    for line in format_calibration(result):
        print(f'process: {line}', file=sys.stderr)
    record = {'mode': 'auto', 'track_file': 'calibration.yaml',
              'time_s': round(stages.done('calibrate'), 3),
              **calibration_record(result, str(bag_dir))}
    return result.vehicle, replace(params, track=str(tmp / 'calibration.yaml')), record


def _monitor_factory(vehicle: Vehicle, params: EstimatorParams, calibration):
    """With a calibration, a maker of the track-change monitor for the first pass."""
    from ..estimation.model_calibration import fit_band_hz
    from ..estimation.track_change import TrackChangeMonitor
    from ..model.track_file import load_track
    cubics = (calibration or {}).get('spectrum_cubic_db')
    if not cubics:
        return None
    track = load_track(params.track)
    return lambda fs_hz: TrackChangeMonitor(vehicle, track, fs_hz, cubics,
                                            fit_band_hz(fs_hz, params.anti_alias_cutoff_hz))


def _track_changes(run, vehicle: Vehicle, params: EstimatorParams):
    """Place the monitor's windows on the track (final odometry scale): profile and zones."""
    from ..estimation.track_change import support_profile
    if run.observer is None:
        return None, None
    odometry = run.estimator.history.odometry()
    offsets = vehicle.wheelset_offsets_m
    scale = run.estimator.scale_error

    def wheel_chainage_m(t_s: float, wheelset: int) -> float:
        d = np.interp(t_s - params.sensor_delay_s, odometry[:, 0], odometry[:, 1])
        return params.start_chainage_m + d / (1.0 + scale) + offsets[wheelset - 1]
    profile = support_profile(run.observer.fits, wheel_chainage_m)
    return profile, profile.zones()


def track_change_warning(zone) -> str:
    """Return the one-line warning of a stretch whose track differs from the calibrated."""
    return (f"the track at {zone['from_m']:.0f}-{zone['to_m']:.0f} m differs from the "
            f"calibrated model (support stiffness about x{zone['support_factor']:.2g}): the "
            'roughness there is less reliable (sections.csv: track_flag)')


def _refine(run, tmp: Path, params: EstimatorParams,
            detector_params: DetectorParams) -> RunOutputs:
    """Bin the run again with the final scale and band, into the streaming outputs."""
    speeds = run.estimator.history.odometry()[:, 2]
    top_speed = float(np.percentile(speeds, 99)) if len(speeds) else None
    shortest_m = shortest_wavelength_m(params, run.fs_hz, top_speed)
    from ..model.track_file import load_track
    from ..pipeline.support import SupportStage
    rails = sorted(run.estimator.rails)
    support = SupportStage.for_model(rails, params.bin_m, shortest_m, run.estimator.linear_model,
                                     load_track(params.track), section_m=params.section_m)
    outputs = RunOutputs(tmp / 'roughness.csv', rails, params, shortest_m, detector_params,
                         params.section_m, support, _uncertainty(run, shortest_m, params))
    outputs.top_speed_mps = top_speed
    for bins in run.estimator.refined(shortest_m):
        outputs.push(bins)
    outputs.close()
    from ..pipeline.wheel_watch import wheel_conditions
    outputs.wheels = wheel_conditions(run.estimator, shortest_m)
    outputs.nominal_circumference_m = 2 * np.pi * run.estimator.vehicle.contact.wheel_radius_m
    outputs.screen_wheel_flats()
    run.estimator.history.close()
    shutil.rmtree(tmp / '.history', ignore_errors=True)
    return outputs


def _uncertainty(run, shortest_m: float, params: EstimatorParams):
    """Make the per-bin std stage of the refined bins: their band, the speed by chainage."""
    from ..estimation.binning import bandpass_taps
    from ..pipeline.uncertainty_stage import UncertaintyStage
    odometry = run.estimator.history.odometry()
    chainage_m = run.estimator._chainage(odometry[:, 1], run.estimator.scale_error)
    order = np.argsort(chainage_m, kind='stable')

    def speed_at(x_m: np.ndarray) -> np.ndarray:
        return np.interp(x_m, chainage_m[order], odometry[order, 2])
    taps = bandpass_taps(params.bin_m, params.longest_wavelength_m, shortest_m)
    return UncertaintyStage(run.estimator, speed_at, shortest_m, taps)


def _finish(bag_dir: Path, tmp: Path, summary: Dict, outputs: RunOutputs, figure: bool,
            stages: Stages) -> None:
    """Write summary.json, the figures, the evaluation (with a truth) and the report."""
    from .run_summary import write_summary
    truth_dir = bag_dir / 'truth'
    write_summary(tmp, summary)
    evaluate = (truth_dir / 'contact_roughness.csv').is_file()
    if figure:
        # With a truth, the evaluation draws roughness.png (the truth beside the estimate).
        outputs.draw(tmp, summary, roughness=not evaluate)
        stages.done('figures')
    if evaluate:
        # A simulator's truth beside the bag: the comparison, a step of its own (it also
        # draws roughness.png again with the truth beside the estimate).
        from ..evaluation.run import evaluate_outputs
        summary.update(evaluate_outputs(tmp, truth_dir, figure=figure))
        stages.done('evaluate')
    summary['stages_s'] = stages.seconds
    summary['total_s'] = round(sum(stages.seconds.values()), 3)
    write_summary(tmp, summary)
    if figure:
        from .report import write_report
        write_report(tmp)
        stages.done('report')
        summary['stages_s'] = stages.seconds
        summary['total_s'] = round(sum(stages.seconds.values()), 3)
        write_summary(tmp, summary)
