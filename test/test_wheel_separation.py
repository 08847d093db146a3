"""Wheel / rail separation (issue #16 items 2, 3): trackers on synthetic wheels on one rail.

Four wheels roll over one random rail (ISO 3095 level, band-limited at 4 cm as the
estimate is), each with its own tread roughness (ISO 3095 - 6 dB) and circumference
(2.890 m +- 2 mm); wheel 0 has an order-18 polygon of 40 um, wheel 1 a 50 mm fresh flat,
wheel 3 nothing. Each wheel's raw input adds a random walk (1 um per bin) and white noise
(1 um).
"""
import numpy as np
import pytest

from train_rough_ros.analysis.spectra import section_bands_m, third_octave_levels_db
from train_rough_ros.analysis.wheel_condition import wheel_condition
from train_rough_ros.estimation import quality
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.estimation.wheels import WheelParams, WheelProfileTracker
from train_rough_ros.sim.rails import synthesize_profile

BIN_M = 0.01
SHORTEST_M = 0.04
NOMINAL_M = 2.89
CIRCUMFERENCES_M = (2.890, 2.8915, 2.8885, 2.892)
FLAT_AT_M, FLAT_LENGTH_M = 1.0, 0.05
N_BINS = 60_000                 # 600 m: 120 m warm-up, then ~165 revolutions
SETTLED = slice(20_000, None)   # after the warm-up and a window of learning


def wheel_spectrum(c_m, rng, tread_db=-6.0, polygons=(), flat=None, fine=4096):
    """Harmonics (rfft / n) of one wheel's profile, band-limited at SHORTEST_M."""
    ds = c_m / fine
    s = np.arange(fine) * ds
    profile = np.zeros(fine)
    if tread_db is not None:
        profile += synthesize_profile(fine, ds, tread_db, rng, longest_m=c_m,
                                      shortest_m=SHORTEST_M)
    for order, amplitude, phase in polygons:
        profile += amplitude * np.cos(2 * np.pi * order * s / c_m + phase)
    if flat is not None:            # what the contact sees of a fresh flat (sim/wheels.py)
        at, length = flat
        u = (s - at + c_m / 2) % c_m - c_m / 2
        radius = c_m / (2 * np.pi)
        profile += np.where(np.abs(u) < length / 2, -(length / 2 - np.abs(u)) ** 2
                            / (2 * radius), 0.0)
    spectrum = np.fft.rfft(profile) / fine
    spectrum[np.arange(len(spectrum)) > c_m / SHORTEST_M] = 0.0
    return spectrum


def wheel_at(spectrum, c_m, x_m, over=16):
    """The wheel's profile at the chainages (rolled distance = chainage)."""
    fine = 2 * (len(spectrum) - 1) * over
    padded = np.zeros(fine // 2 + 1, complex)
    padded[:len(spectrum)] = spectrum
    table = np.fft.irfft(padded, fine) * fine
    u = ((x_m / c_m) % 1.0) * fine
    return np.interp(u, np.arange(fine + 1), np.concatenate([table, table[:1]]))


def bandlimited(profile, shortest_m=SHORTEST_M):
    """The profile without wavelengths below ``shortest_m``."""
    spectrum = np.fft.rfft(profile)
    spectrum[np.fft.rfftfreq(len(profile), BIN_M) > 1 / shortest_m] = 0.0
    return np.fft.irfft(spectrum, len(profile))


def scenario(seed, wheels, n_bins=N_BINS, rail_extra=None):
    """(rail, raw inputs (wheels, n), wheel truths (wheels, n)) for ``wheels`` spectra."""
    rng = np.random.default_rng(seed)
    rail = bandlimited(synthesize_profile(n_bins, BIN_M, 0.0, rng, longest_m=3.0,
                                          shortest_m=0.02))
    if rail_extra is not None:
        rail = rail + rail_extra
    x = BIN_M * np.arange(n_bins)
    truths = np.array([np.zeros(n_bins) if w is None else wheel_at(w, c, x)
                       for c, w in zip(CIRCUMFERENCES_M, wheels)])
    drift = np.cumsum(rng.normal(0.0, 1e-6, (len(wheels), n_bins)), axis=1)
    return rail, rail + truths + drift + rng.normal(0.0, 1e-6, (len(wheels), n_bins)), truths


def track(y, chunk=1000, flags=None, params=None, first=0):
    """Feed one wheel's bins in chunks; return (tracker, first bin, values, flags)."""
    tracker = WheelProfileTracker(NOMINAL_M, BIN_M, 0.0, params or WheelParams())
    flags = np.zeros(len(y), np.uint8) if flags is None else flags
    parts = [tracker.add(first + a, y[a:a + chunk], flags[a:a + chunk])
             for a in range(0, len(y), chunk)]
    parts.append(tracker.flush())
    position = parts[0][0]
    for start, values, _ in parts:      # one contiguous run of released bins
        assert start == position
        position += len(values)
    return (tracker, parts[0][0], np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]))


