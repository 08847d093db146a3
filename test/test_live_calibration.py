"""The live model calibration: a calibration file, ``auto``, and the switch of model.

``auto`` is run end to end on a simulated 900 m default run whose filter is given the Hertz
constant x1.25: it must switch to the fitted model, with no jump in the published bins (they
stay between the wrong model's and the calibrated model's through the fade), come closer to
the truth after the switch, and give the same bins whatever the chunking.
"""
from dataclasses import replace
import hashlib

import numpy as np
import pytest
import yaml

from train_rough_ros.estimation.binning import merge_bins
from train_rough_ros.estimation.estimator import RoughnessEstimator, SWITCH_FADE_S
from train_rough_ros.estimation.history import History
from train_rough_ros.estimation.params import load_params, params_from_dict
from train_rough_ros.evaluation.accuracy import compare, load_profile_csv
from train_rough_ros.io.bag import imu_topic, read_bag
from train_rough_ros.model.adjustable import adjusted
from train_rough_ros.model.linear import Track
from train_rough_ros.model.vehicle import vehicle_to_dict
from train_rough_ros.pipeline import live_calibration as live_module
from train_rough_ros.pipeline.live import AutoSettings, LiveEstimator
from train_rough_ros.sim.scenario import load_scenario

from conftest import ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
SHORT_BAG = ROOT / 'bags' / 'default_short'
HERTZ = 'contact.hertz_constant_n_per_m1p5'
STEP_NS = 50_000_000                      # the node's timer period
ROUNDING_M = 1e-15                        # as test_pipeline: the band-pass's FFT rounding


def _recording(bag, vehicle):
    contents = read_bag(bag)
    return [contents.imu[imu_topic(s.name)] for s in vehicle.sensors], contents.odom


def _feed(live, recording, step_ns=STEP_NS, edges_ns=None):
    """Push the recording in batches (``step_ns`` apart, or between ``edges_ns``); the bins."""
    series, odom = recording
    lo = min(int(s.stamp_ns[0]) for s in series)
    hi = max(int(s.stamp_ns[-1]) for s in series) + 1
    edges = edges_ns if edges_ns is not None else list(range(lo, hi, step_ns)) + [hi]
    bins = {}
    for a, b in zip(edges[:-1], edges[1:]):
        for i, s in enumerate(series):
            keep = (s.stamp_ns >= a) & (s.stamp_ns < b)
            live.add_imu_batch(i, s.stamp_ns[keep], s.accel_z_mps2[keep])
        keep = (odom.stamp_ns >= a) & (odom.stamp_ns < b)
        live.add_odometry(odom.stamp_ns[keep], odom.distance_m[keep], odom.speed_mps[keep])
        bins = merge_bins(bins, live.process()['bins'])
    return merge_bins(bins, live.process(flush=True)['bins'])


def _wrong(vehicle):
    return adjusted(vehicle, None, {HERTZ: 1.25})[0]


def _write_calibration(path, vehicle, values, applied=True, track='rigid'):
    """A calibration file as ``train-rough calibrate`` writes it (the parts the node reads)."""
    record = {'applied': applied, 'values': {name: {'given': 1.0, 'calibrated': value}
                                             for name, value in values.items()}}
    path.write_text(yaml.safe_dump({'calibration': record, 'vehicle': vehicle_to_dict(vehicle),
                                    'track': track}))
    return path


# ------------------------------------------------------------------ a calibration file
def test_a_calibration_file_applies_its_values_and_its_track(coach, tmp_path):
    hertz = 0.8 * coach.contact.hertz_constant_n_per_m1p5
    track = {'pad_stiffness_n_per_m': 9.0e7, 'ballast_stiffness_n_per_m': 1.2e8}
    path = _write_calibration(tmp_path / 'cal.yaml', coach,
                              {HERTZ: hertz, 'bearing.stiffness_n_per_m': 2.0e9}, track=track)
    params = params_from_dict({'calibration': str(path)}, base=PARAMS)
    live = LiveEstimator(coach, params, 1000.0, max_speed_mps=20.0)
    est = live.estimator
    assert est.vehicle.contact.hertz_constant_n_per_m1p5 == hertz
    assert est.vehicle.bearing.stiffness_n_per_m == 2.0e9
    assert est.vehicle.wheelset == coach.wheelset                  # the rest stays the file's
    assert est.track == Track(**track) and est.ss.n_states == 64   # the file's track
    ok, message, values = live.calibration_status()
    assert ok and values['mode'] == 'file' and values['file'] == str(path)
    assert values['Hertz constant: given, in use'].endswith('(x0.800)')
    # A file whose calibration was not applied: the given values stay.
    kept = _write_calibration(tmp_path / 'kept.yaml', coach, {HERTZ: hertz}, applied=False)
    live = LiveEstimator(coach, replace(params, calibration=str(kept)), 1000.0,
                         max_speed_mps=20.0)
    assert live.estimator.vehicle.contact == coach.contact and live.estimator.track is None
    assert not live.calibration_status()[0]


