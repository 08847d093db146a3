"""The linear vehicle model: full model, substructure-reduced model, continuous state space.

Seed study eqs. (1)-(2): ``M u'' + C u' + K u = W lambda(t)`` with the linearised Hertz
contact ``lambda_j = k_H,j (r_j - G_j u)`` (``G_j u`` is the vertical displacement of the wheel
at contact ``j``). The contact spring ``k_H G^T G`` belongs to ``K``; what is left on the right
is ``W K_H r`` with ``W = G^T`` and ``K_H = diag(k_H)``: the input is the roughness ``r`` (m)
under each of the 8 wheels, in the order wheelset 1 left, wheelset 1 right, wheelset 2 left, ...

Degrees of freedom (25; z up, pitch nose-up positive, roll left-side-up positive; a point at
``(x forward, y left)`` of a body moves by ``z + x*pitch + y*roll``):

====  ===========================================
0-2   car body bounce (m), pitch (rad), roll (rad)
3-5   bogie 1 bounce, pitch, roll (front bogie)
6-8   bogie 2 bounce, pitch, roll
9-16  wheelset j bounce (m), roll (rad), j = 1..4
17-24 axle box (j, left/right) bounce (m)
====  ===========================================

The upper part is 0-8 (car body, bogies), the lower part 9-24 (wheelsets, axle boxes).
"""
from dataclasses import dataclass, replace
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .vehicle import GRAVITY_MPS2, N_BOGIES, N_WHEELSETS, SIDES, Vehicle

N_DOF = 3 + 3 * N_BOGIES + 2 * N_WHEELSETS + 2 * N_WHEELSETS
UPPER_DOFS = tuple(range(0, 9))
LOWER_DOFS = tuple(range(9, N_DOF))


def car_dof(kind: str) -> int:
    """DOF index of the car body's ``bounce``, ``pitch`` or ``roll``."""
    return ('bounce', 'pitch', 'roll').index(kind)


def bogie_dof(bogie: int, kind: str) -> int:
    """DOF index of bogie ``bogie`` (1 or 2)."""
    return 3 + 3 * (bogie - 1) + ('bounce', 'pitch', 'roll').index(kind)


def wheelset_dof(wheelset: int, kind: str) -> int:
    """DOF index of wheelset ``wheelset`` (1..4) ``bounce`` or ``roll``."""
    return 9 + 2 * (wheelset - 1) + ('bounce', 'roll').index(kind)


def axle_box_dof(wheelset: int, side: str) -> int:
    """DOF index of the axle box at the ``side`` end of ``wheelset``."""
    return 17 + 2 * (wheelset - 1) + SIDES.index(side)


def dof_names() -> List[str]:
    """Human-readable names of the 25 DOFs, in order."""
    names = ['car body bounce', 'car body pitch', 'car body roll']
    for b in range(1, N_BOGIES + 1):
        names += [f'bogie {b} bounce', f'bogie {b} pitch', f'bogie {b} roll']
    for j in range(1, N_WHEELSETS + 1):
        names += [f'wheelset {j} bounce', f'wheelset {j} roll']
    for j in range(1, N_WHEELSETS + 1):
        names += [f'axle box {j} {s}' for s in SIDES]
    return names


def _side_sign(side: str) -> float:
    return 1.0 if side == 'left' else -1.0


@dataclass(frozen=True)
class Track:
    """Discretely supported track under each wheel, lumped (Zhai 2009, Table 1 style values).

    Per wheel a rail mass on a pad (spring and dashpot) on a sleeper mass on the ballast. The
    simulator's flexible track and the filter's optional track model share this description.
    """

    rail_mass_kg: float = 60.0          # effective rail mass under one wheel
    pad_stiffness_n_per_m: float = 6.5e7
    pad_damping_ns_per_m: float = 7.5e4
    sleeper_mass_kg: float = 125.0      # half sleeper
    ballast_stiffness_n_per_m: float = 1.8e8
    ballast_damping_ns_per_m: float = 6.0e4


