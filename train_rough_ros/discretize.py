"""Discretisation of the vehicle model at a sampling rate.

``tustin``: the bilinear transform ``s = (2/T)(z-1)/(z+1)`` (seed study), in the realisation of
``scipy.signal.cont2discrete(..., method='bilinear')``:
``A_d = (I - A T/2)^-1 (I + A T/2)``, ``B_d = (I - A T/2)^-1 B T``,
``C_d = C (I - A T/2)^-1``, ``D_d = D + C (I - A T/2)^-1 B T/2``.
It maps every zero at infinity to ``z = -1`` (the input stays invertible by a stable filter)
and gives the direct feedthrough ``D_d`` the DKF's input stage needs, but it warps frequency:
``H_d(e^{jwT}) = H_c(j (2/T) tan(wT/2))``. At 1 kHz that moves the wheelset-on-contact
resonance of the default coach from 166.6 Hz to 152 Hz and folds the ~540 Hz
axle-box-on-bearing modes, above Nyquist, down to ~330 Hz: the response is 12 % off at 100 Hz
and several times off near the resonance.

``tustin_prewarped`` (the default): Tustin of a model whose modes were prewarped one by one
(:func:`prewarped_state_space`). It keeps Tustin's zeros at ``z = -1`` and its well-conditioned
feedthrough, and puts each resonance below the cap where it belongs: within 0.4 % below
100 Hz at 1 kHz for the default coach (``test/test_discretize.py``).
"""
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np
import scipy.linalg as sla

from .model import (SecondOrderModel, StateSpace, _input_list, state_space,
                    state_space_from_matrices)

METHODS = ('tustin', 'tustin_prewarped')


def tustin(ss: StateSpace, fs_hz: float) -> StateSpace:
    """Bilinear (Tustin) transform of a continuous ``ss`` at sampling rate ``fs_hz``."""
    _check_continuous(ss, fs_hz)
    T = 1.0 / fs_hz
    n = ss.n_states
    lu = sla.lu_factor(np.eye(n) - 0.5 * T * ss.A)
    A_d = sla.lu_solve(lu, np.eye(n) + 0.5 * T * ss.A)
    B_d = sla.lu_solve(lu, T * ss.B)
    C_d = sla.lu_solve(lu, ss.C.T, trans=1).T
    D_d = ss.D + 0.5 * ss.C @ B_d
    return replace(ss, A=A_d, B=B_d, C=C_d, D=D_d, dt_s=T, method='tustin')


def prewarped_state_space(model: SecondOrderModel, fs_hz: float,
                          inputs: Optional[Sequence[int]] = None,
                          cap_fraction: float = 0.9) -> StateSpace:
    """Continuous state space of ``model`` with every mode prewarped for Tustin at ``fs_hz``.

    In the undamped modes ``Phi`` (``Phi^T M Phi = I``, ``Phi^T K Phi = diag(w^2)``) each
    mode's frequency becomes ``w' = (2/T) tan(w T/2)``, so that Tustin maps its resonance back
    to ``w``; its damping ratio is kept (``c'_ij = c_ij sqrt(w'_i w'_j / (w_i w_j))``) and its
    stiffness input is scaled by ``(w'/w)^2``, so that its static response is unchanged. In
    physical coordinates ``K' = M Phi diag(w'^2) Phi^T M`` and ``F' = M Phi diag((w'/w)^2)
    Phi^T F``. The contact-dashpot input stays on the wheels: spread to the axle boxes it would
    need a feedthrough of ``r'`` that a state space in ``r`` cannot carry. A mode at or above
    ``cap_fraction * fs/2`` (the axle-box-on-bearing modes, ~540 Hz) cannot be placed right by
    any transform with its zeros at ``z = -1``; it is put at the cap, its static response kept.
    """
    T = 1.0 / fs_hz
    inputs = _input_list(model, inputs)
    w2, phi = sla.eigh(model.K, model.M)
    w = np.sqrt(np.maximum(w2, 0.0))
    w_target = np.minimum(w, cap_fraction * np.pi * fs_hz)
    w_new = (2.0 / T) * np.tan(w_target * T / 2.0)
    ratio = np.where(w > 0, w_new / np.where(w > 0, w, 1.0), 1.0)
    to_physical = model.M @ phi                          # = Phi^-T
    K_new = to_physical @ np.diag(w_new ** 2) @ to_physical.T
    root = np.sqrt(ratio)
    C_new = to_physical @ (root[:, None] * (phi.T @ model.C @ phi) * root[None, :]) @ to_physical.T
    force_scale = to_physical @ np.diag(ratio ** 2) @ phi.T
    W = model.W[:, inputs]
    return state_space_from_matrices(
        model, _symmetric(K_new), _symmetric(C_new),
        force_scale @ (W * model.k_h_n_per_m[inputs]), W * model.c_h_ns_per_m, inputs)


def discrete_model(model: SecondOrderModel, fs_hz: float, method: str = 'tustin_prewarped',
                   inputs: Optional[Sequence[int]] = None) -> StateSpace:
    """Discrete state space of ``model`` at ``fs_hz`` by ``method`` (one of :data:`METHODS`)."""
    if method == 'tustin':
        return tustin(state_space(model, inputs), fs_hz)
    if method == 'tustin_prewarped':
        return replace(tustin(prewarped_state_space(model, fs_hz, inputs), fs_hz), method=method)
    raise ValueError(f'unknown discretisation {method!r}; expected one of {METHODS}')


def frequency_response(ss: StateSpace, f_hz) -> np.ndarray:
    """Frequency response (n_f, n_out, n_in) of a continuous or discrete ``ss`` at ``f_hz``."""
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    if ss.dt_s is None:
        points = 2j * np.pi * f_hz
    else:
        points = np.exp(2j * np.pi * f_hz * ss.dt_s)
    n = ss.n_states
    out = np.empty((len(f_hz), ss.C.shape[0], ss.B.shape[1]), dtype=complex)
    for k, point in enumerate(points):
        out[k] = ss.C @ np.linalg.solve(point * np.eye(n) - ss.A, ss.B) + ss.D
    return out


def _symmetric(matrix: np.ndarray) -> np.ndarray:
    return 0.5 * (matrix + matrix.T)


def _check_continuous(ss: StateSpace, fs_hz: float) -> None:
    if ss.dt_s is not None:
        raise ValueError('the state space is already discrete')
    if not np.isfinite(fs_hz) or fs_hz <= 0:
        raise ValueError(f'sampling rate must be > 0 Hz, got {fs_hz!r}')