def test_off_reports_the_given_model(coach):
    live = LiveEstimator(coach, PARAMS, 1000.0, max_speed_mps=20.0)
    ok, message, values = live.calibration_status()
    assert ok and values['mode'] == 'off' and live.auto is None and live.track_name == 'rigid'


# ------------------------------------------------------------------ the switch itself
def _per_wheel(coach, vehicle, tmp_path, step, switch_at=None, to=None, gap=None):
    """Per-wheel roughness of an estimator fed the short bag; optionally switched at a sample."""
    series, odom = _recording(SHORT_BAG, coach)
    t0 = int(series[0].stamp_ns[0]) // 1_000_000_000 * 1_000_000_000
    t = (series[0].stamp_ns - t0) * 1e-9
    y = np.column_stack([s.accel_z_mps2 for s in series])
    if gap is not None:
        t, y = t[(t < gap[0]) | (t >= gap[1])], y[(t < gap[0]) | (t >= gap[1])]
    est = RoughnessEstimator(vehicle, PARAMS, 1000.0, 0.0025, 20.0,
                             history=History(tmp_path / f'h{step}', len(coach.sensors)))
    est.push_odometry((odom.stamp_ns - t0) * 1e-9, odom.distance_m, odom.speed_mps)
    for a in range(0, len(t), step):
        b = min(a + step, len(t))
        if switch_at is not None and a <= switch_at < b:
            est.push_imu(t[a:switch_at], y[a:switch_at])
            est.switch_model(est.prepare_model(to, None))
            a = switch_at
        est.push_imu(t[a:b], y[a:b])
    est.finish()
    return est, np.vstack([block[1] for block in est.history.blocks()])


def test_switch_model_is_chunk_invariant_and_adopts_the_new_model(coach, tmp_path):
    wrong, k = _wrong(coach), 1700        # the fade (3.7-4.7 s) clear of the bag's weld
    _, old = _per_wheel(coach, wrong, tmp_path, 50)
    est, switched = _per_wheel(coach, wrong, tmp_path, 50, k, coach)
    _, other = _per_wheel(coach, wrong, tmp_path, 137, k, coach)
    record = est.switches[0]
    assert (record.begin, record.fade_end - record.fade_begin) == (k, SWITCH_FADE_S * 1000)
    np.testing.assert_array_equal(switched, other)                 # any chunking
    np.testing.assert_array_equal(switched[:record.fade_begin], old[:record.fade_begin])
    assert np.abs(switched[record.fade_end:] - old[record.fade_end:]).max() > 1e-6
    assert est.vehicle == coach and est._switch is None and not record.abrupt
    assert record.chainage_m == pytest.approx(20.0 * record.t_s, abs=0.5)   # 20 m/s from 0
    # A filter restart in the middle of the fade ends it: the new model from then on.
    fade_s = (record.fade_begin + 300) * 1e-3
    est, _ = _per_wheel(coach, wrong, tmp_path, 50, k, coach, gap=(fade_s, fade_s + 0.2))
    assert est.counters.resets == 1 and est.switches[0].abrupt and est.vehicle == coach