def track_dof_names() -> List[str]:
    """Names of the 16 track DOFs appended by a track model: 8 rails, then 8 sleepers."""
    wheels = [f'{j} {s}' for j in range(1, N_WHEELSETS + 1) for s in SIDES]
    return [f'rail {w}' for w in wheels] + [f'sleeper {w}' for w in wheels]


def with_track(K: np.ndarray, C: np.ndarray, G: np.ndarray, masses: np.ndarray,
               track: Track):
    """Append a rail and a sleeper under each of the ``G.shape[0]`` wheels to a model.

    ``K, C`` (n, n) without contacts, ``G`` (n_w, n) wheel displacement at each contact,
    ``masses`` (n,). Returns the enlarged ``K, C, G, masses``: the contact now opens by the
    wheel's displacement minus its rail's (``G[j, rail_j] = -1``), the pad ties rail to
    sleeper, the ballast the sleeper to the ground.
    """
    n_w, n_v = G.shape
    n = n_v + 2 * n_w
    K2, C2 = np.zeros((n, n)), np.zeros((n, n))
    K2[:n_v, :n_v], C2[:n_v, :n_v] = K, C
    G2 = np.zeros((n_w, n))
    G2[:, :n_v] = G
    for j in range(n_w):
        rail, sleeper = n_v + j, n_v + n_w + j
        G2[j, rail] = -1.0                   # a rail pushed down opens the contact
        pad = np.zeros(n)
        pad[rail], pad[sleeper] = 1.0, -1.0
        ballast = np.zeros(n)
        ballast[sleeper] = 1.0
        for g, k, c in ((pad, track.pad_stiffness_n_per_m, track.pad_damping_ns_per_m),
                        (ballast, track.ballast_stiffness_n_per_m,
                         track.ballast_damping_ns_per_m)):
            K2 += k * np.outer(g, g)
            C2 += c * np.outer(g, g)
    masses = np.concatenate([masses, np.full(n_w, track.rail_mass_kg),
                             np.full(n_w, track.sleeper_mass_kg)])
    return K2, C2, G2, masses


@dataclass(frozen=True)
class SecondOrderModel:
    """``M u'' + C u' + K u = W K_H r``: matrices of a (full or reduced) linear vehicle model.

    Shapes: ``M, C, K`` (n, n); ``G_contact`` (8, n), vertical wheel displacement at each
    contact; ``sensor_rows`` (n_sensors, n) is the selection ``W^a`` of the instrumented
    axle-box bounce DOFs.
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    G_contact: np.ndarray
    k_h_n_per_m: np.ndarray
    sensor_rows: np.ndarray
    dof_names: Tuple[str, ...]
    wheel_names: Tuple[str, ...]
    sensor_names: Tuple[str, ...]
    static_wheel_load_n: np.ndarray
    dofs: Tuple[int, ...]
    c_h_ns_per_m: float = 0.0
    bearing_coupling: Optional[np.ndarray] = None   # (8, n): axle box minus wheelset point
    bearing_k_n_per_m: float = 0.0
    bearing_c_ns_per_m: float = 0.0

    @property
    def W(self) -> np.ndarray:
        """Contact force direction matrix (n, 8): ``W = G_contact^T``."""
        return self.G_contact.T

    @property
    def n_dof(self) -> int:
        """Number of degrees of freedom."""
        return self.M.shape[0]


def _coupling(n: int, terms: Sequence[Tuple[int, float]]) -> np.ndarray:
    g = np.zeros(n)
    for index, weight in terms:
        g[index] += weight
    return g


def suspension_elements(vehicle: Vehicle, only: Optional[str] = None):
    """Yield ``(g, k, c)`` for every suspension element: relative deflection ``g @ u``.

    ``only`` (``secondary``, ``primary`` or ``bearing``) restricts to one kind.
    """
    sec, pri, bear = vehicle.secondary, vehicle.primary, vehicle.bearing
    for b, xb in enumerate(vehicle.bogie_offsets_m, start=1):
        for side in SIDES:
            y = _side_sign(side) * sec.half_lateral_spacing_m
            g = _coupling(N_DOF, [
                (car_dof('bounce'), 1.0), (car_dof('pitch'), xb), (car_dof('roll'), y),
                (bogie_dof(b, 'bounce'), -1.0), (bogie_dof(b, 'roll'), -y)])
            if only in (None, 'secondary'):
                yield g, sec.stiffness_n_per_m, sec.damping_ns_per_m
    for j, xw in enumerate(vehicle.wheelset_offsets_m, start=1):
        b = vehicle.bogie_of_wheelset(j)
        x_in_bogie = xw - vehicle.bogie_offsets_m[b - 1]
        for side in SIDES:
            y = _side_sign(side) * pri.half_lateral_spacing_m
            box = axle_box_dof(j, side)
            g = _coupling(N_DOF, [
                (bogie_dof(b, 'bounce'), 1.0), (bogie_dof(b, 'pitch'), x_in_bogie),
                (bogie_dof(b, 'roll'), y), (box, -1.0)])
            if only in (None, 'primary'):
                yield g, pri.stiffness_n_per_m, pri.damping_ns_per_m
            # The bearing sits under the primary spring, at the same lateral position.
            g = _coupling(N_DOF, [
                (box, 1.0), (wheelset_dof(j, 'bounce'), -1.0), (wheelset_dof(j, 'roll'), -y)])
            if only in (None, 'bearing'):
                yield g, bear.stiffness_n_per_m, bear.damping_ns_per_m


def contact_geometry(vehicle: Vehicle) -> np.ndarray:
    """``G`` (8, 25): vertical displacement of each wheel's contact point, input order."""
    G = np.zeros((2 * N_WHEELSETS, N_DOF))
    for j in range(1, N_WHEELSETS + 1):
        for s, side in enumerate(SIDES):
            y = _side_sign(side) * vehicle.contact.half_gauge_m
            G[2 * (j - 1) + s, wheelset_dof(j, 'bounce')] = 1.0
            G[2 * (j - 1) + s, wheelset_dof(j, 'roll')] = y
    return G


