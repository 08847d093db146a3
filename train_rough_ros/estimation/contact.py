"""The filter's own contact force: where the linear contact stops holding (wheel flight).

The model's contact force on wheel ``j`` is ``lambda_j = P0_j + k_H,j (r_j - G_j u)``
(:mod:`~train_rough_ros.model.linear`: static load plus the linearised Hertz spring over the
contact's deflection, ``G_j u`` the wheel's displacement, minus its rail's on a track). The
real contact cannot pull: where the estimate of ``lambda_j`` falls to zero or near it, the
wheel leaves the rail and the linear model the filter inverts no longer holds.

The DKF's state is the Tustin realisation's (:mod:`~train_rough_ros.model.discretize`), not
the mechanical ``[u; u']``. From ``A_d = (I - A T/2)^-1 (I + A T/2)`` and ``B_d = (I - A T/2)^-1
B T`` the continuous state of that realisation at step ``k`` (the one its output equation
``y_k = C_d x_k + D_d p_k`` evaluates) is ``x_c,k = (I - A T/2)^-1 (x_k + B T/2 p_k) =
((A_d + I) x_k + B_d p_k) / 2``: the mean of ``x_k`` and ``x_{k+1}``. So the deflection is
``delta_k = -G q(x_c,k) + p_k``, a fixed row per wheel on the filter's ``z_k = [x_k; p_k]``,
scaled to the model's own contact stiffness (the discretisation prewarps it).
"""
from typing import Sequence

import numpy as np

from ..model.linear import SecondOrderModel, state_space, StateSpace

CHECK_FRACTION_OF_FS = 0.02     # where the readout is matched to the model (below resonance)


def deflection_readout(model: SecondOrderModel, ss: StateSpace,
                       inputs: Sequence[int]) -> np.ndarray:
    """Return ``Xi`` (m, n + m) with ``delta_k = Xi z_k`` for the wheels ``inputs`` (m).

    ``model`` the linear model whose displacement DOFs are the first half of the states of
    ``ss`` (its discrete, possibly prewarped, state space; same DOFs).
    """
    n_dof = model.n_dof
    n = ss.A.shape[0]
    if n != 2 * n_dof:
        raise ValueError(f'{n} states for {n_dof} DOFs: not a mechanical state space')
    m = len(inputs)
    G = model.G_contact[list(inputs)]                       # (m, n_dof)
    C_delta = np.hstack([-G, np.zeros((m, n_dof))])          # on the continuous state
    half_x = 0.5 * (ss.A + np.eye(n))
    half_p = 0.5 * ss.B
    readout = np.hstack([C_delta @ half_x, C_delta @ half_p + np.eye(m)])
    # The discretised model's contact stiffness is prewarped (x kappa, discretize.py): its
    # deflection is 1/kappa of the model's for the same force. Below the resonance Tustin is
    # exact, so the ratio there of the model's own deflection to the readout's gives kappa.
    f_hz = CHECK_FRACTION_OF_FS / ss.dt_s
    continuous = state_space(model, list(inputs))
    wheels = np.arange(m)
    exact = (C_delta @ np.linalg.solve(2j * np.pi * f_hz * np.eye(n) - continuous.A,
                                       continuous.B))[wheels, wheels] + 1.0
    z = np.exp(2j * np.pi * f_hz * ss.dt_s)
    discrete = (readout[:, :n] @ np.linalg.solve(z * np.eye(n) - ss.A, ss.B))[wheels, wheels] \
        + readout[wheels, n + wheels]
    return readout * np.abs(exact / discrete)[:, None]


def flight_deflection_m(model: SecondOrderModel, inputs: Sequence[int],
                        load_fraction: float) -> np.ndarray:
    """Deflection (m, per wheel) below which the contact force is under ``load_fraction P0``.

    ``P0 + k_H delta < f P0`` where ``delta < -(1 - f) P0 / k_H``.
    """
    wheels = list(inputs)
    return -(1.0 - load_fraction) * model.static_wheel_load_n[wheels] / \
        model.k_h_n_per_m[wheels]
