"""The shared streaming pipeline: chunk invariance, no bin lost at a reset, bounded refinement.

The same samples pushed in one block, in the node's 50 ms batches and in random batches must
give the same bins and defects (to float rounding: the band-pass is an FFT over whatever
window is ready), and a filter restart after a gap must publish every bin that what came
before it finished.
"""
from dataclasses import replace

import numpy as np
import pytest

from train_rough_ros.estimation import quality
from train_rough_ros.estimation.binning import merge_bins
from train_rough_ros.estimation.estimator import RoughnessEstimator
from train_rough_ros.estimation.frontend import FrontEnd
from train_rough_ros.estimation.history import History
from train_rough_ros.estimation.params import load_params
from train_rough_ros.io.bag import imu_topic, read_bag
from train_rough_ros.pipeline.live import LiveEstimator

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
ROUNDING_M = 1e-15          # FFT rounding of ~1e-5 m values: 1e-20 m seen


@pytest.fixture(scope='module')
def recording(coach):
    """The committed bag's sensor series (vehicle order) and odometry."""
    contents = read_bag(BAG)
    return [contents.imu[imu_topic(s.name)] for s in coach.sensors], contents.odom


def _feed(live, recording, edges_ns, drop=None):
    """Push the samples between successive ``edges_ns`` as one batch each; collect outputs."""
    series, odom = recording
    bins, defects = {}, []
    for a, b in zip(edges_ns[:-1], edges_ns[1:]):
        for i, s in enumerate(series):
            keep = (s.stamp_ns >= a) & (s.stamp_ns < b)
            if drop is not None:
                keep &= ~drop(s.stamp_ns)
            live.add_imu_batch(i, s.stamp_ns[keep], s.accel_z_mps2[keep])
        keep = (odom.stamp_ns >= a) & (odom.stamp_ns < b)
        live.add_odometry(odom.stamp_ns[keep], odom.distance_m[keep], odom.speed_mps[keep])
        out = live.process()
        bins, defects = merge_bins(bins, out['bins']), defects + out['defects']
    out = live.process(flush=True)
    return merge_bins(bins, out['bins']), defects + out['defects']


def _span(recording):
    series, _ = recording
    return (min(int(s.stamp_ns[0]) for s in series),
            max(int(s.stamp_ns[-1]) for s in series) + 1)


def test_bins_and_defects_do_not_depend_on_chunking(coach, recording):
    lo, hi = _span(recording)
    rng = np.random.default_rng(3)
    chunkings = {'one block': [lo, hi],
                 '50 ms': list(range(lo, hi, 50_000_000)) + [hi],
                 'random': [lo] + sorted(rng.integers(lo, hi, 150).tolist()) + [hi]}
    results = {name: _feed(LiveEstimator(coach, PARAMS, 1000.0), recording, edges)
               for name, edges in chunkings.items()}
    ref_bins, ref_defects = results['one block']
    assert sum(len(b.chainage_m) for b in ref_bins.values()) > 20_000
    assert ref_defects, 'the committed bag has welds: the comparison needs detections'
    for name, (bins, defects) in results.items():
        for rail, ref in ref_bins.items():
            np.testing.assert_array_equal(bins[rail].chainage_m, ref.chainage_m, err_msg=name)
            np.testing.assert_array_equal(np.isnan(bins[rail].roughness_m),
                                          np.isnan(ref.roughness_m), err_msg=name)
            np.testing.assert_allclose(bins[rail].roughness_m, ref.roughness_m, rtol=0,
                                       atol=ROUNDING_M, err_msg=name)
            np.testing.assert_array_equal(bins[rail].flags, ref.flags, err_msg=name)
            np.testing.assert_allclose(bins[rail].std_m, ref.std_m, rtol=1e-9, err_msg=name)
        assert [(d.rail, d.kind, round(d.chainage_m, 6)) for d in defects] == \
            [(d.rail, d.kind, round(d.chainage_m, 6)) for d in ref_defects], name


def test_a_gap_reset_loses_no_finished_bin(coach, recording, tmp_path):
    """Streamed bins across a 1 s gap in all sensors equal the refined (re-binned) run's."""
    lo, hi = _span(recording)
    gap = (lo + 2_500_000_000, lo + 3_500_000_000)
    params = replace(PARAMS, scale_calibration=False)      # one scale: nothing to refine

    def in_gap(stamps):
        return (stamps >= gap[0]) & (stamps < gap[1])
    live = LiveEstimator(coach, params, 1000.0)
    history = History(tmp_path, len(coach.sensors))
    live.estimator = RoughnessEstimator(coach, params, 1000.0, max_speed_mps=20.0,
                                        history=history)
    streamed, _ = _feed(live, recording, list(range(lo, hi, 50_000_000)) + [hi], in_gap)
    assert live.estimator.counters.resets == 1
    refined = {}
    for bins in live.estimator.refined():
        refined = merge_bins(refined, bins)
    for rail, ref in refined.items():
        known = np.isfinite(ref.roughness_m)
        got = dict(zip(np.round(streamed[rail].chainage_m, 6), streamed[rail].roughness_m))
        values = np.array([got.get(x, np.nan) for x in np.round(ref.chainage_m[known], 6)])
        assert np.isfinite(values).all(), f'{rail}: {np.isnan(values).sum()} bins not published'
        np.testing.assert_allclose(values, ref.roughness_m[known], rtol=0, atol=ROUNDING_M)
    # Both sides of the gap are there: the reset did not end the output.
    x = streamed['left'].chainage_m[np.isfinite(streamed['left'].roughness_m)]
    assert x.min() < 30 and x.max() > 100
    # The refined bins are flagged as the streamed ones (the odometry scale is not
    # calibrated live here: no calibration flag on either).
    for rail, ref in refined.items():
        flags = dict(zip(np.round(streamed[rail].chainage_m, 6), streamed[rail].flags))
        got = np.array([flags.get(x, 255) for x in np.round(ref.chainage_m, 6)])
        np.testing.assert_array_equal(got, ref.flags)