def test_too_little_data_keeps_the_given_model_with_a_warning(coach):
    """120 m of data where the fit needs ~200 m: the given model stays, with the reason."""
    wrong = _wrong(coach)
    live = LiveEstimator(wrong, replace(PARAMS, calibration='auto'), 1000.0, 0.0025,
                         max_speed_mps=20.0, auto=AutoSettings(first_m=60.0, apply_delay_s=0.5))
    _feed(live, _recording(SHORT_BAG, coach))
    ok, message, values = live.calibration_status()
    assert live.auto.fits == 1 and live.estimator.switches == []
    assert live.estimator.vehicle == wrong
    assert not ok and message.startswith('kept: calibration: only')


# ------------------------------------------------------------------ auto, end to end
@pytest.fixture(scope='module')
def memo_fits():
    """The fit is a function of the segments: fitted once per distinct data (test time)."""
    fits = {}
    calibrate = live_module.calibrate

    def memo(spectra, f_hz, vehicle, track, **kw):
        digest = hashlib.sha256(repr((vehicle, track, kw)).encode())
        for cs in spectra:
            digest.update(cs.S.tobytes())
        key = digest.hexdigest()
        if key not in fits:
            fits[key] = calibrate(spectra, f_hz, vehicle, track, **kw)
        return fits[key]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(live_module, 'calibrate', memo)
        yield fits


def _auto(vehicle):
    # A fit applies 5 s of data after its data end (15 s by default: live, the fit's time):
    # the test feeds faster than real time and waits for it there.
    return LiveEstimator(vehicle, replace(PARAMS, calibration='auto'), 1000.0, 0.0025,
                         max_speed_mps=20.0, auto=AutoSettings(apply_delay_s=5.0))


@pytest.fixture(scope='module')
def auto_run(runs, memo_fits):
    """``auto`` on 900 m with the Hertz constant x1.25; the same with the two fixed models."""
    bag, vehicle = runs('default', length_m=900.0)
    recording = _recording(bag, vehicle)
    wrong = _wrong(vehicle)
    live = _auto(wrong)
    bins = _feed(live, recording)
    refs = {name: _feed(LiveEstimator(v, PARAMS, 1000.0, 0.0025, max_speed_mps=20.0),
                        recording, step_ns=1_000_000_000)
            for name, v in (('wrong', wrong), ('calibrated', live.estimator.vehicle))}
    return bag, vehicle, recording, live, bins, refs


def _aligned(*bins):
    """The bins of several runs of one rail on their common chainages."""
    index = [np.round(b.chainage_m / PARAMS.bin_m).astype(np.int64) for b in bins]
    common = np.intersect1d(index[0], index[1]) if len(index) == 2 else \
        np.intersect1d(np.intersect1d(index[0], index[1]), index[2])
    out = [common * PARAMS.bin_m]
    for b, i in zip(bins, index):
        out.append(b.roughness_m[np.searchsorted(i, common)])
    return out


def _zone(live, vehicle):
    """Where the wheels fade from one model to the other (chainage m), +-15 m."""
    x = live.estimator.switches[0].chainage_m
    offsets = vehicle.wheelset_offsets_m
    return x + min(offsets) - 15.0, x + max(offsets) + 15.0


@pytest.mark.slow
def test_auto_switches_to_the_fitted_model_without_a_jump(auto_run):
    bag, vehicle, _, live, bins, refs = auto_run
    [record] = live.estimator.switches
    assert not record.abrupt and 600.0 < record.chainage_m < 720.0
    truth_hertz = vehicle.contact.hertz_constant_n_per_m1p5
    assert live.estimator.vehicle.contact.hertz_constant_n_per_m1p5 == pytest.approx(
        truth_hertz, rel=0.08)
    ok, message, values = live.calibration_status()
    assert ok and message == f'applied at chainage {round(record.chainage_m, 1)} m'
    lo, hi = _zone(live, vehicle)
    defects = [d.chainage_m for d in load_scenario('default').defects]
    for rail in ('left', 'right'):
        x, auto, wrong, good = _aligned(bins[rail], refs['wrong'][rail], refs['calibrated'][rail])
        scale = np.nanstd(good[x > 100])
        before, zone, after = x < lo - 10, (x >= lo) & (x <= hi), (x > hi) & (x < x[-1] - 10)
        # Before: the wrong model's bins; after: the calibrated model's (measured 1 % rms:
        # the odometry scale found before the switch differs a little); through the fade:
        # between the two (measured <= 3 % of the rms outside; a switch to the warmed-up
        # filter without the fade: 37 %, to a cold one: 170 %).
        np.testing.assert_allclose(auto[before], wrong[before], rtol=0, atol=ROUNDING_M)
        assert np.sqrt(np.nanmean((auto[after] - good[after]) ** 2)) < 0.05 * scale
        outside = np.maximum(auto - np.maximum(wrong, good), np.minimum(wrong, good) - auto)
        assert np.nanmax(outside[zone]) < 0.1 * scale, rail
        # The bin-to-bin differences at each wheelset's switch are those of elsewhere.
        step, xs = np.diff(auto), x[1:]
        quiet = np.all([np.abs(xs - d) > 3.0 for d in defects], axis=0)

        def rms(a, b):
            k = (xs >= a) & (xs < b) & quiet & np.isfinite(step)
            return np.sqrt(np.mean(step[k] ** 2))
        elsewhere = np.median([rms(a, a + 10.0) for a in np.arange(100.0, x[-1] - 20.0, 10.0)
                               if a + 10.0 < lo - 10 or a > hi + 10])
        centre = record.chainage_m
        for offset in vehicle.wheelset_offsets_m:
            assert rms(centre + offset - 5.0, centre + offset + 5.0) < 1.5 * elsewhere