def rail_levels(profile):
    """1/3-octave levels (4 cm .. 1 m) of a fused profile band-passed as the rail's."""
    taps = bandpass_taps(BIN_M, 3.0, SHORTEST_M)
    bands = section_bands_m(SHORTEST_M, 1.0)
    return bands, third_octave_levels_db(apply_bandpass(profile, taps)[SETTLED], BIN_M, bands)


@pytest.fixture(scope='module')
def four_wheels():
    """The module docstring's scenario, each wheel through its tracker (chunks of 1000)."""
    rng = np.random.default_rng(11)
    wheels = [wheel_spectrum(CIRCUMFERENCES_M[0], rng, polygons=[(18, 40e-6, 0.3)]),
              wheel_spectrum(CIRCUMFERENCES_M[1], rng, flat=(FLAT_AT_M, FLAT_LENGTH_M)),
              wheel_spectrum(CIRCUMFERENCES_M[2], rng), None]
    rail, raw, truths = scenario(12, wheels)
    runs = [track(y) for y in raw]
    return dict(rail=rail, raw=raw, truths=truths, wheels=wheels,
                trackers=[r[0] for r in runs], out=np.array([r[2] for r in runs]))


def test_circumference_is_found_from_the_data(four_wheels):
    for tracker, c_m, wheel in zip(four_wheels['trackers'], CIRCUMFERENCES_M,
                                   four_wheels['wheels']):
        estimate = tracker.estimate()
        if wheel is None:       # nothing turns with it: the nominal, not detected
            assert not estimate.detected
            # from 1 m down (orders 1, 2 hold the filter's drift, slow from one revolution
            # to the next: it passes for periodic)
            subtracted = estimate.gain * estimate.harmonic_amplitude_m
            assert np.max(subtracted[3:]) < 3e-6
            continue
        assert estimate.detected
        assert abs(estimate.circumference_m / c_m - 1) < 2e-4        # 0.02 %
        assert abs(estimate.circumference_m - c_m) < 5 * estimate.circumference_std_m + 1e-6


def test_the_polygon_is_found_on_its_wheel(four_wheels):
    conditions = [wheel_condition(t.estimate(), SHORTEST_M) for t in four_wheels['trackers']]
    assert conditions[0].polygon_order == 18 and conditions[0].polygon_found
    assert abs(conditions[0].polygon_amplitude_m - 40e-6) < 4e-6
    for c in conditions[2:]:
        assert c.polygon_order != 18 or not c.polygon_found


def test_the_flat_is_found_on_its_wheel_only(four_wheels):
    conditions = [wheel_condition(t.estimate(), SHORTEST_M) for t in four_wheels['trackers']]
    assert [len(c.flats) for c in conditions] == [0, 1, 0, 0]
    flat = conditions[1].flats[0]
    c_m = CIRCUMFERENCES_M[1]
    depth_m = FLAT_LENGTH_M ** 2 / (8 * c_m / (2 * np.pi))        # fresh flat, 0.68 mm
    assert abs(flat.depth_m / depth_m - 1) < 0.3
    assert abs(flat.length_m / FLAT_LENGTH_M - 1) < 0.15
    revolutions = (flat.chainage_m - FLAT_AT_M) / c_m
    assert abs(revolutions - round(revolutions)) * c_m < 0.01   # where it strikes