def mass_matrix(vehicle: Vehicle) -> np.ndarray:
    """Diagonal mass matrix ``M`` (25, 25) in kg and kg m^2."""
    m = []
    cb, bg, ws = vehicle.car_body, vehicle.bogie, vehicle.wheelset
    m += [cb.mass_kg, cb.pitch_inertia_kgm2, cb.roll_inertia_kgm2]
    m += [bg.mass_kg, bg.pitch_inertia_kgm2, bg.roll_inertia_kgm2] * N_BOGIES
    m += [ws.mass_kg, ws.roll_inertia_kgm2] * N_WHEELSETS
    m += [vehicle.axle_box.mass_kg] * (2 * N_WHEELSETS)
    return np.diag(m)


def gravity_force_n(vehicle: Vehicle) -> np.ndarray:
    """Generalised gravity load (25,): ``-m g`` on every bounce DOF, zero on rotations."""
    M = np.diag(mass_matrix(vehicle))
    bounce = np.zeros(N_DOF)
    bounce[[car_dof('bounce')] + [bogie_dof(b, 'bounce') for b in (1, 2)]
           + [wheelset_dof(j, 'bounce') for j in range(1, 5)] + list(range(17, 25))] = 1.0
    return -GRAVITY_MPS2 * M * bounce


def hertz_linear_stiffness_n_per_m(hertz_constant: float, load_n) -> np.ndarray:
    """Linearised Hertz stiffness ``k_H = 1.5 C_H^(2/3) P0^(1/3)`` (d lambda / d delta at P0)."""
    return 1.5 * hertz_constant ** (2.0 / 3.0) * np.cbrt(np.asarray(load_n, dtype=float))


def suspension_matrices(vehicle: Vehicle) -> Tuple[np.ndarray, np.ndarray]:
    """Suspension stiffness and damping ``K_s, C`` (25, 25) from all suspension elements."""
    K = np.zeros((N_DOF, N_DOF))
    C = np.zeros((N_DOF, N_DOF))
    for g, k, c in suspension_elements(vehicle):
        outer = np.outer(g, g)
        K += k * outer
        C += c * outer
    return K, C


