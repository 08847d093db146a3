"""The truth model: the full vehicle on nonlinear Hertz contacts, integrated finely.

Richer than the filter's model on purpose: the contact force is
``lambda = C_H delta^1.5 + c_H delta'`` while in contact and ``0`` when ``delta <= 0`` (loss of
contact, no tension), with ``delta = r_contact(x) + z_rail - G u``; gravity acts on every body
and the run starts from the nonlinear static equilibrium. Optionally each wheel runs on a
flexible track (rail mass on a pad, sleeper on ballast, after Zhai's vertical model), which
damps the wheelset-on-contact mode. The linear suspension matrices come from
:mod:`train_rough_ros.model.linear` (the same vehicle), never from the filter.

A track whose support stiffness varies along the line (:mod:`.track_line`) keeps ``K`` at the
nominal springs and adds, per wheel ``j``, the force of the springs' departure from nominal,
``dk_pad,j(x_j) (z_rail - z_sleeper)`` between rail and sleeper and
``dk_ballast,j(x_j) z_sleeper`` under the sleeper, sampled at every half step like the
roughness (the dampings stay constant); the constant-track path does no more work than before.

Integration: classical Runge-Kutta 4 at ``internal_rate_hz`` (default 20 kHz). Its stability
limit is ``w h < 2.8``; the stiffest mode here (axle box on its bearing, ~550 Hz) has
``w h = 0.17`` at 20 kHz, where RK4's amplitude and phase errors are below 1e-4 per cycle.
"""
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from ..model import linear as mdl
from ..jit import njit
from ..model.vehicle import GRAVITY_MPS2, SIDES, Vehicle

_NO_DOFS = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class TruthSystem:
    """``M u'' + C u' + K u = f_g + G^T lambda(r - G u)`` over vehicle (+ track) DOFs.

    ``m_kg`` (n,) diagonal masses; ``K``, ``C`` (n, n) without the contacts; ``G`` (8, n) so
    that ``G u`` is the wheel minus rail height at each contact; ``box_dofs`` (8,) the axle
    boxes in wheel order.
    """

    m_kg: np.ndarray
    K: np.ndarray
    C: np.ndarray
    f_gravity_n: np.ndarray
    G: np.ndarray
    hertz_constant: float
    contact_damping: float
    box_dofs: np.ndarray
    n_vehicle_dofs: int
    rail_dofs: np.ndarray = field(default_factory=lambda: _NO_DOFS)   # (8,) or empty
    sleeper_dofs: np.ndarray = field(default_factory=lambda: _NO_DOFS)

    def stiffness_delta(self, dk_pad_n_per_m: np.ndarray,
                        dk_ballast_n_per_m: np.ndarray) -> np.ndarray:
        """Return the change of ``K`` (n, n) for per-wheel pad and ballast changes (8,) each."""
        delta = np.zeros_like(self.K)
        for j, (rail, sleeper) in enumerate(zip(self.rail_dofs, self.sleeper_dofs)):
            pad = np.zeros(len(self.K))
            pad[rail], pad[sleeper] = 1.0, -1.0
            delta += dk_pad_n_per_m[j] * np.outer(pad, pad)
            delta[sleeper, sleeper] += dk_ballast_n_per_m[j]
        return delta


def build_truth_system(vehicle: Vehicle, track: Optional[mdl.Track] = None) -> TruthSystem:
    """Assemble the truth system of ``vehicle`` on rigid (``track=None``) or flexible track.

    The flexible track (rail mass on a pad, sleeper on ballast under each wheel) is the filter's
    optional track model, :class:`~train_rough_ros.model.linear.Track`, assembled alike
    (:func:`~train_rough_ros.model.linear.with_track`); the truth adds the nonlinear contact.
    """
    K, C = mdl.suspension_matrices(vehicle)
    m = np.diag(mdl.mass_matrix(vehicle)).copy()
    f_g = mdl.gravity_force_n(vehicle)
    G = mdl.contact_geometry(vehicle)
    n_v, n_w = len(m), G.shape[0]
    track_dofs = {}
    if track is not None:
        K, C, G, m = mdl.with_track(K, C, G, m, track)
        f_g = np.concatenate([f_g, -GRAVITY_MPS2 * m[n_v:]])
        # with_track appends the 8 rails, then the 8 sleepers, in wheel order.
        track_dofs = dict(rail_dofs=np.arange(n_v, n_v + n_w),
                          sleeper_dofs=np.arange(n_v + n_w, n_v + 2 * n_w))
    boxes = np.array([mdl.axle_box_dof(j, s) for j in range(1, 5) for s in SIDES])
    return TruthSystem(m_kg=m, K=K, C=C, f_gravity_n=f_g, G=G,
                       hertz_constant=vehicle.contact.hertz_constant_n_per_m1p5,
                       contact_damping=vehicle.contact.damping_ns_per_m, box_dofs=boxes,
                       n_vehicle_dofs=n_v, **track_dofs)


