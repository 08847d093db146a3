"""Where the estimate holds: the flags' plumbing, the filter's contact force, wheel flight.

The flags travel with each wheel's samples onto the chainage grid and into ``roughness.csv``
(``left_valid``, ``right_valid``) and ``quality.csv``; wheel flight is judged against the
simulator's ``truth/contact_loss.csv`` (its nonlinear contact, which the filter never reads).
"""
import numpy as np
import pytest

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation import quality
from train_rough_ros.estimation.binning import ChainageBinner, WheelGrid
from train_rough_ros.estimation.contact import deflection_readout
from train_rough_ros.estimation.estimator import filter_model
from train_rough_ros.estimation.params import load_params
from train_rough_ros.evaluation.accuracy import load_profile_csv
from train_rough_ros.io.csvio import read_quality_csv
from train_rough_ros.model import linear as mdl

from conftest import ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')


def test_a_left_out_samples_flags_reach_the_bins_it_is_bridged_over():
    grid = WheelGrid(bin_m=0.1, origin_m=0.0, max_gap_m=0.5)
    x = np.array([0.05, 0.15, 0.25, 0.35, 0.45])
    r = np.array([1.0, 2.0, np.nan, 4.0, 5.0])             # the third is missing ...
    flags = np.array([0, 0, quality.BLANKED, 0, 0], np.uint8)
    first, values, bin_flags = grid.add(x, r, flags)
    bins_m = 0.1 * (first + np.arange(len(values)))
    assert np.isfinite(values).all()                         # ... and bridged
    between = (bins_m > 0.15) & (bins_m < 0.35)
    assert (bin_flags[between] == quality.BLANKED).all() and not bin_flags[~between].any()


def test_flags_do_not_depend_on_the_chunking():
    rng = np.random.default_rng(5)
    n = 20_000
    x = 10.0 + 0.02 * np.arange(n)                           # 2 cm per sample
    r = rng.normal(0, 1e-6, (n, 2))
    r[5000:5030, 0] = np.nan
    flags = np.zeros((n, 2), np.uint8)
    flags[:300] |= quality.STARTUP
    flags[9000:9004, 1] |= quality.WHEEL_FLIGHT
    flags[5000:5030, 0] |= quality.BLANKED
    moving = np.ones(n, bool)
    moving[12000:12100] = False
    taps = np.array([0.25, 0.5, 0.25])

    def binned(edges):
        binner = ChainageBinner([0, 2], {0: 0.0, 2: 2.5}, {0: 1.0, 2: 1.0}, 0.01, 9.0, 0.05,
                                taps)
        out = []
        for a, b in zip(edges[:-1], edges[1:]):
            binner.add(x[a:b], r[a:b], moving[a:b], flags[a:b])
            got = binner.advance(float(x[b - 1]))
            out += [got['left'].flags] if 'left' in got else []
        got = binner.flush()
        out += [got['left'].flags] if 'left' in got else []
        return np.concatenate(out)
    one = binned([0, n])
    chunked = binned([0] + sorted(rng.integers(1, n - 1, 40).tolist()) + [n])
    np.testing.assert_array_equal(one, chunked)
    for bit in (quality.STARTUP, quality.WHEEL_FLIGHT, quality.BLANKED,
                quality.SPEED_BELOW_MINIMUM):
        assert (one & bit).any(), quality.REASONS[bit]


def test_the_stretch_record_does_not_depend_on_the_chunking():
    x = 0.01 * np.arange(10_000)
    flags = np.zeros(len(x), np.uint8)
    flags[100:200] = quality.STARTUP
    flags[3000:3004] = quality.WHEEL_FLIGHT
    flags[3010:3012] = quality.WHEEL_FLIGHT              # 6 cm on: the same stretch
    flags[5000:5010] = quality.WHEEL_FLIGHT
    keep = np.ones(len(x), bool)
    keep[7000:7500] = False                              # bins never handed out: no data

    def record(edges):
        recorder = quality.StretchRecorder(0.01)
        out = []
        for a, b in zip(edges[:-1], edges[1:]):
            k = keep[a:b]
            recorder.push(x[a:b][k], flags[a:b][k], flags[a:b][k] == 0)
            out += recorder.closed()
        return out + recorder.finish(), recorder.valid_fraction
    one, fraction = record([0, len(x)])
    assert record([0, 2999, 3005, 3011, 7200, len(x)]) == (one, fraction)
    assert [(round(a, 3), round(b, 3), why) for a, b, why in one] == [
        (0.995, 1.995, 'startup'), (29.995, 30.115, 'wheel_flight'),
        (49.995, 50.095, 'wheel_flight'), (69.995, 74.995, 'no_data')]
    assert fraction == pytest.approx(1.0 - 116 / 9500)