@pytest.mark.slow
def test_bins_after_the_switch_are_closer_to_the_truth(auto_run):
    bag, vehicle, _, live, bins, refs = auto_run
    truth = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
    defects = [d.chainage_m for d in load_scenario('default').defects]
    start = _zone(live, vehicle)[1] + 5.0
    worst = {}
    for name, run in (('auto', bins), ('wrong', refs['wrong'])):
        x, left, right = _aligned(run['left'], run['right'])
        keep = x >= start
        estimate = {'chainage_m': x[keep], 'left_m': left[keep], 'right_m': right[keep]}
        bridged = np.any([np.abs(x[keep] - d) < 2.0 for d in defects], axis=0)
        result = compare(estimate, truth, live.estimator.shortest_m,
                         PARAMS.longest_wavelength_m, edge_m=5.0, exclude=bridged)
        worst[name] = max(r['max_abs_level_error_db'] for r in result.values())
    # Measured: 0.35 dB against 6.2 dB with the Hertz constant x1.25 (at 12.5 cm).
    assert worst['auto'] < 1.5 and worst['wrong'] > 4.0, worst


@pytest.mark.slow
def test_auto_bins_do_not_depend_on_chunking(auto_run):
    _, vehicle, recording, live, bins, _ = auto_run
    series, _ = recording
    lo = min(int(s.stamp_ns[0]) for s in series)
    hi = max(int(s.stamp_ns[-1]) for s in series) + 1
    rng = np.random.default_rng(5)
    edges = [lo] + sorted(rng.integers(lo, hi, 400).tolist()) + [hi]
    other = _auto(live.auto.given[0])
    chunked = _feed(other, recording, edges_ns=edges)
    assert [s.begin for s in other.estimator.switches] == \
        [s.begin for s in live.estimator.switches]
    for rail, ref in bins.items():
        np.testing.assert_array_equal(chunked[rail].chainage_m, ref.chainage_m)
        np.testing.assert_allclose(chunked[rail].roughness_m, ref.roughness_m, rtol=0,
                                   atol=1e-9)


@pytest.mark.slow
def test_auto_refits_and_keeps_a_model_that_still_fits(auto_run):
    """Fits every 250 m here: the first switches; the re-fits, no clearly better, are kept."""
    _, _, recording, live, _, _ = auto_run
    settings = AutoSettings(first_m=250.0, every_m=250.0, window_m=250.0, apply_delay_s=2.0)
    other = LiveEstimator(live.auto.given[0], replace(PARAMS, calibration='auto'), 1000.0,
                          0.0025, max_speed_mps=20.0, auto=settings)
    _feed(other, recording, step_ns=1_000_000_000)
    assert other.auto.fits == 3 and len(other.estimator.switches) == 1
    assert other.auto.state == 'kept' and 'is not below 0.8 x the model in use' in \
        other.auto.reason
    ok, message, _ = other.calibration_status()
    assert ok and message.startswith('kept: the fit')
