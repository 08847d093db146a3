"""The linear vehicle model: matrix properties, statics, modes, substructuring, outputs."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from train_rough_ros.model import linear as mdl
from train_rough_ros.model.discretize import frequency_response
from train_rough_ros.model.vehicle import GRAVITY_MPS2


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
    return [m.frequency_hz for m in mdl.modes(model) if m.label.startswith(kind)]


def test_natural_frequencies_in_expected_ranges(full):
    # Car body on its air springs: 0.5-2 Hz (passenger comfort design range).
    car = _frequencies(full, 'car body bounce')
    assert len(car) == 1 and 0.5 <= car[0] <= 2.0
    # Bogie frames on the primary springs: 4-20 Hz (bounce and pitch).
    bogie = _frequencies(full, 'bogie bounce') + _frequencies(full, 'bogie 1 pitch') + \
        _frequencies(full, 'bogie 2 pitch')
    assert len(bogie) == 4 and all(4.0 <= f <= 20.0 for f in bogie)
    # Wheelset (+ axle boxes) on the Hertz contact stiffness: 80-300 Hz ("P2 resonance"
    # region of a wheelset on a stiff contact, sqrt(2 k_H / m) / 2 pi ~ 170 Hz here).
    wheelset = _frequencies(full, 'wheelset')
    assert len(wheelset) == 8 and all(80.0 <= f <= 300.0 for f in wheelset)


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