def test_the_bins_say_where_the_estimate_does_not_hold(coach, recording):
    """Start-up, a restart after 1 s without data, and the squat's wheel flight are flagged.

    The committed bag: 20 m/s from 10.8 m, a 1 mm squat at 90 m on the right rail (the
    simulator's wheels leave the rail there). After the gap each wheel restarts where it then
    is (reference point + its offset): its first 4 m are flagged ``startup`` (the other wheels
    cover the bins it missed). Elsewhere every bin is valid.
    """
    lo, hi = _span(recording)
    gap = (lo + 2_500_000_000, lo + 3_500_000_000)

    def in_gap(stamps):
        return (stamps >= gap[0]) & (stamps < gap[1])
    live = LiveEstimator(coach, replace(PARAMS, scale_calibration=False), 1000.0)
    bins, _ = _feed(live, recording, list(range(lo, hi, 50_000_000)) + [hi], in_gap)
    _, odom = recording
    restart_m = PARAMS.start_chainage_m + float(np.interp(gap[1], odom.stamp_ns, odom.distance_m))
    for rail, b in bins.items():
        x, flags = b.chainage_m, b.flags
        expected = x < x[0] + 4.0                                   # the run's start
        for j, offset in enumerate(coach.wheelset_offsets_m):      # each wheel's restart
            expected |= (x >= restart_m + offset + 0.3) & (x < restart_m + offset + 4.0)
        assert (flags[expected] & quality.STARTUP).all(), rail
        startup = (flags & quality.STARTUP) != 0
        assert startup.sum() < 1.3 * expected.sum() + 900, rail    # and little else
        assert not (flags[~startup & (np.abs(x - 90.0) > 0.5)]).any(), rail
    right = (bins['right'].flags & quality.WHEEL_FLIGHT) != 0
    assert right.any() and np.abs(bins['right'].chainage_m[right] - 90.0).max() < 0.5
    assert not ((bins['left'].flags & quality.WHEEL_FLIGHT) != 0).any()


def test_front_end_counts_late_duplicate_and_invalid_samples():
    front = FrontEnd(2, stamp_tolerance_s=0.0002)
    stamps = np.arange(10) * 1_000_000 + 5_000_000_000
    front.add_imu(0, stamps, np.ones(10))
    front.add_imu(1, stamps, np.r_[np.ones(9), np.nan])
    front.add_imu(0, stamps[3:4], [2.0])                         # a duplicate
    taken = front.take()
    assert front.counters.duplicates == [1, 0] and front.counters.invalid == [0, 1]
    # Sensor 1's last instant is missing (NaN dropped): held until the other is 0.2 s ahead.
    assert len(taken.t_s) == 9
    assert front.epoch_ns == 5_000_000_000 and taken.t_s[0] == 0.0
    front.add_imu(0, stamps[:2], [1.0, 1.0])                     # late: already handed out
    front.take(flush=True)
    assert front.counters.late == [2, 0]
    front.add_imu(0, stamps - 3_000_000_000, np.ones(10))        # 3 s back: a time jump
    assert front.take().time_jump and front.counters.time_jumps == 1


def test_the_smoother_streams_like_the_filter(coach, recording, tmp_path):
    """``filter: smoother`` through the same pipeline: chunk-invariant, every bin out, accurate.

    Its rows come 0.4 s late (a lag queue of stamps) and its last 0.4 s at the end by its
    flush; against the truth as good as the filter (docs/smoother_results.md).
    """
    from train_rough_ros.app.process import process_bag
    params = replace(PARAMS, filter='smoother', scale_calibration=False)
    lo, hi = _span(recording)
    one, _ = _feed(LiveEstimator(coach, params, 1000.0), recording, [lo, hi])
    chunked, _ = _feed(LiveEstimator(coach, params, 1000.0), recording,
                       list(range(lo, hi, 50_000_000)) + [hi])
    filtered, _ = _feed(LiveEstimator(coach, replace(params, filter='steady_state'), 1000.0),
                        recording, [lo, hi])
    for rail, ref in one.items():
        np.testing.assert_array_equal(chunked[rail].chainage_m, ref.chainage_m)
        np.testing.assert_allclose(chunked[rail].roughness_m, ref.roughness_m, rtol=0,
                                   atol=ROUNDING_M)
        assert abs(len(ref.chainage_m) - len(filtered[rail].chainage_m)) <= 2   # none lost
    summary = process_bag(BAG, coach, tmp_path / 'out', params, figure=False)
    for acc in summary['accuracy'].values():
        assert acc['correlation'] >= 0.97 and acc['max_abs_level_error_db'] <= 1.5, acc
