"""The live front end (what the node runs), fed message by message, with faults injected.

Each fault must show in the health counters, crash nothing, and the output must be back to
normal accuracy (correlation >= 0.9 with the truth) within 20 m of track after the fault.
"""
from dataclasses import replace

import numpy as np
import pytest

from train_rough_ros.io.bag import imu_topic, read_bag
from train_rough_ros.evaluation.accuracy import load_profile_csv, truth_on_grid
from train_rough_ros.pipeline.live import LiveEstimator
from train_rough_ros.estimation.params import load_params
from train_rough_ros.estimation.binning import apply_bandpass
from train_rough_ros.sim.scenario import load_scenario

from conftest import ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
STEP_NS = 50_000_000                      # the node's timer period


def stream(live, bag, fault=None, t_shift_ns=0, observe=None):
    """Feed the bag in timer-sized chunks; ``fault(kind, i, stamp, value) -> list`` edits.

    ``observe(live)`` is called after each timer step (what the node's diagnostics see).
    """
    contents = read_bag(bag)
    imu = [contents.imu[imu_topic(s.name)] for s in live.vehicle.sensors]
    odom = contents.odom
    t0 = imu[0].stamp_ns[0]
    rng = np.random.default_rng(7)
    bins = {'left': ([], []), 'right': ([], [])}
    defects = []
    for end in np.arange(t0 + STEP_NS, imu[0].stamp_ns[-1] + 2 * STEP_NS, STEP_NS):
        for i, series in enumerate(imu):
            sel = (series.stamp_ns >= end - STEP_NS) & (series.stamp_ns < end)
            for stamp, value in zip(series.stamp_ns[sel], series.accel_z_mps2[sel]):
                for s, v in (fault('imu', i, stamp - t0, value, rng) if fault
                             else [(stamp - t0, value)]):
                    live.add_imu(i, int(s + t0 + t_shift_ns), float(v))
        sel = (odom.stamp_ns >= end - STEP_NS) & (odom.stamp_ns < end)
        for stamp, d, v in zip(odom.stamp_ns[sel], odom.distance_m[sel], odom.speed_mps[sel]):
            if fault is None or fault('odom', 0, stamp - t0, d, rng):
                live.add_odometry(int(stamp + t_shift_ns), float(d), float(v))
        out = live.process()
        _collect(bins, out)
        defects += out['defects']
        if observe:
            observe(live)
    out = live.process(flush=True)
    _collect(bins, out)
    return {rail: (np.concatenate(x) if x else np.zeros(0), np.concatenate(r) if r else
                   np.zeros(0)) for rail, (x, r) in bins.items()}, defects + out['defects']


def _collect(bins, out):
    for rail, b in out['bins'].items():
        bins[rail][0].append(b.chainage_m)
        bins[rail][1].append(b.roughness_m)


def accuracy(bag, bins, live, x_from):
    truth = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
    worst = 1.0
    for rail, (x, r) in bins.items():
        ref = apply_bandpass(truth_on_grid(truth, x, rail), live.estimator.taps)
        ok = (x >= x_from) & (x <= x.max() - 10) & np.isfinite(r) & np.isfinite(ref)
        assert ok.sum() > 3000, (rail, ok.sum())
        worst = min(worst, np.corrcoef(r[ok], ref[ok])[0, 1])
    return worst


@pytest.fixture(scope='module')
def track(runs):
    """A 260 m default run (13 s): faults at 4-6 s, i.e. up to ~130 m."""
    return runs('default', length_m=260.0)


def _live(vehicle):
    return LiveEstimator(vehicle, PARAMS, 1000.0, 0.0025, max_speed_mps=20.0, hold_s=0.2)


def _window(t, lo_s, hi_s):
    return lo_s * 1e9 <= t < hi_s * 1e9


