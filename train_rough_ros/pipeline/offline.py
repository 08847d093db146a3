"""The offline pass over a recording: file chunks through the shared front end and estimator.

The recording is read chunk by chunk in log-time order (:class:`~train_rough_ros.io.
mcap_stream.BagStream`), its samples go through the same
:class:`~train_rough_ros.estimation.frontend.FrontEnd` and
:class:`~train_rough_ros.estimation.estimator.RoughnessEstimator` as the node's, and each
instant's per-wheel roughness goes to a :class:`~train_rough_ros.estimation.history.History`
on disk for the refinement. Nothing holds the whole recording.

The sampling rate and the measurement noise (the Imu covariance) are read off the first
``WARM_UP_INSTANTS`` instants, before the estimator is built; those instants wait meanwhile.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np

from ..background import in_background
from ..errors import UserError
from ..estimation.binning import merge_bins
from ..estimation.estimator import RoughnessEstimator
from ..estimation.frontend import FrontEnd, Instants
from ..estimation.history import History
from ..estimation.params import EstimatorParams
from ..io.bag import imu_topic
from ..io.mcap_stream import coalesced
from ..model.vehicle import Vehicle

CHUNKS_PER_STEP = 4            # chunks of the recording per step of the pass
WARM_UP_INSTANTS = 2000        # instants that fix the sampling rate (2 s at 1 kHz)
MIN_INSTANTS = 1000            # fewer: too short to process


@dataclass
class FirstPass:
    """What the pass over the recording leaves: the estimator (with its history), facts."""

    estimator: RoughnessEstimator
    front: FrontEnd
    fs_hz: float
    r_from_bag: Optional[float]
    first_t_s: float
    last_t_s: float
    observer: object = None


def sensor_blocks(batch, topics):
    """``(sensor index, ImuBlock)`` of the batch's non-empty blocks, in the vehicle's order."""
    for i, topic in enumerate(topics):
        block = batch.imu.get(topic)
        if block is not None and len(block.stamp_ns):
            yield i, block


def given_variance(block) -> float:
    """Return the first measurement variance the block's messages carry (0: none)."""
    given = block.variance_mps2_sq[block.variance_mps2_sq > 0]
    return float(given[0]) if len(given) else 0.0


def rounded_rate_hz(fs_hz: float) -> float:
    """Round the sampling rate to 9 digits: 1 kHz in ns stamps gives 999.9999999999998 or 1000.

    One value for one rate keeps the cache of
    :func:`~train_rough_ros.estimation.estimator.filter_model` useful.
    """
    return float(f'{fs_hz:.9g}') if fs_hz > 0 else fs_hz


class _Pass:
    """State of the pass: the front end, the instants waiting for the estimator, then it."""

    def __init__(self, stream, vehicle: Vehicle, params: EstimatorParams, history_dir: Path,
                 observer_factory=None):
        self.vehicle, self.params, self.history_dir = vehicle, params, history_dir
        self.observer_factory, self.observer = observer_factory, None
        self.topics = [imu_topic(s.name) for s in vehicle.sensors]
        self.front = FrontEnd(len(self.topics), params.stamp_tolerance_s)
        self.waiting: List[Instants] = []
        self.variances: List[float] = [0.0] * len(self.topics)
        self.estimator: Optional[RoughnessEstimator] = None
        self.fs_hz = 0.0
        self.r_from_bag: Optional[float] = None
        self.first_t_s: Optional[float] = None
        self.last_t_s = 0.0

    def feed(self, batch) -> None:
        """Give one batch of messages to the front end and pass on what is complete."""
        for i, block in sensor_blocks(batch, self.topics):
            self.front.add_imu(i, block.stamp_ns, block.accel_z_mps2)
            if not self.variances[i]:            # the first given, as the node takes it
                self.variances[i] = given_variance(block)
        if batch.odom is not None and len(batch.odom.stamp_ns):
            self.front.add_odometry(batch.odom.stamp_ns, batch.odom.distance_m,
                                    batch.odom.speed_mps)
        self._handle(self.front.take())

    def finish(self) -> None:
        """End of the recording: hand out everything and flush the estimator."""
        self._handle(self.front.take(flush=True))
        if self.estimator is None:
            self._build(force=True)
        self.estimator.finish()
        if self.observer is not None:
            self.observer.finish()

    def _handle(self, taken: Instants) -> None:
        if taken.time_jump:
            raise UserError('the recording\'s time stamps jump back by more than 1 s: it holds '
                            'more than one run (split it, or process the parts)')
        if len(taken.t_s):
            if self.first_t_s is None:
                self.first_t_s = float(taken.t_s[0])
            self.last_t_s = float(taken.t_s[-1])
        if self.estimator is None:
            self.waiting.append(taken)
            self._build()
        else:
            self._push(taken)

    def _push(self, taken: Instants) -> None:
        _push(self.estimator, taken)
        if self.observer is not None:
            self.observer.push(taken.t_s, taken.accel_mps2, taken.odometry)

    def _build(self, force: bool = False) -> None:
        t_s = np.concatenate([w.t_s for w in self.waiting])
        if len(t_s) < (MIN_INSTANTS if force else WARM_UP_INSTANTS):
            if force:
                raise UserError(f'only {len(t_s)} sample instants, too short to process '
                                f'(at least {MIN_INSTANTS})')
            return
        self.fs_hz = rounded_rate_hz(1.0 / float(np.median(np.diff(t_s))))
        known = [v for v in self.variances if v > 0]
        self.r_from_bag = float(np.mean(known)) if len(known) == len(self.topics) else None
        odometry = np.vstack([w.odometry for w in self.waiting])
        # The band of this pass (the calibration's, and the streamed bins' as the node makes
        # them) comes from the speed so far unless given; the refinement uses the whole run's.
        speed = self.params.max_speed_mps or (float(np.percentile(odometry[:, 2], 99))
                                              if len(odometry) else None)
        if not speed:
            raise UserError('no odometry at the start of the recording: the speed is unknown')
        self.estimator = RoughnessEstimator(
            self.vehicle, self.params, self.fs_hz, r_mps2_sq=self.r_from_bag,
            max_speed_mps=speed, history=History(self.history_dir, len(self.topics)),
            stream_output=False)
        if self.observer_factory is not None:
            self.observer = self.observer_factory(self.fs_hz)
        for taken in self.waiting:
            self._push(taken)
        self.waiting = []


