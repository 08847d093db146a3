"""The forward simulator: rails, truth model, sensors. Truth is richer than the filter's model."""
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal
import yaml

from train_rough_ros.model import linear as mdl
from train_rough_ros.model.linear import Track
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario, Sensors
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.sim.rails import Defect, synthesize_profile, target_level_db
from train_rough_ros.sim.track_line import TrackVariation, Void, Zone, void_span_m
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


# --- a track whose support stiffness varies along the line (sim/track_line.py) -------------

BALLASTED = Track()        # the values of config/tracks/ballasted.yaml


def _reference_run():
    """12 m with roughness and one squat: the run fingerprinted before the track could vary."""
    return _short(length_m=12.0, run_in_m=2.0, level_offset_db=-6.0,
                  defects=(Defect(8.0, 'left', 'squat', 0.1e-3, 0.05),))


def _fingerprint(accel):
    return [accel[:, 0].sum(), ((accel - accel.mean(axis=0)) ** 2).sum(), accel[301, 1],
            accel[457, 5], accel[599, 7]]


@pytest.mark.parametrize('track, expected', [
    (None, [5901.67727788263, 776306.5747482738, 2.84058094852447, 10.037227084090322,
            10.008888686335176]),
    (BALLASTED, [5924.54664013181, 6192.919983617694, 7.97038271765999, 10.03729481697799,
                 10.008894395145157]),
])
def test_without_track_variation_the_truth_is_as_before(track, expected):
    """The numbers the simulator gave before the varying track existed, to 1e-12."""
    result = simulate(replace(_reference_run(), track=track))
    assert _fingerprint(result.accel_mps2) == pytest.approx(expected, rel=1e-12, abs=0)
    if track is not None:
        # A variation that varies nothing goes through the varying path: the same bits.
        same = simulate(replace(_reference_run(), track=track, track_variation=TrackVariation()))
        assert np.array_equal(same.accel_mps2, result.accel_mps2)


def _smooth_track(**variation):
    return _short(random_roughness=False, length_m=40.0, sensors=QUIET, track=BALLASTED,
                  track_variation=TrackVariation(**variation))


def test_start_is_in_equilibrium_on_the_stiffness_under_the_wheels():
    zone = Zone(from_m=-1000.0, to_m=1000.0, pad_factor=3.0, ballast_factor=4.0)
    result = simulate(replace(_smooth_track(zones=(zone,)), length_m=10.0))
    assert np.abs(result.accel_mps2 - GRAVITY_MPS2).max() < 1e-6


def _amplitude_at(result, frequency_hz):
    """Amplitude spectrum of every sensor (m/s^2), Hann window, at ``frequency_hz``."""
    fs = result.scenario.sensors.rate_hz
    data = result.accel_mps2[int(0.5 * fs):]            # past the start
    data = (data - data.mean(axis=0)) * np.hanning(len(data))[:, None]
    spectrum = 2 * np.abs(np.fft.rfft(data, axis=0)) / np.hanning(len(data)).sum()
    f = np.fft.rfftfreq(len(data), 1 / fs)
    return spectrum, f, spectrum[np.argmin(np.abs(f - frequency_hz))]


@pytest.mark.parametrize('spacing_m', [0.6, 0.65])
def test_sleeper_passing_makes_a_line_at_v_over_spacing_on_a_smooth_rail(spacing_m):
    v = 20.0
    noisy = Sensors()                                  # as recorded: noise and bias
    modulated = simulate(replace(_smooth_track(pad_modulation=0.05,
                                               sleeper_spacing_m=spacing_m), sensors=noisy))
    flat = simulate(replace(_smooth_track(sleeper_spacing_m=spacing_m), sensors=noisy))
    spectrum, f, line = _amplitude_at(modulated, v / spacing_m)
    _, _, nothing = _amplitude_at(flat, v / spacing_m)
    band = (f > 5.0) & (f < 300.0)
    assert np.all(np.abs(f[band][np.argmax(spectrum[band], axis=0)] - v / spacing_m) < 1.0)
    assert np.all(line > 0.5) and np.all(nothing < 0.02), (line, nothing)


def test_a_voided_sleeper_jolts_each_wheel_where_it_passes(coach):
    v, void = 20.0, Void(chainage_m=30.0, sleepers=2, factor=0.3)
    result = simulate(replace(_smooth_track(voids=(void,)), length_m=45.0))
    start_m, end_m = void_span_m(void, 0.6, 0.0)
    fs = result.scenario.sensors.rate_hz
    t_s = np.arange(len(result.accel_mps2)) / fs
    offsets_m = coach.wheelset_offsets_m
    first_s = (start_m - 0.5 - max(offsets_m)) / v            # before the first wheel meets it
    for i, sensor in enumerate(coach.sensors):
        response = np.abs(result.accel_mps2[:, i] - GRAVITY_MPS2)
        x_m = v * t_s + offsets_m[sensor.wheelset - 1]       # where this sensor's wheel is
        assert response[t_s < first_s].max() < 1e-6
        assert response.max() > 5.0                          # a jolt, not a ripple
        # It jumps where its own wheel meets the voided sleepers, and peaks as it leaves them.
        assert abs(x_m[np.argmax(response > 0.1 * response.max())] - start_m) < 0.3
        assert start_m < x_m[np.argmax(response)] < end_m + 0.6, sensor.name


def test_truth_files_hold_the_track_along_the_line(tmp_path):
    void = Void(chainage_m=20.0, sleepers=1, factor=0.2)
    zone = Zone(from_m=24.0, to_m=26.0, pad_factor=2.0, ballast_factor=3.0, transition_m=1.0)
    scenario = replace(_smooth_track(pad_modulation=0.1, voids=(void,), zones=(zone,)),
                       length_m=8.0, start_chainage_m=15.0)
    result = simulate(scenario)
    write_simulation(result, tmp_path / 'bag')
    truth = tmp_path / 'bag' / 'truth'
    lines = (truth / 'track.csv').read_text().splitlines()
    assert lines[0] == 'chainage_m,pad_stiffness_n_per_m,ballast_stiffness_n_per_m'
    table = np.loadtxt(truth / 'track.csv', delimiter=',', skiprows=1)
    assert np.allclose(np.diff(table[:, 0]), 0.01)
    offsets_m = result.vehicle.wheelset_offsets_m          # the line under every wheel
    assert table[0, 0] <= 15.0 + min(offsets_m) and table[-1, 0] >= 23.0 + max(offsets_m)
    line = result.track_line
    assert np.allclose(table[:, 1], line.pad_stiffness_n_per_m(table[:, 0]), rtol=1e-6)
    assert np.allclose(table[:, 2], line.ballast_stiffness_n_per_m(table[:, 0]), rtol=1e-6)
    written = yaml.safe_load((truth / 'scenario.yaml').read_text())['track_variation']
    assert written['voids'] == [{'chainage_m': 20.0, 'sleepers': 1, 'factor': 0.2}]
    assert written['zones'][0]['transition_m'] == 1.0 and written['pad_modulation'] == 0.1
    rigid = simulate(replace(scenario, track=None, track_variation=None, length_m=2.0))
    write_simulation(rigid, tmp_path / 'rigid')
    assert not (tmp_path / 'rigid' / 'truth' / 'track.csv').exists()