def static_wheel_loads_n(vehicle: Vehicle) -> np.ndarray:
    """Return the static load ``P0`` (N) on each wheel: from the file or from equilibrium.

    The load distribution of a statically indeterminate vehicle depends (weakly) on the contact
    stiffness, which depends on the load; two fixed-point passes converge to < 1e-9.
    """
    if vehicle.contact.static_wheel_load_n is not None:
        return np.full(2 * N_WHEELSETS, vehicle.contact.static_wheel_load_n)
    K_s, _ = suspension_matrices(vehicle)
    G = contact_geometry(vehicle)
    f_g = gravity_force_n(vehicle)
    loads = np.full(2 * N_WHEELSETS, -f_g.sum() / (2 * N_WHEELSETS))
    for _ in range(3):
        k_h = hertz_linear_stiffness_n_per_m(vehicle.contact.hertz_constant_n_per_m1p5, loads)
        u = np.linalg.solve(K_s + G.T @ (k_h[:, None] * G), f_g)
        loads = -k_h * (G @ u)
    return loads


def full_model(vehicle: Vehicle, track: Optional[Track] = None) -> SecondOrderModel:
    """Assemble the full 25-DOF linear model of ``vehicle`` (seed eq. 1).

    With ``track``, 16 track DOFs follow (:func:`with_track`): 41 DOF. The static wheel loads,
    hence ``k_H``, do not change: the track carries the vehicle's weight below the contact.
    """
    K_s, C = suspension_matrices(vehicle)
    G = contact_geometry(vehicle)
    masses = np.diag(mass_matrix(vehicle))
    names = dof_names()
    if track is not None:
        K_s, C, G, masses = with_track(K_s, C, G, masses, track)
        names += track_dof_names()
    n = len(masses)
    loads = static_wheel_loads_n(vehicle)
    k_h = hertz_linear_stiffness_n_per_m(vehicle.contact.hertz_constant_n_per_m1p5, loads)
    K = K_s + G.T @ (k_h[:, None] * G)
    K = 0.5 * (K + K.T)  # exact symmetry, whatever the rounding of the products
    c_h = vehicle.contact.damping_ns_per_m
    C = C + c_h * G.T @ G
    bearings = np.array([np.pad(g, (0, n - N_DOF))
                         for g, k, c in suspension_elements(vehicle, only='bearing')])
    sensor_rows = np.zeros((len(vehicle.sensors), n))
    for i, sensor in enumerate(vehicle.sensors):
        sensor_rows[i, axle_box_dof(sensor.wheelset, sensor.side)] = 1.0
    return SecondOrderModel(
        M=np.diag(masses), C=C, K=K, G_contact=G, k_h_n_per_m=k_h,
        sensor_rows=sensor_rows, dof_names=tuple(names),
        wheel_names=tuple(vehicle.wheel_names()),
        sensor_names=tuple(s.name for s in vehicle.sensors), static_wheel_load_n=loads,
        dofs=tuple(range(n)), c_h_ns_per_m=c_h, bearing_coupling=bearings,
        bearing_k_n_per_m=vehicle.bearing.stiffness_n_per_m,
        bearing_c_ns_per_m=vehicle.bearing.damping_ns_per_m)


def reduced_model(full: SecondOrderModel) -> SecondOrderModel:
    """Substructure the full model to its lower part (seed eqs. 8-11).

    Partition ``u = [u^u; u^l]``; the lower part obeys
    ``m^l u^l'' + c^l u^l' + k^l u^l = W^l K_H r - (c^lu u^u' + k^lu u^u)``. Dropping the
    interface force (the upper part held fixed) leaves the blocks ``m^l, c^l, k^l`` of the full
    matrices: the primary springs now tie the axle boxes to a fixed bogie frame. A track model,
    if any, belongs to the lower part (it carries the input).
    """
    lower = [i for i, d in enumerate(full.dofs) if d not in UPPER_DOFS]   # + any track
    block = np.ix_(lower, lower)
    return replace(
        full, M=full.M[block], C=full.C[block], K=full.K[block],
        G_contact=full.G_contact[:, lower],
        sensor_rows=full.sensor_rows[:, lower], bearing_coupling=full.bearing_coupling[:, lower],
        dof_names=tuple(full.dof_names[i] for i in lower), dofs=tuple(full.dofs[i] for i in lower))