def _push(estimator: RoughnessEstimator, taken: Instants) -> None:
    if len(taken.odometry):
        estimator.push_odometry(taken.odometry[:, 0], taken.odometry[:, 1],
                                taken.odometry[:, 2])
    if len(taken.t_s):
        estimator.push_imu(taken.t_s, taken.accel_mps2)


def first_pass(stream, vehicle: Vehicle, params: EstimatorParams, history_dir: Path,
               progress: Optional[Callable[[float], None]] = None,
               observer_factory: Optional[Callable[[float], object]] = None) -> FirstPass:
    """Run the recording's batches through front end and estimator (see module docstring).

    ``observer_factory(fs_hz)``, if given, makes an object that sees every instant too
    (``push(t_s, accel, odometry)``, ``finish()``: the track-change monitor).
    """
    state = _Pass(stream, vehicle, params, history_dir, observer_factory)
    total = max(stream.total_bytes, 1)
    # The reader's merge of the chunks' columns runs in its own thread too: off the filter's.
    # Four chunks (~6 s of data) a step: the front end's and the estimator's per-step cost,
    # numpy calls on small arrays under the interpreter lock, is paid a quarter as often.
    for batch in in_background(coalesced(stream.batches(), CHUNKS_PER_STEP), name='batches'):
        state.feed(batch)
        if progress:
            progress(min(batch.bytes_done / total, 1.0))
    state.finish()
    est = state.estimator
    est.counters.invalid_values += sum(state.front.counters.invalid)
    return FirstPass(est, state.front, state.fs_hz, state.r_from_bag,
                     state.first_t_s or 0.0, state.last_t_s, state.observer)


def live_bins(stream, vehicle: Vehicle, params: EstimatorParams, fs_hz: float,
              max_speed_mps: float, detector=None) -> Dict:
    """Run the node's pipeline on the file's batches: what the node would publish.

    Returns ``{'bins': {rail: Bins}, 'defects': [...], 'wheel_flats': [...], 'wheels':
    [...]}``, everything the :class:`~train_rough_ros.pipeline.live.LiveEstimator` hands
    out, flushed at the end (``wheels``: its wheels' conditions at the last look).
    """
    from .live import LiveEstimator
    from .sensor_defaults import for_recording
    # The recording's sensor description, as process uses it (a node is told by parameters).
    params, _ = for_recording(params, stream.path)
    live = LiveEstimator(vehicle, params, fs_hz, max_speed_mps=max_speed_mps,
                         detector=detector)
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    bins, defects, flats = {}, [], []
    for batch in stream.batches():
        for i, block in sensor_blocks(batch, topics):
            live.add_imu_batch(i, block.stamp_ns, block.accel_z_mps2,
                               np.full(len(block.stamp_ns), np.nan), given_variance(block))
        if batch.odom is not None and len(batch.odom.stamp_ns):
            live.add_odometry(batch.odom.stamp_ns, batch.odom.distance_m, batch.odom.speed_mps)
        out = live.process()
        bins, defects = merge_bins(bins, out['bins']), defects + out['defects']
        flats += out['wheel_flats']
    out = live.process(flush=True)
    return {'bins': merge_bins(bins, out['bins']), 'defects': defects + out['defects'],
            'wheel_flats': flats + out['wheel_flats'], 'wheels': live.wheels.conditions}
