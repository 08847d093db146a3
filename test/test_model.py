"""The linear vehicle model: matrix properties, statics, modes, substructuring, outputs."""
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from train_rough_ros.io.yamlio import load_yaml
from train_rough_ros.model import linear as mdl
from train_rough_ros.model.discretize import frequency_response
from train_rough_ros.model.modes import modes
from train_rough_ros.model.vehicle import GRAVITY_MPS2, vehicle_from_dict


def test_matrices_symmetric_and_definite(full):
    assert np.allclose(full.M, full.M.T) and np.all(np.linalg.eigvalsh(full.M) > 0)
    for matrix in (full.K, full.C):
        assert np.allclose(matrix, matrix.T)
        assert np.linalg.eigvalsh(matrix).min() > -1e-9 * np.abs(matrix).max()
    # With the contact springs to a rigid rail the vehicle is held: K is positive definite.
    assert np.linalg.eigvalsh(full.K).min() > 0


def test_hertz_linearisation(coach, full):
    g = GRAVITY_MPS2
    p0 = coach.total_mass_kg * g / 8
    assert full.static_wheel_load_n == pytest.approx(np.full(8, p0), rel=1e-9)
    c_h = coach.contact.hertz_constant_n_per_m1p5
    assert full.k_h_n_per_m == pytest.approx(1.5 * c_h ** (2 / 3) * p0 ** (1 / 3))
    # k_H is the slope of lambda = C_H delta^1.5 at the static load.
    delta0 = (p0 / c_h) ** (2 / 3)
    h = 1e-9
    slope = c_h * ((delta0 + h) ** 1.5 - (delta0 - h) ** 1.5) / (2 * h)
    assert full.k_h_n_per_m[0] == pytest.approx(slope, rel=1e-6)


def test_static_deflection_matches_hand_calculation(coach, full):
    """Each body sinks by the sum of the spring deflections below it (symmetric coach)."""
    g = GRAVITY_MPS2
    u = mdl.static_deflection_m(coach, full)
    m_car, m_bogie = coach.car_body.mass_kg, coach.bogie.mass_kg
    m_ws, m_box = coach.wheelset.mass_kg, coach.axle_box.mass_kg
    wheel_load = coach.total_mass_kg * g / 8
    contact = wheel_load / full.k_h_n_per_m[0]                     # per wheel
    bearing = (m_car / 8 + m_bogie / 4 + m_box) * g / coach.bearing.stiffness_n_per_m
    primary = (m_car / 8 + m_bogie / 4) * g / coach.primary.stiffness_n_per_m
    secondary = (m_car / 4) * g / coach.secondary.stiffness_n_per_m
    z_wheelset = -contact
    z_box = z_wheelset - bearing
    z_bogie = z_box - primary
    z_car = z_bogie - secondary
    assert u[mdl.wheelset_dof(1, 'bounce')] == pytest.approx(z_wheelset, rel=1e-9)
    assert u[mdl.axle_box_dof(3, 'right')] == pytest.approx(z_box, rel=1e-9)
    assert u[mdl.bogie_dof(2, 'bounce')] == pytest.approx(z_bogie, rel=1e-9)
    assert u[mdl.car_dof('bounce')] == pytest.approx(z_car, rel=1e-9)
    rotations = [mdl.car_dof('pitch'), mdl.car_dof('roll'), mdl.bogie_dof(1, 'pitch'),
                 mdl.wheelset_dof(2, 'roll')]
    assert np.abs(u[rotations]).max() < 1e-12
    assert m_ws > 0  # the wheelset's own weight goes straight into its contacts


def _frequencies(model, kind):
    return [m.frequency_hz for m in modes(model) if m.label.startswith(kind)]


def test_natural_frequencies_in_expected_ranges(coach, full):
    # Car body on its air springs: 0.5-2 Hz (passenger comfort design range); here the
    # secondary springs in series with the primary ones, sqrt(k / m) / 2 pi = 1.076 Hz, less
    # a little for the bogies' own motion.
    car = _frequencies(full, 'car body bounce')
    k_series = 1 / (1 / (4 * coach.secondary.stiffness_n_per_m)
                    + 1 / (8 * coach.primary.stiffness_n_per_m))
    estimate_hz = np.sqrt(k_series / coach.car_body.mass_kg) / (2 * np.pi)
    assert len(car) == 1 and car[0] < estimate_hz
    assert car[0] == pytest.approx(estimate_hz, rel=0.01)
    # Bogie frames on the primary springs: 4-20 Hz (bounce and pitch).
    bogie = _frequencies(full, 'bogie bounce') + _frequencies(full, 'bogie pitch')
    assert len(bogie) == 4 and all(4.0 <= f <= 20.0 for f in bogie)
    # Wheelset (+ axle boxes) on the Hertz contact stiffness: 80-300 Hz ("P2 resonance"
    # region of a wheelset on a stiff contact, sqrt(2 k_H / m) / 2 pi ~ 170 Hz here).
    wheelset = _frequencies(full, 'wheelset')
    assert len(wheelset) == 8 and all(80.0 <= f <= 300.0 for f in wheelset)