def static_equilibrium(system: TruthSystem, tol: float = 1e-13,
                       K: Optional[np.ndarray] = None) -> np.ndarray:
    """Nonlinear static equilibrium on a smooth rail: Newton on ``K u = f_g + G^T lambda``.

    ``K`` replaces the system's stiffness (a varying track's stiffness at the start).
    """
    c_h = system.hertz_constant
    K = system.K if K is None else K
    stiff = K + system.G.T @ system.G * 1e9
    u = np.linalg.solve(stiff, system.f_gravity_n)
    for _ in range(100):
        delta = np.maximum(-system.G @ u, 1e-12)
        lam = c_h * delta ** 1.5
        residual = K @ u - system.f_gravity_n - system.G.T @ lam
        jac = K + system.G.T @ ((1.5 * c_h * np.sqrt(delta))[:, None] * system.G)
        step = np.linalg.solve(jac, residual)
        u = u - step
        if np.abs(step).max() < tol:
            break
    return u


@njit(cache=True)
def _accel(m_inv, K, C, f_g, G, c_h, c_d, u, v, r, rd, lam, dk_pad, dk_ballast, rails,
           sleepers):
    delta = r - G @ u
    delta_rate = rd - G @ v
    for j in range(len(delta)):
        if delta[j] > 0.0:
            force = c_h * delta[j] ** 1.5 + c_d * delta_rate[j]
            lam[j] = force if force > 0.0 else 0.0
        else:
            lam[j] = 0.0
    total = f_g - K @ u - C @ v + G.T @ lam
    # A varying track: the springs' departure from the nominal ones in K (none: no DOFs).
    for j in range(len(rails)):
        pad = dk_pad[j] * (u[rails[j]] - u[sleepers[j]])
        total[rails[j]] -= pad
        total[sleepers[j]] += pad - dk_ballast[j] * u[sleepers[j]]
    return m_inv * total


@njit(cache=True)
def _integrate(m_inv, K, C, f_g, G, c_h, c_d, r, rd, dkp, dkb, rails, sleepers, h, u, v,
               box_dofs, acc_out, lam_out):
    """RK4 over ``len(acc_out)`` steps; ``r``, ``rd``, ``dkp``, ``dkb`` at every half step.

    ``dkp``, ``dkb`` (2N+1, len(rails)) are the pad and ballast stiffness changes under each
    wheel whose rail and sleeper DOFs are ``rails``, ``sleepers`` (empty: constant track).
    Writes the axle-box accelerations and contact forces at the start of each step and returns
    the number of (step, wheel) pairs out of contact.
    """
    lam = np.zeros(G.shape[0])
    lost = 0
    for k in range(acc_out.shape[0]):
        r0, r1, r2 = r[2 * k], r[2 * k + 1], r[2 * k + 2]
        d0, d1, d2 = rd[2 * k], rd[2 * k + 1], rd[2 * k + 2]
        p0, p1, p2 = dkp[2 * k], dkp[2 * k + 1], dkp[2 * k + 2]
        b0, b1, b2 = dkb[2 * k], dkb[2 * k + 1], dkb[2 * k + 2]
        a1 = _accel(m_inv, K, C, f_g, G, c_h, c_d, u, v, r0, d0, lam, p0, b0, rails, sleepers)
        for i in range(len(box_dofs)):
            acc_out[k, i] = a1[box_dofs[i]]
        for j in range(len(lam)):
            lam_out[k, j] = lam[j]
            if lam[j] <= 0.0:
                lost += 1
        u2 = u + 0.5 * h * v
        v2 = v + 0.5 * h * a1
        a2 = _accel(m_inv, K, C, f_g, G, c_h, c_d, u2, v2, r1, d1, lam, p1, b1, rails,
                    sleepers)
        u3 = u + 0.5 * h * v2
        v3 = v + 0.5 * h * a2
        a3 = _accel(m_inv, K, C, f_g, G, c_h, c_d, u3, v3, r1, d1, lam, p1, b1, rails,
                    sleepers)
        u4 = u + h * v3
        v4 = v + h * a3
        a4 = _accel(m_inv, K, C, f_g, G, c_h, c_d, u4, v4, r2, d2, lam, p2, b2, rails,
                    sleepers)
        u += h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return lost