@dataclass(frozen=True)
class StateSpace:
    """``x' = A x + B u, y = C x + D u`` (continuous) or ``x_k+1 = A x_k + B u_k`` (discrete).

    ``dt_s`` is None for a continuous system. States are ``[u; u']`` of the mechanical model
    for a continuous system built by :func:`state_space`.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    output_names: Tuple[str, ...]
    dt_s: Optional[float] = None
    method: str = 'continuous'

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]


def state_space(model: SecondOrderModel, inputs: Optional[Sequence[int]] = None) -> StateSpace:
    """First-order form of ``model`` with axle-box accelerations as outputs (seed eqs. 3-7).

    With ``x = [u; u']``: ``A_c = [[0, I], [-M^-1 K, -M^-1 C]]``, the roughness ``r`` (m) under
    the wheels ``inputs`` (default all 8) entering as ``B0 = [[0], [M^-1 W K_H]]``, outputs
    ``C_c = W^a [-M^-1 K, -M^-1 C]`` and ``D_c = W^a M^-1 W K_H`` (m/s^2 per m). With sensors on
    the axle boxes and inputs on the wheelsets ``D_c`` is zero; the discretisation supplies the
    feedthrough the DKF needs.
    """
    inputs = _input_list(model, inputs)
    W = model.W[:, inputs]
    return state_space_from_matrices(model, model.K, model.C, W * model.k_h_n_per_m[inputs],
                                     W * model.c_h_ns_per_m, inputs)


def state_space_from_matrices(model: SecondOrderModel, K, C, force_per_m, force_per_mps,
                              inputs: Sequence[int]) -> StateSpace:
    """State space of ``M u'' + C u' + K u = F r + F_dot r'`` with ``model``'s ``M`` and sensors.

    A contact dashpot makes the input rate appear (``F_dot = W c_H``): ``x' = A x + B0 r +
    B1 r'`` with ``B1 = [[0], [M^-1 F_dot]]``. The states used are ``x~ = x - B1 r``, which
    gives ``x~' = A x~ + (A B1 + B0) r`` and ``y = C x~ + (C B1 + D) r`` exactly.
    """
    n = model.n_dof
    m_inv = np.diag(1.0 / np.diag(model.M)) if _is_diagonal(model.M) else np.linalg.inv(model.M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-m_inv @ K, -m_inv @ C]])
    B0 = np.vstack([np.zeros((n, len(inputs))), m_inv @ force_per_m])
    B1 = np.vstack([np.zeros((n, len(inputs))), m_inv @ force_per_mps])
    C_out = model.sensor_rows @ np.hstack([-m_inv @ K, -m_inv @ C])
    D = model.sensor_rows @ m_inv @ force_per_m
    names = tuple(model.dof_names) + tuple(f'{name} rate' for name in model.dof_names)
    return StateSpace(A=A, B=A @ B1 + B0, C=C_out, D=D + C_out @ B1, state_names=names,
                      input_names=tuple(f'r_{model.wheel_names[i]}_m' for i in inputs),
                      output_names=tuple(f'{s}_accel_mps2' for s in model.sensor_names))


def _input_list(model: SecondOrderModel, inputs) -> List[int]:
    if inputs is None:
        return list(range(len(model.wheel_names)))
    return list(inputs)


def _is_diagonal(matrix: np.ndarray) -> bool:
    return np.count_nonzero(matrix - np.diag(np.diag(matrix))) == 0


def static_deflection_m(vehicle: Vehicle, model: Optional[SecondOrderModel] = None) -> np.ndarray:
    """Return the static displacement (25,) of the linear full model: ``K u = f_g``."""
    model = model or full_model(vehicle)
    return np.linalg.solve(model.K, gravity_force_n(vehicle))
