"""The seed study's layout (4 sensors on the left rail) at speed: issue 13, item 4.

The cause of its short-wave overshoot, measured (docs/layout_results.md): with one side's
inputs only, the other rail's roughness leaks into the estimate where a one-sided axle box's
responses to the wheelset's roll (~158 Hz) and bounce (~166 Hz) cancel, ~161 Hz for the
Manchester coach (``discretize.uninstrumented_leak``, |M|^2 up to 3): +2.6 dB predicted in the
12.5 cm band at 20 m/s, +2.6 dB measured (seed_study against the same run with the right rail
smooth in the simulator); at 25-30 m/s the 16 cm band, +1.8..2.3 dB. At speed the brief wheel
flights add +1..2.5 dB in the 20 cm band (gone when the truth's flight stretches are bridged).

End to end (the default parameters; numbers of 2025 code, 1 km each):

- study_layout_fast (25 -> 30 m/s, ISO 3095 -3 dB, contact lost 1.0 % of wheel-distance,
  odometry 0.3 % long): worst band +2.47 dB (20 cm), correlation 0.981; with the leak
  equaliser applied per wheel (prototype) +1.86 dB, 0.981. Seed 2: +3.22 -> +2.46 dB.
- seed_study (20 m/s, -6 dB): worst +2.15 dB (12.5 cm), 0.966; equalised +1.34 dB, 0.964.
"""
import numpy as np
import pytest

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import EstimatorParams
from train_rough_ros.model import linear as mdl
from train_rough_ros.model.discretize import (LEAK_EQUALIZER_TAPS, leak_equalizer_taps,
                                              uninstrumented_leak)
from train_rough_ros.model.vehicle import load_vehicle

from conftest import VEHICLES

LEFT = [0, 2, 4, 6]            # the wheels the seed study instruments (inputs)


@pytest.fixture(scope='module')
def one_sided():
    """The reduced model of the 4-sensor coach."""
    return mdl.reduced_model(mdl.full_model(load_vehicle(VEHICLES /
                                                         'manchester_coach_4sensors.yaml')))


def test_the_other_rail_leaks_between_roll_and_bounce(one_sided):
    """The leak peaks above 1 between the wheelset's roll and bounce modes, small elsewhere.

    Away from the peak it is the kinematics of a rigid wheelset: the axle box (1 m out) sits
    outboard of the contact (0.75 m), so it moves by 7/6 r_left - 1/6 r_right, |M|^2 = 0.02.
    """
    f_hz = np.linspace(20.0, 320.0, 1201)
    leak = uninstrumented_leak(one_sided, LEFT, f_hz)
    peak = f_hz[np.argmax(leak, axis=0)]
    assert np.all((peak > 150.0) & (peak < 170.0)), peak
    assert leak.max(axis=0).min() > 1.0
    away = (f_hz < 120.0) | (f_hz > 220.0)
    assert np.allclose(leak[f_hz < 30.0], (1 / 7) ** 2, rtol=0.05)
    assert leak[away].max() < 0.06


def test_no_leak_and_no_equaliser_with_every_wheel_instrumented(reduced):
    """Eight sensors: nothing left out, nothing to equalise (the default layout unchanged)."""
    assert not uninstrumented_leak(reduced, range(8), [100.0, 161.0]).any()
    assert leak_equalizer_taps(reduced, range(8), 1000.0) is None


def test_equaliser_gain_follows_the_leak(one_sided):
    """Linear phase (symmetric), and gain ``(1 + leak)^-1/2`` within 0.03 where the leak is."""
    taps = leak_equalizer_taps(one_sided, LEFT, 1000.0)
    assert taps.shape == (4, LEAK_EQUALIZER_TAPS)
    assert np.allclose(taps, taps[:, ::-1])
    f_hz = np.array([50.0, 100.0, 140.0, 150.0, 170.0, 180.0, 250.0])
    n = 1 << 14
    response = np.abs(np.fft.rfft(taps, n, axis=1))
    measured = response[:, np.rint(f_hz * n / 1000.0).astype(int)].T
    expected = 1.0 / np.sqrt(1.0 + uninstrumented_leak(one_sided, LEFT, f_hz))
    assert np.abs(measured - expected).max() < 0.03


def _accuracy(runs, tmp_path, name):
    bag, vehicle = runs(name, length_m=1000.0)
    summary = process_bag(bag, vehicle, tmp_path / name, EstimatorParams(),
                          figure=False)
    return summary['accuracy']['left']


@pytest.mark.slow
def test_study_layout_at_speed_within_3_db(runs, tmp_path):
    """25-30 m/s with brief flights, 0.3 % odometry error: every band within 3 dB, r >= 0.95.

    Measured: worst band 1.9 dB (2.5 without the other rail's leak equalised), r 0.981;
    1.0 dB where the output says the estimate holds (``accuracy_valid``).
    """
    acc = _accuracy(runs, tmp_path, 'study_layout_fast')
    errors = np.abs(acc['level_error_db'])
    assert errors.max() <= 3.0, acc['level_error_db']
    assert acc['correlation'] >= 0.95


@pytest.mark.slow
def test_study_layout_at_20_mps_no_worse_than_before(runs, tmp_path):
    """The same layout at 20 m/s: worst band within 1.8 dB (1.3; 2.2 before), r >= 0.96 (0.966).

    The 12.5 cm band, +2.2 dB from the other rail's leak before, is equalised.
    """
    acc = _accuracy(runs, tmp_path, 'seed_study')
    assert np.abs(acc['level_error_db']).max() <= 1.8, acc['level_error_db']
    assert acc['correlation'] >= 0.96


def test_the_equalizer_streams_with_its_delay(one_sided):
    """Chunk-invariant; each row comes out with the stamp of the row ``delay`` before it.

    An impulse at one sample comes out centred at that sample's stamp; the flush hands out
    the last ``delay`` rows, none lost; an unknown input row spreads over the filter's span.
    """
    from train_rough_ros.estimation.leak import LeakEqualizer
    taps = leak_equalizer_taps(one_sided, [0, 2, 4, 6], 1000.0)
    n = 3000
    t = 0.001 * np.arange(n)
    r = np.zeros((n, 4))
    r[1500] = 1.0
    unknown = np.zeros((n, 4), dtype=bool)
    unknown[2500, 1] = True
    index = np.arange(n)

    def run(edges):
        eq = LeakEqualizer(taps)
        parts = [eq.run(t[a:b], r[a:b], unknown[a:b], None, index[a:b])
                 for a, b in zip(edges[:-1], edges[1:])] + [eq.flush()]
        return [np.concatenate([p[k] for p in parts]) for k in range(5)]
    one = run([0, n])
    chunked = run([0, 7, 800, 801, 2222, n])
    for a, b in zip(one, chunked):
        np.testing.assert_array_equal(a, b)
    stamps, rows, marks, _, indices = one
    np.testing.assert_array_equal(stamps, t)              # every row, once, in order
    np.testing.assert_array_equal(indices, index)
    assert int(np.argmax(np.abs(rows[:, 0]))) == 1500     # centred: the delay compensated
    spread = np.flatnonzero(marks[:, 1])
    assert spread.min() == 2500 - taps.shape[1] // 2 and spread.max() == 2500 + taps.shape[1] // 2
    assert not marks[:, 0].any()