def test_frequencies_are_the_undamped_ones_whatever_the_damping(coach, full):
    undamped_hz = np.sqrt(sla.eigh(full.K, full.M, eigvals_only=True)) / (2 * np.pi)
    assert [m.frequency_hz for m in modes(full)] == pytest.approx(undamped_hz, rel=1e-9)
    heavy = _vehicle(coach, secondary_suspension={'damping_ns_per_m': 1.5e5})
    assert [m.frequency_hz for m in modes(mdl.full_model(heavy))] == \
        pytest.approx(undamped_hz, rel=1e-9)


def test_labels_tell_modes_apart(coach, full, reduced):
    """Only equal modes (a group of identical bodies) share a label."""
    for model in (full, reduced, mdl.full_model(coach, mdl.Track())):
        by_label = {}
        for m in modes(model):
            by_label.setdefault(m.label, []).append(m.frequency_hz)
        for label, f_hz in by_label.items():
            assert max(f_hz) - min(f_hz) <= 1e-4 * max(f_hz), (label, f_hz)
    labels = [m.label for m in modes(full)]
    assert labels.count('car body bounce') == 1 and labels.count('wheelset bounce') == 4
    assert {'bogie bounce, bogies in phase', 'bogie bounce, bogies opposed',
            'axle box bounce, sides in phase', 'axle box bounce, sides opposed'} <= set(labels)


def test_damping_ratios_of_proportional_damping_are_exact(full):
    """C = a M + b K keeps the undamped shapes: zeta_i = a / (2 w_i) + b w_i / 2 exactly.

    With a = 20 /s the car body modes (w ~ 5-8 rad/s) are overdamped: two real poles
    ``w (-zeta +- sqrt(zeta^2 - 1))`` each.
    """
    a, b = 20.0, 2e-5
    model = replace(full, C=a * full.M + b * full.K)
    w = np.sqrt(sla.eigh(full.K, full.M, eigvals_only=True))
    zeta = a / (2 * w) + b * w / 2
    found = modes(model)
    assert [m.damping_ratio for m in found] == pytest.approx(zeta, rel=1e-6)
    assert [m.overdamped for m in found] == list(zeta > 1)
    assert sum(zeta > 1) == 3 and all(m.match_mac > 0.999 for m in found)
    for m, wi, zi in zip(found, w, zeta):
        if zi > 1:
            poles_hz = wi * np.array([zi - np.sqrt(zi ** 2 - 1), zi + np.sqrt(zi ** 2 - 1)])
            assert m.real_poles_hz == pytest.approx(poles_hz / (2 * np.pi), rel=1e-6)


def test_heavy_secondary_damping_makes_one_overdamped_car_body_bounce(coach):
    """A car body damped to its stiff bogies: two real poles, one mode, one label.

    (The old summary called these poles two "car body bounce" modes of 0.94 and 1.46 Hz.)
    """
    heavy = _vehicle(coach, secondary_suspension={'damping_ns_per_m': 1.2e5},
                     primary_suspension={'stiffness_n_per_m': 1.22e8})
    found = [m for m in modes(mdl.full_model(heavy)) if m.label == 'car body bounce']
    assert len(found) == 1 and found[0].overdamped and found[0].match_mac > 0.99
    p1, p2 = found[0].real_poles_hz
    assert p1 < found[0].frequency_hz < p2
    assert found[0].damping_ratio == pytest.approx((p1 + p2) / (2 * np.sqrt(p1 * p2)), rel=1e-3)
    assert found[0].damping_ratio > 1
    # The light damping of the default coach: 13 % of critical, the two poles a complex pair.
    default = [m for m in modes(mdl.full_model(coach)) if m.label == 'car body bounce'][0]
    assert not default.overdamped and 0.1 < default.damping_ratio < 0.2


def _vehicle(coach, **sections):
    data = load_yaml(coach.source)
    for section, values in sections.items():
        data[section].update(values)
    return vehicle_from_dict(data, source=coach.source)


def test_reduced_model_is_the_lower_block_of_the_full_model(full, reduced):
    lower = list(mdl.LOWER_DOFS)
    block = np.ix_(lower, lower)
    assert reduced.n_dof == 16 < full.n_dof == 25
    for name in ('M', 'C', 'K'):
        assert np.array_equal(getattr(reduced, name), getattr(full, name)[block])
    assert np.array_equal(reduced.G_contact, full.G_contact[:, lower])
    assert mdl.state_space(reduced).n_states == 32 < mdl.state_space(full).n_states == 50