FAULTS = {
    'drop 5 % of one sensor': lambda kind, i, t, v, rng: (
        ([] if i == 2 and rng.random() < 0.05 else [(t, v)]) if kind == 'imu' else True),
    'one sensor silent 2 s': lambda kind, i, t, v, rng: (
        ([] if i == 5 and _window(t, 4, 6) else [(t, v)]) if kind == 'imu' else True),
    # A duplicate, or a stale copy (its stamp 60 ms old) arriving after newer samples.
    'duplicates and out of order': lambda kind, i, t, v, rng: (
        [(t, v), (t, v)] if rng.random() < 0.02
        else [(t, v), (t - 60_000_000, v)] if rng.random() < 0.01
        else [(t, v)]) if kind == 'imu' else True,
    'NaN values': lambda kind, i, t, v, rng: [
        (t, float('nan') if i == 1 and _window(t, 4, 4.1) else v)] if kind == 'imu' else True,
    '1 s gap in all topics': lambda kind, i, t, v, rng: (
        [] if kind == 'imu' and _window(t, 4, 5) else [(t, v)]) if kind == 'imu'
    else not _window(t, 4, 5),
    'odometry silent 1 s': lambda kind, i, t, v, rng: [(t, v)] if kind == 'imu'
    else not _window(t, 4, 5),
}
# What the handler of each fault counted (not that the fault was injected): ``seen`` holds
# the diagnostics' states observed at every timer step.
EXPECT = {
    # ~5 % of 13 000 instants miss sensor 2: the filter bridged each of them.
    'drop 5 % of one sensor': lambda h, e, seen: 400 < e.counters.missing_values < 900,
    # 2 s of sensor 5 missing: ~2000 instants bridged, none of the other sensors'.
    'one sensor silent 2 s': lambda h, e, seen: 1900 <= e.counters.missing_values <= 2100,
    'duplicates and out of order': lambda h, e, seen: (
        sum(h.duplicates) > 1000 and sum(h.late) > 500 and e.counters.late_samples == 0),
    # 100 ms of NaN on one sensor: counted as invalid at intake, 100 instants bridged.
    'NaN values': lambda h, e, seen: h.invalid == [0, 100, 0, 0, 0, 0, 0, 0]
    and e.counters.missing_values == 100,
    '1 s gap in all topics': lambda h, e, seen: e.counters.resets == 1,
    'odometry silent 1 s': lambda h, e, seen: any(seen) and not seen[-1]
    and e.counters.resets == 0,
}


def test_clean_stream_is_accurate(track):
    bag, vehicle = track
    live = _live(vehicle)
    bins, defects = stream(live, bag)
    assert accuracy(bag, bins, live, 40.0) >= 0.9
    assert sum(live.health.late) == 0 and sum(live.health.duplicates) == 0
    # Each completed 100 m section was checked against ISO 3095: plausible (about -5 dB).
    assert all(len(m.excess_db) >= 1 and max(m.excess_db) < 10 for m in live.levels.values())
    assert live.implausible_rails() == []


def test_a_wrong_track_is_flagged_live(track):
    """A rigid-track run given to a filter on ballasted track: implausible levels, flagged."""
    bag, vehicle = track
    live = LiveEstimator(vehicle, replace(PARAMS, track='ballasted'), 1000.0, 0.0025,
                         max_speed_mps=20.0, hold_s=0.2)
    stream(live, bag)
    assert live.implausible_rails() == ['left', 'right']


@pytest.mark.parametrize('name', list(FAULTS))
def test_fault_recovers_within_20_m(track, name):
    bag, vehicle = track
    live = _live(vehicle)
    seen = []
    bins, _ = stream(live, bag, FAULTS[name],
                     observe=lambda live: seen.append(live.odometry_silent()))
    assert EXPECT[name](live.health, live.estimator, seen), \
        (vars(live.health), vars(live.estimator.counters))
    # The fault ends at 6 s at the latest: ~120 m of travel plus the leading wheel's offset.
    assert accuracy(bag, bins, live, 6.0 * 20.0 + 11.0 + 20.0) >= 0.9


def test_backward_time_jump_restarts(track):
    bag, vehicle = track
    live = _live(vehicle)
    stream(live, bag)
    bins, _ = stream(live, bag)                      # the same stamps again: a looped bag
    assert live.health.resets_time_jump == 1
    assert accuracy(bag, bins, live, 40.0) >= 0.9


def test_stopped_train_publishes_nothing_new(runs):
    stop = replace(load_scenario('stop_and_go').speed, stop_at_m=100.0, stop_duration_s=10.0)
    bag, vehicle = runs('stop_and_go', length_m=200.0, speed=stop)
    live = _live(vehicle)
    bins, _ = stream(live, bag)
    assert live.estimator.counters.stopped_samples > 8000      # ~10 s standing, 1 kHz
    for rail, (x, r) in bins.items():
        assert np.all(np.diff(x) > 0)                           # each bin once, in order
    # Past the stop the train is still accelerating (below 15 m/s over the whole window):
    # at low speed the 1 Hz drift high-pass cuts into the band's long end; measured 0.85.
    assert accuracy(bag, bins, live, 100.0 + 11.0 + 20.0) >= 0.8


def test_event_log_is_rate_limited_and_reports_changes_of_state():
    from train_rough_ros.pipeline.live import EventLog
    log = EventLog(period_s=10.0)
    assert log.lines({'late samples': 0}, {'no odometry': False}, 0.0) == []
    assert log.lines({'late samples': 3}, {'no odometry': False}, 1.0) == \
        ['3 late samples (total 3)']
    assert log.lines({'late samples': 5}, {'no odometry': True}, 2.0) == ['no odometry']
    assert log.lines({'late samples': 9}, {'no odometry': True}, 11.5) == \
        ['6 late samples (total 9)']                       # all since the last line
    assert log.lines({'late samples': 2}, {'no odometry': False}, 30.0) == \
        ['no odometry: over']                              # a restart: new baseline, silent
    assert log.lines({'late samples': 4}, {}, 40.0) == ['2 late samples (total 4)']