def test_rail_bands_after_separation_are_the_rails(four_wheels):
    bands, truth = rail_levels(four_wheels['rail'])
    _, separated = rail_levels(four_wheels['out'].mean(axis=0))
    _, raw = rail_levels(four_wheels['raw'].mean(axis=0))
    assert np.max(np.abs(separated - truth)) < 1.0
    # Without the separation the polygon's band (16 cm) and the flat's short bands are off
    # by several dB (measured: 9-10 dB at 16 cm, 6-11 dB at 4-10 cm).
    assert raw[np.argmin(np.abs(bands - 0.16))] - truth[np.argmin(np.abs(bands - 0.16))] > 5
    assert np.max(raw - truth) > 5


def test_the_wheel_spectrum_matches_its_truth(four_wheels):
    tracker, truth = four_wheels['trackers'][2], four_wheels['wheels'][2]
    c_m = CIRCUMFERENCES_M[2]
    cond = wheel_condition(tracker.estimate(), SHORTEST_M)
    amp = 2 * np.abs(truth)
    k = np.arange(len(amp))
    for centre, level, resolved in zip(cond.band_centres_m, cond.band_levels_db,
                                       cond.resolved):
        lo, hi = centre * 2 ** (-1 / 6), centre * 2 ** (1 / 6)
        inside = (k > 0) & (c_m / np.maximum(k, 1) >= lo) & (c_m / np.maximum(k, 1) < hi)
        if not resolved or centre > 1.0:        # the longest: the filter's drift
            continue
        true_db = 10 * np.log10(np.sum(amp[inside] ** 2 / 2) / 1e-12)
        assert abs(level - true_db) < 3.0, (centre, level, true_db)


def test_without_wheels_nothing_changes():
    rail, raw, _ = scenario(21, [None] * 4)
    out = np.array([track(y)[2] for y in raw])
    _, separated = rail_levels(out.mean(axis=0))
    _, unseparated = rail_levels(raw.mean(axis=0))
    assert np.max(np.abs(separated - unseparated)) < 0.2


def test_same_output_for_any_chunking():
    rng = np.random.default_rng(5)
    wheel = wheel_spectrum(CIRCUMFERENCES_M[1], rng, polygons=[(18, 40e-6, 0.0)],
                           flat=(FLAT_AT_M, 0.04))
    _, raw, _ = scenario(6, [wheel], n_bins=30_000)
    y = raw[0].copy()
    y[16_000:16_010] = np.nan
    flags = np.zeros(len(y), np.uint8)
    flags[15_000:15_030] = quality.WHEEL_FLIGHT
    a = track(y, 1000, flags, first=700)
    b = track(y, 37, flags, first=700)
    assert a[1] == b[1] == 700 and len(a[2]) == len(b[2]) == len(y)
    np.testing.assert_array_equal(a[3], b[3])
    np.testing.assert_array_equal(a[3], flags)                  # flags pass through
    np.testing.assert_allclose(a[2], b[2], rtol=0, atol=1e-15)
    assert np.isnan(a[2][16_000:16_010]).all()
    assert a[0].estimate().circumference_m == b[0].estimate().circumference_m


def test_the_warm_up_holds_then_releases():
    _, raw, _ = scenario(7, [None], n_bins=14_000)
    tracker = WheelProfileTracker(NOMINAL_M, BIN_M, 0.0, WheelParams(warmup_m=100.0))
    assert len(tracker.add(123, np.zeros(0))[1]) == 0        # no bins: no start either
    first, values, _ = tracker.add(0, raw[0][:9_000])
    assert len(values) == 0 and tracker.released_up_to == 0
    first, values, _ = tracker.add(9_000, raw[0][9_000:11_000])
    assert first == 0 and len(values) == 11_000 and tracker.released_up_to == 11_000
    first, values, flags = tracker.add(11_500, raw[0][11_500:12_000])   # 500 bins skipped
    assert first == 11_000 and len(values) == 1_000
    assert np.isnan(values[:500]).all() and (flags[:500] == quality.NO_DATA).all()
    short = WheelProfileTracker(NOMINAL_M, BIN_M, 0.0)
    assert len(short.add(0, raw[0][:2_000])[1]) == 0
    first, values, _ = short.flush()                  # too short to learn: as it came
    np.testing.assert_allclose(values, raw[0][:2_000], atol=1e-15)


