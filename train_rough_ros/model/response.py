"""Frequency response of a linear vehicle model: roughness to axle-box accelerations.

For ``M u'' + C u' + K u = W (K_H r + c_H r')`` (seed eq. 1 with the linearised contact,
:mod:`.linear`) and a harmonic roughness ``r = R e^{i w t}``:
``U = (K - w^2 M + i w C)^-1 W (K_H + i w c_H) R`` and the sensed axle-box acceleration is
``A = -w^2 W^a U``. Continuous time, no discretisation: the self-calibration compares it with
measured spectra, and the filter's Tustin model follows from the calibrated physical values.
"""
import numpy as np

from .linear import SecondOrderModel


def acceleration_frf(model: SecondOrderModel, f_hz: np.ndarray) -> np.ndarray:
    """Return ``H`` (nf, n_sensors, n_wheels), axle-box acceleration per roughness (m/s^2 / m).

    ``H[k, i, j] = A_i / R_j`` at ``f_hz[k]`` (module docstring), every wheel an input.
    """
    w = 2.0 * np.pi * np.asarray(f_hz, dtype=float)
    impedance = (model.K[None] - (w ** 2)[:, None, None] * model.M[None]
                 + 1j * w[:, None, None] * model.C[None])
    force = model.W[None] * (model.k_h_n_per_m[None, None, :]
                             + 1j * w[:, None, None] * model.c_h_ns_per_m)
    displacement = np.linalg.solve(impedance, force)
    return -(w ** 2)[:, None, None] * np.einsum('sn,fnw->fsw', model.sensor_rows, displacement)


def wheelset_inputs(wheelset: int) -> list:
    """Input indices of a wheelset's two wheels (left, right) in ``H``'s last axis."""
    return [2 * (wheelset - 1), 2 * (wheelset - 1) + 1]


def inversion(H_group: np.ndarray) -> np.ndarray:
    """Return what turns one wheelset's sensor spectra into its rails' roughness.

    ``H_group`` (..., nf, n_g, 2): the wheelset's sensors against its two wheels. Two sensors:
    ``H^-1`` (..., nf, 2, 2), rows the wheels (``R = H^-1 Y``). One sensor: the weight
    ``1 / (|H_L|^2 + |H_R|^2)`` (..., nf) of its power, the other rail's roughness taken alike
    in spectrum (it cannot be told apart).
    """
    if H_group.shape[-2] == 2:
        return np.linalg.inv(H_group)
    return 1.0 / np.sum(np.abs(H_group[..., 0, :]) ** 2, axis=-1)