def test_the_filters_contact_deflection_is_the_models(coach):
    """The readout on the Tustin state gives the contact deflection ``r - G u`` of the model.

    Against the continuous model's own deflection response to the wheel's roughness, within
    2 % from 2 to 60 Hz (below the wheelset resonance): the prewarped contact stiffness of the
    discrete model is undone.
    """
    inputs = (0, 1, 2, 3, 4, 5, 6, 7)
    linear, ss = filter_model(coach, 'reduced', 1000.0, 'tustin_prewarped', inputs)
    xi = deflection_readout(linear, ss, inputs)
    n = ss.A.shape[0]
    continuous = mdl.state_space(linear, list(inputs))
    C_delta = np.hstack([-linear.G_contact, np.zeros_like(linear.G_contact)])
    for f_hz in (2.0, 20.0, 60.0):
        z = np.exp(2j * np.pi * f_hz / 1000.0)
        # z-domain: x = (zI - A)^-1 B p, then delta = Xi_x x + Xi_p p.
        x_per_p = np.linalg.solve(z * np.eye(n) - ss.A, ss.B)
        discrete = xi[:, :n] @ x_per_p + xi[:, n:]
        s = 2j * np.pi * f_hz
        exact = C_delta @ np.linalg.solve(s * np.eye(n) - continuous.A, continuous.B) + \
            np.eye(len(inputs))
        assert np.abs(discrete - exact).max() < 0.02 * np.abs(exact).max(), f_hz


def test_roughness_csv_says_where_it_holds(coach, tmp_path):
    """The committed bag through ``process``: validity columns, ``quality.csv``, the summary.

    Readers that select ``roughness.csv``'s columns by name keep working; the first 4 m are
    start-up, the squat's wheel flight (right rail, 90 m) is a stretch of its own.
    """
    summary = process_bag(ROOT / 'bags' / 'default_short', coach, tmp_path / 'out', PARAMS,
                          figure=False)
    table = load_profile_csv(tmp_path / 'out' / 'roughness.csv')
    assert {'chainage_m', 'left_m', 'right_m', 'left_valid', 'right_valid'} <= set(table)
    x = table['chainage_m']
    assert not table['left_valid'][x < x[0] + 4.0].any()
    assert table['left_valid'][(x > x[0] + 6.0) & (x < 120.0)].all()
    rows = read_quality_csv(tmp_path / 'out' / 'quality.csv')
    flights = [(a, b, rail) for a, b, rail, why in rows if why == 'wheel_flight']
    assert len(flights) == 1 and flights[0][2] == 'right' and flights[0][0] < 90.0 < flights[0][1]
    for rail in ('left', 'right'):
        fraction = summary['quality'][rail]['valid_fraction']
        assert fraction == pytest.approx(np.mean(table[f'{rail}_valid']), abs=0.01)
        assert summary['quality'][rail]['invalid_m_by_reason']['startup'] > 8.0   # both ends


@pytest.mark.slow
def test_brief_wheel_flights_are_flagged(runs, tmp_path):
    """The seed layout at 27 m/s, ISO 3095 -4.5 dB: wheels off the rail 0.3 % of the time.

    Measured: all 60 of the truth's contact losses longer than 2 cm lie in a flagged stretch,
    0.4 % of the rail is flagged for flight farther than 10 cm from any (bounds: 90 %, 2 %).
    """
    bag, vehicle = runs('brief_flights', length_m=300.0)
    summary = process_bag(bag, vehicle, tmp_path / 'out', PARAMS, figure=False)
    scores = summary['quality_accuracy']['left']
    assert scores['true_flights_longer_than_2cm'] >= 30, scores
    assert scores['flights_flagged'] >= 0.9, scores
    assert scores['flight_flagged_without_truth'] <= 0.02, scores