def test_rail_defects_are_not_taken_for_the_wheel():
    n = 40_000
    x = BIN_M * np.arange(n)
    welds = np.zeros(n)
    at_m = np.arange(130.0, 400.0, 7.3)             # a squat every 7.3 m, 0.3 mm deep
    for c in at_m:
        xi = (x - c) / 0.05
        welds -= 3e-4 * np.where(np.abs(xi) < 0.5, np.cos(np.pi * xi) ** 2, 0.0)
    rng = np.random.default_rng(8)
    wheel = wheel_spectrum(CIRCUMFERENCES_M[0], rng, polygons=[(18, 40e-6, 0.3)])
    at = np.round(at_m / BIN_M).astype(int)
    errors = []
    for extra in (welds, None):
        _, raw, truths = scenario(9, [wheel, None], n_bins=n, rail_extra=extra)
        for y, truth in zip(raw, truths):
            tracker, _, out, _ = track(y)
            assert wheel_condition(tracker.estimate(), SHORTEST_M).flats == []
            errors.append(((y - out) - truth)[at])    # taken for the wheel, minus the wheel
    # The squats stay in the rail's part: what is taken for the wheel at them moves by
    # less than 5 % of their depth (measured: 0.6 %; 0.5 % for 0.1 mm, 0.2 % for 1 mm).
    assert np.max(np.abs(errors[0] - errors[2])) < 0.05 * 3e-4
    assert np.max(np.abs(errors[1] - errors[3])) < 0.05 * 3e-4


def test_no_false_flats_on_wheels_without_one():
    found = 0
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        level = rng.uniform(-6, 6)
        orders = rng.choice(np.arange(1, 21), 5, replace=False)
        polygons = [(int(o), float(rng.uniform(5e-6, 40e-6)), float(rng.uniform(0, 6.3)))
                    for o in orders]
        wheel = wheel_spectrum(CIRCUMFERENCES_M[0], rng, tread_db=level, polygons=polygons)
        _, raw, _ = scenario(200 + seed, [wheel], n_bins=25_000)
        tracker = track(raw[0], chunk=5000)[0]
        found += len(wheel_condition(tracker.estimate(), SHORTEST_M).flats)
    assert found == 0


def test_memory_is_bounded_on_a_long_feed():
    rng = np.random.default_rng(3)
    wheel = wheel_spectrum(CIRCUMFERENCES_M[0], rng, polygons=[(18, 40e-6, 0.3)])
    _, raw, _ = scenario(4, [wheel], n_bins=200_000)
    tracker = WheelProfileTracker(NOMINAL_M, BIN_M, 0.0)
    sizes = []
    for a in range(0, 200_000, 2000):
        tracker.add(a, raw[0][a:a + 2000])
        sizes.append(len(tracker.buf) + tracker.profile.revs.size)
    assert max(sizes[-50:]) <= max(sizes[10:20]) + 4096 and len(tracker.buf) < 12_000
    assert abs(tracker.estimate().circumference_m / CIRCUMFERENCES_M[0] - 1) < 2e-5


def test_the_compiled_kernels_are_the_numpy_reference():
    """The tracker's numba loops give what the numpy forms they replace give (float noise)."""
    from train_rough_ros.estimation import wheels
    rng = np.random.default_rng(21)
    seg = np.cumsum(rng.normal(0.0, 1e-6, 900)) + rng.normal(0.0, 1e-6, 900)
    seg[400:420] = np.nan
    u = 300.3 + np.arange(290) * 0.9987
    period = 289.2
    d = wheels.drift_removed(seg, period)
    taps, w = wheels._lanczos_weights(u)
    np.testing.assert_allclose(
        wheels._resample_revolution(seg, u, period, wheels.MIN_VALID_FRACTION),
        np.sum(d[taps] * w, axis=1), rtol=0, atol=1e-18)
    V = rng.normal(0.0, 1e-6, (64, 290))
    V[3, 10:40] = np.nan
    V[7, 100] = 1e-4                                   # an outlier
    profile = wheels._Profile(290, 64, 5.0, 3, 8)
    used, mean, frac = profile._robust(V)
    finite = np.isfinite(V)
    med = wheels._column_median(V, finite)
    resid = np.abs(np.where(finite, V, 0.0) - med[None, :])
    out = finite & (resid > 5.0 * 1.4826 * np.median(resid[finite]))
    grown = out.copy()
    for s in range(1, 4):
        grown |= np.roll(out, s, axis=1) | np.roll(out, -s, axis=1)
    np.testing.assert_array_equal(used, finite & ~grown)
    assert not used[7, 97:104].any()
    cnt = used.sum(axis=0)
    np.testing.assert_allclose(mean, np.where(used, V, 0.0).sum(axis=0) / cnt, rtol=1e-14)
    np.testing.assert_allclose(frac, used.mean(axis=1), rtol=0, atol=0)
    for n in (1, 2, 63, 64):
        x = rng.normal(size=n)
        assert wheels._median(x) == np.median(x)