class TruthIntegrator:
    """Steps the truth system through chunks of input, keeping its state between them.

    ``start_delta_n_per_m``: for a track whose stiffness varies, the pad and ballast
    stiffness changes (8,) each under the wheels at the start, where the run starts from the
    static equilibrium; then every :meth:`run` takes them at every half step. None: constant.
    """

    def __init__(self, system: TruthSystem, internal_rate_hz: float,
                 start_delta_n_per_m: Optional[Tuple[np.ndarray, np.ndarray]] = None):
        self.system = system
        self.h_s = 1.0 / internal_rate_hz
        self.varying = start_delta_n_per_m is not None
        if self.varying and not len(system.rail_dofs):
            raise ValueError('a varying track needs a system with a track')
        stiffness = system.K + system.stiffness_delta(*start_delta_n_per_m) \
            if self.varying else None
        self.u = static_equilibrium(system, K=stiffness)
        self.v = np.zeros_like(self.u)
        self._m_inv = 1.0 / system.m_kg
        self._K = np.ascontiguousarray(system.K)
        self._C = np.ascontiguousarray(system.C)
        self._G = np.ascontiguousarray(system.G)
        self._rails = system.rail_dofs if self.varying else _NO_DOFS
        self._sleepers = system.sleeper_dofs if self.varying else _NO_DOFS

    def run(self, r_half_m: np.ndarray, rdot_half_mps: np.ndarray,
            dk_pad_half: Optional[np.ndarray] = None,
            dk_ballast_half: Optional[np.ndarray] = None):
        """Advance ``(len(r_half_m) - 1) // 2`` steps; input at every half step, (2N+1, 8).

        ``dk_pad_half``, ``dk_ballast_half`` (2N+1, 8): a varying track's stiffness changes
        under the wheels (N/m), given exactly when the integrator was made with them.
        Returns the axle-box accelerations (N, 8) in m/s^2 and contact forces (N, 8) in N at
        the start of each step, and the count of wheel-steps out of contact.
        """
        if (dk_pad_half is not None) != self.varying:
            raise ValueError('stiffness changes are for, and only for, a varying track')
        if not self.varying:
            dk_pad_half = dk_ballast_half = np.zeros((len(r_half_m), 0))
        n_steps = (len(r_half_m) - 1) // 2
        acc = np.empty((n_steps, len(self.system.box_dofs)))
        lam = np.empty((n_steps, self._G.shape[0]))
        lost = _integrate(self._m_inv, self._K, self._C, self.system.f_gravity_n, self._G,
                          self.system.hertz_constant, self.system.contact_damping,
                          np.ascontiguousarray(r_half_m), np.ascontiguousarray(rdot_half_mps),
                          np.ascontiguousarray(dk_pad_half),
                          np.ascontiguousarray(dk_ballast_half), self._rails, self._sleepers,
                          self.h_s, self.u, self.v, self.system.box_dofs, acc, lam)
        if not (np.all(np.isfinite(self.u)) and np.all(np.isfinite(self.v))):
            raise FloatingPointError('truth integration diverged')
        return acc, lam, int(lost)