def test_substructuring_keeps_own_wheelset_response(full, reduced):
    """20-200 Hz: axle box response to the wheels of its own wheelset within 10 %."""
    f_hz = np.linspace(20, 200, 181)
    H_full = frequency_response(mdl.state_space(full), f_hz)
    H_red = frequency_response(mdl.state_space(reduced), f_hz)
    for sensor_index, sensor in enumerate(full.sensor_names):
        wheelset = int(sensor.split('_')[1])
        for wheel in (2 * (wheelset - 1), 2 * (wheelset - 1) + 1):
            ratio = np.abs(H_red[:, sensor_index, wheel]) / np.abs(H_full[:, sensor_index, wheel])
            assert np.abs(ratio - 1).max() < 0.10, (sensor, wheel)


def test_output_is_second_derivative_of_axle_box_displacement(reduced):
    ss = mdl.state_space(reduced)
    n = reduced.n_dof
    box = reduced.dof_names.index('axle box 2 left')
    sensor = list(reduced.sensor_names).index('axlebox_2_left')

    def roughness(t):
        return 1e-4 * np.sin(2 * np.pi * 60 * t) * np.array([1, 0.5, 0.8, -0.4, -0.3, 0, 0, 0.2])

    def rhs(t, x):
        return ss.A @ x + ss.B @ roughness(t)

    t = np.linspace(0, 0.05, 5001)
    sol = solve_ivp(rhs, (0, 0.05), np.zeros(2 * n), t_eval=t, rtol=1e-10, atol=1e-16,
                    method='DOP853')
    # States are u and u' less the dashpot-input shift B1 r, which leaves displacements as u.
    z = sol.y[box]
    dt = t[1] - t[0]
    accel_fd = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt ** 2
    y = ss.C @ sol.y + ss.D @ np.array([roughness(tk) for tk in t]).T
    err = accel_fd - y[sensor, 1:-1]
    assert np.abs(err).max() < 1e-3 * np.abs(y[sensor]).max()


def test_track_model_adds_a_rail_and_a_sleeper_under_each_wheel(coach, full):
    track_full = mdl.full_model(coach, mdl.Track())
    track_reduced = mdl.reduced_model(track_full)
    assert track_full.n_dof == 41 and track_reduced.n_dof == 32
    assert mdl.state_space(track_reduced).n_states == 64       # the study's reduced size
    # The vehicle block is the rigid-track model's: the track only hangs below the contacts.
    assert np.allclose(track_full.K[:25, :25], full.K)
    assert np.allclose(track_full.M[:25, :25], full.M)
    assert np.array_equal(track_full.static_wheel_load_n, full.static_wheel_load_n)
    rails = [track_full.dof_names.index(f'rail {j} {s}') for j in range(1, 5)
             for s in ('left', 'right')]
    assert np.array_equal(track_full.G_contact[:, rails], -np.eye(8))
    assert np.all(np.linalg.eigvalsh(track_full.K) > 0)


def test_a_very_stiff_track_is_rigid_track(coach, reduced):
    """Pads and ballast 10^5 times stiffer, track masses 10^5 lighter: the rigid response.

    Measured: 0.4 % at most (10^4: 3.9 %, near the 166 Hz wheelset-on-contact resonance).
    """
    stiff = mdl.Track(rail_mass_kg=6e-4, pad_stiffness_n_per_m=6.5e12, sleeper_mass_kg=1.25e-3,
                      ballast_stiffness_n_per_m=1.8e13)
    on_track = mdl.reduced_model(mdl.full_model(coach, stiff))
    f_hz = np.linspace(10, 300, 59)
    H_rigid = frequency_response(mdl.state_space(reduced), f_hz)
    H_track = frequency_response(mdl.state_space(on_track), f_hz)
    paths = np.abs(H_rigid).max(axis=0) > 0           # a sensor and its own wheelset's wheels
    assert paths.sum() == 16
    assert np.abs(np.abs(H_track[:, paths] / H_rigid[:, paths]) - 1).max() < 0.01


def test_summary_lists_undamped_frequencies_damping_and_overdamped_modes(coach):
    from train_rough_ros.model.summary import format_model_summary, model_summary
    heavy = _vehicle(coach, secondary_suspension={'damping_ns_per_m': 1.2e5},
                     primary_suspension={'stiffness_n_per_m': 1.22e8})
    summary = model_summary(heavy)
    n = summary['full_dofs']
    for key in ('frequencies_hz', 'damping_ratios', 'mode_labels', 'overdamped',
                'real_poles_hz', 'damped_shape_mac'):
        assert len(summary[f'full_{key}']) == n, key
    i = summary['full_mode_labels'].index('car body bounce')
    assert summary['full_overdamped'][i] and len(summary['full_real_poles_hz'][i]) == 2
    assert summary['full_damping_ratios'][i] > 1
    line = next(x for x in format_model_summary(summary).splitlines()
                if x.strip().startswith('car body bounce'))
    assert 'overdamped: real poles at' in line
    assert f"{summary['full_frequencies_hz'][i]:.3f}" in line