def flat_wheel(n_bins=30_000, seed=31):
    """One wheel with a 50 mm flat (and tread roughness) over the rail: its raw input."""
    rng = np.random.default_rng(seed)
    wheel = wheel_spectrum(CIRCUMFERENCES_M[1], rng, flat=(FLAT_AT_M, FLAT_LENGTH_M))
    _, raw, _ = scenario(seed + 1, [wheel], n_bins=n_bins)
    return raw[0]


def test_a_flat_wheel_leaves_its_strikes_out_when_told():
    from train_rough_ros.estimation.wheel_flats import MASK_AFTER_M, STRIKE_BEFORE_M
    y = flat_wheel()

    def run(chunk, mask):
        tracker = WheelProfileTracker(NOMINAL_M, BIN_M, 0.0, mask_strikes=mask)
        parts = [tracker.add(a, y[a:a + chunk]) for a in range(0, len(y), chunk)]
        parts.append(tracker.flush())
        return (tracker, np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))
    plain, out, flags = run(1000, False)
    masked, out_m, flags_m = run(1000, True)
    _, out_b, flags_b = run(37, True)
    np.testing.assert_array_equal(flags_m, flags_b)                  # chunk invariant
    np.testing.assert_allclose(out_m, out_b, rtol=0, atol=1e-15)
    assert not flags.any() and np.isfinite(out).all()
    flats = masked.estimate().flats
    assert len(flats) == 1 and flats[0].masked_from_m == 0.0        # found at the warm-up
    c_m = masked.estimate().circumference_m
    after = (BIN_M * np.arange(len(y)) - flats[0].chainage_m + STRIKE_BEFORE_M) % c_m \
        - STRIKE_BEFORE_M
    left_out = after <= MASK_AFTER_M
    np.testing.assert_array_equal(np.isnan(out_m), left_out)
    assert (flags_m[left_out] == quality.WHEEL_FLIGHT).all() and not flags_m[~left_out].any()
    assert masked.estimate().masked_bins == left_out.sum()
    np.testing.assert_array_equal(out_m[~left_out], out[~left_out])  # still learned from
    assert abs(flats[0].chainage_m - plain.estimate().flats[0].chainage_m) < 1e-9


def test_a_flat_that_throws_the_wheel_is_found_by_its_flights():
    """The dip too shallow to see, but the wheel thrown at the same phase every revolution."""
    from train_rough_ros.estimation.wheel_flats import FLIGHT_SEARCH_M, FlatParams
    rng = np.random.default_rng(41)
    c_m = CIRCUMFERENCES_M[2]
    wheel = wheel_spectrum(c_m, rng, polygons=[(18, 40e-6, 0.3)])
    _, raw, _ = scenario(42, [wheel], n_bins=40_000)
    x = BIN_M * np.arange(40_000)
    after = (x - 1.5) % c_m
    revolution = np.floor((x - 1.5) / c_m).astype(int)
    thrown = (after > 0.08) & (after < 0.14) & (revolution % 2 == 0)   # every other one
    flags = np.where(thrown, quality.WHEEL_FLIGHT, 0).astype(np.uint8)
    tracker = track(raw[0], flags=flags)[0]
    flats = tracker.estimate().flats
    assert len(flats) == 1 and flats[0].found_by == 'flights'
    # half the revolutions; per 1 cm phase point less (the circumference's error smears it)
    assert FlatParams().flight_fraction <= flats[0].flight_fraction <= 0.55
    before = (1.58 - flats[0].chainage_m) % c_m                # placed before its flights
    assert before <= FLIGHT_SEARCH_M + 0.01
    # the same wheel thrown at random phases: no flat
    random_flags = np.where(rng.random(40_000) < 0.02, quality.WHEEL_FLIGHT, 0).astype(np.uint8)
    assert track(raw[0], flags=random_flags)[0].estimate().flats == []
