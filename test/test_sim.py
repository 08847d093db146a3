"""The forward simulator: rails, truth model, sensors. Truth is richer than the filter's model."""
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from train_rough_ros.model import linear as mdl
from train_rough_ros.sim.scenario import load_scenario, Sensors
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.sim.rails import Defect, synthesize_profile, target_level_db
from train_rough_ros.sim.truth import build_truth_system, static_equilibrium
from train_rough_ros.analysis.spectra import third_octave_centres_m, third_octave_levels_db
from train_rough_ros.model.vehicle import GRAVITY_MPS2

QUIET = Sensors(noise_std_mps2=0.0, bias_std_mps2=0.0)


def _short(**changes):
    base = replace(load_scenario('default'), length_m=60.0, defects=())
    return replace(base, **changes)


def test_profile_spectrum_matches_iso3095_target():
    dx = 0.001
    rng = np.random.default_rng(3)
    profile = synthesize_profile(400_000, dx, -6.0, rng)
    centres = third_octave_centres_m(1.0, 0.04)
    levels = third_octave_levels_db(profile, dx, centres, taper=False)
    target = target_level_db(centres, -6.0, 3.0, 0.01)
    assert len(centres) == 15
    assert np.abs(levels - target).max() < 1.0, np.round(levels - target, 2)


def test_static_contact_deflection_is_hertz(coach, full):
    system = build_truth_system(coach)
    u = static_equilibrium(system)
    delta = -system.G @ u
    p0 = full.static_wheel_load_n
    assert delta == pytest.approx((p0 / coach.contact.hertz_constant_n_per_m1p5) ** (2 / 3),
                                  rel=1e-9)


@pytest.mark.parametrize('speed_mps', [0.5, 20.0])
def test_smooth_track_reads_gravity_plus_bias(speed_mps):
    scenario = _short(random_roughness=False, length_m=speed_mps * 2.0,
                      speed=replace(load_scenario('default').speed, speed_mps=speed_mps))
    result = simulate(scenario)
    sigma = scenario.sensors.noise_std_mps2
    mean = result.accel_mps2.mean(axis=0)
    n = len(result.accel_mps2)
    assert np.abs(mean - GRAVITY_MPS2 - result.bias_mps2).max() < 5 * sigma / np.sqrt(n)
    assert result.accel_mps2.std(axis=0) == pytest.approx(np.full(8, sigma), rel=0.1)
    assert result.contact_loss_fraction == 0.0


def test_single_dip_reaches_wheelsets_in_order(coach):
    x_dip, length, v = 40.0, 0.02, 20.0
    scenario = _short(random_roughness=False, length_m=55.0, sensors=QUIET,
                      defects=(Defect(x_dip, 'left', 'squat', 0.2e-3, length),))
    result = simulate(scenario)
    fs = scenario.sensors.rate_hz
    left = [i for i, s in enumerate(coach.sensors) if s.side == 'left']
    # The sensor's anti-alias filter delays everything by its group delay (~1 ms).
    sos = signal.butter(scenario.sensors.aa_order, scenario.sensors.cutoff_hz, fs=fs,
                        output='sos')
    _, delay_samples = signal.group_delay(signal.sos2tf(sos), w=[1.0], fs=fs)
    onsets = []
    for i in left:
        response = np.abs(result.accel_mps2[:, i] - GRAVITY_MPS2)
        onsets.append(np.argmax(response > 0.05 * response.max()) / fs)
    expected = [(x_dip - coach.wheelset_offsets_m[coach.sensors[i].wheelset - 1]) / v
                + delay_samples[0] / fs for i in left]
    assert np.all(np.diff(onsets) > 0)
    for got, want in zip(onsets, expected):
        # The wheel meets the dip L/2 = 0.5 ms before its centre.
        assert abs(got - want) <= 1 / fs + length / (2 * v), (got, want)


def test_large_step_loses_contact_without_nan():
    bump = Defect(30.0, 'left', 'weld', 2e-3, 0.06, peak=True)
    result = simulate(_short(length_m=40.0, defects=(bump,)))
    assert np.all(np.isfinite(result.accel_mps2))
    assert result.contact_loss_fraction > 0
    assert result.contact_force_min_n.min() == 0.0
    # Where: from the 6 cm bump (29.97-30.03 m) on, never before it; the wheels that passed it
    # lift on both rails (the bump rolls the wheelset) and bounce on for metres.
    stretches = result.contact_loss_intervals
    passed = {w for w in range(8) if result.contact_loss_per_wheel[w] > 0}
    assert {wheel for wheel, _, _ in stretches} == passed >= {0, 1, 2, 3}
    assert all(29.97 <= start <= end for _, start, end in stretches), stretches[:4]
    # The stretches hold all the steps counted off the rail (speed constant: time ~ distance).
    step_m = result.scenario.speed.speed_mps / (result.scenario.internal_rate_hz)
    flown_m = sum(end - start + step_m for _, start, end in stretches)
    counted_m = result.contact_loss_per_wheel.sum() * result.scenario.length_m
    assert abs(flown_m / counted_m - 1) < 0.05, (flown_m, counted_m)


def _linear_response(vehicle, result, sensors):
    """Full linear model driven by the same contact profile, through the same sensor filter."""
    full = mdl.full_model(vehicle)
    ss = mdl.state_space(full)
    scenario = result.scenario
    fs_int = scenario.internal_rate_hz
    t = np.arange(0, result.duration_s + 1e-9, 1 / fs_int)
    x_w = scenario.start_chainage_m + scenario.speed.speed_mps * t[:, None] + np.repeat(
        vehicle.wheelset_offsets_m, 2)[None, :]
    r = np.column_stack([np.interp(x_w[:, w], result.rails.x_m, result.rails.contact_m[w % 2])
                         for w in range(8)])
    A, B, C, D, _ = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs_int, method='foh')
    _, y, _ = signal.dlsim((A, B, C, D, 1 / fs_int), r)
    sos = signal.butter(sensors.aa_order, sensors.cutoff_hz, fs=fs_int, output='sos')
    step = int(fs_int / sensors.rate_hz)
    return y[::step], signal.sosfilt(sos, y, axis=0)[::step]


@pytest.mark.parametrize('level_db, expect_agreement', [(-60.0, True), (0.0, False)])
def test_truth_differs_from_linear_model_except_for_tiny_roughness(
        coach, level_db, expect_agreement):
    defects = () if expect_agreement else (Defect(45.0, 'left', 'squat', 1.2e-3, 0.05),)
    scenario = _short(length_m=60.0, level_offset_db=level_db, sensors=QUIET, run_in_m=5.0,
                      defects=defects)
    result = simulate(scenario)
    truth = result.accel_mps2 - GRAVITY_MPS2
    raw, filtered = _linear_response(coach, result, scenario.sensors)
    n = min(len(truth), len(filtered))
    skip = int(1.0 * scenario.sensors.rate_hz)
    rms = np.sqrt(np.mean(truth[skip:n] ** 2))
    error = np.sqrt(np.mean((truth[skip:n] - filtered[skip:n]) ** 2)) / rms
    aa_effect = np.sqrt(np.mean((raw[skip:n] - filtered[skip:n]) ** 2)) / rms
    print(f"level {level_db} dB: truth vs linear {error:.4f}, AA effect {aa_effect:.3f}")
    assert aa_effect > 0.1  # the anti-alias filter matters at either level
    if expect_agreement:
        assert error < 0.05, error
    else:
        assert error > 0.15, error
