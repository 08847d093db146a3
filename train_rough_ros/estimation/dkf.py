"""The Dual Kalman Filter (Eftekhar Azam, Chatzi & Papadimitriou 2015) for unknown inputs.

System, discrete (``x_k = A x_{k-1} + B p_{k-1}``, ``y_k = C x_k + D p_k``, as Tustin gives it):

    p_k = p_{k-1} + eta_k,           eta ~ N(0, Q_p)         (input as a random walk)
    x_k = A x_{k-1} + B p_{k-1} + w, w   ~ N(0, Q_x)
    y_k = C x_k + D p_k + v,         v   ~ N(0, R)

One step, given ``x_{k-1}, p_{k-1}``:

1. state prediction      ``x_k^- = A x_{k-1} + B p_{k-1}``,  ``P_x^- = A P_x A^T + Q_x``
2. input stage           ``P_p^- = P_p + Q_p``,
   ``G_p = P_p^- D^T (D P_p^- D^T + R)^-1``,
   ``p_k = p_{k-1} + G_p (y_k - C x_k^- - D p_{k-1})``,  ``P_p = P_p^- - G_p D P_p^-``
3. state stage           ``G_x = P_x^- C^T (C P_x^- C^T + R)^-1``,
   ``x_k = x_k^- + G_x (y_k - C x_k^- - D p_k)``,        ``P_x = P_x^- - G_x C P_x^-``

The input stage predicts the output from the *propagated* state ``C x_k^-``; the published
form ``y_k - C x_{k-1} - D p_k^-`` makes the input absorb the state's own change over one step
and loses the long wavelengths unless ``Q_x`` is tiny (``shared/ESTIMATION_NOTES.md``).
Covariances are kept symmetric and gains come from Cholesky solves, never inverses.

The two covariance recursions do not depend on the data, so their fixed points are two
discrete algebraic Riccati equations: :class:`SteadyStateDKF` uses those constant gains and
is a linear time-invariant filter ``z_k = F z_{k-1} + H y_k`` on ``z = [x; p]``.
Units follow the model: here ``p`` is roughness in m, so ``Q_p`` is m^2 per sample, ``R`` is
(m/s^2)^2 and ``Q_x`` is in the units of the model's states squared.
"""
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..model.linear import StateSpace
from ..jit import njit
from .cache import cached


@njit(cache=True, nogil=True)
def _lti_run(F, drive, z, n_state, out):
    """``z_k = F z_{k-1} + drive_k``; writes ``z_k[n_state:]`` into ``out[k]``; returns z.

    Written out, not ``F @ z``: the product allocated a vector per sample, half the time.
    """
    n = z.shape[0]
    current, nxt = z.copy(), np.empty_like(z)
    for k in range(drive.shape[0]):
        for i in range(n):
            total = drive[k, i]
            for j in range(n):
                total += F[i, j] * current[j]
            nxt[i] = total
        current, nxt = nxt, current
        out[k] = current[n_state:]
    return current


def _averaged(values: np.ndarray, previous: Optional[np.ndarray]):
    """Mean of each row and the one before (``previous`` before the first); returns the new last.

    The readout of a filter on a Tustin model carries the undamped oscillation at Nyquist
    that its zero at ``z = -1`` leaves (the band-pass removes it from the roughness later);
    the two-sample mean, the trapezoidal rule's own, cancels it (measured on the contact's
    deflection: 25 um rms above 400 Hz, against ~10 um in the band).
    """
    if not len(values):
        return values, previous
    before = np.vstack([values[:1] if previous is None else previous[None, :], values[:-1]])
    return 0.5 * (values + before), values[-1].copy()


def warm_up() -> None:
    """Load the compiled filter loop now (from numba's cache: ~0.2 s on its first call).

    Offline processing does it first and times it apart (``startup_s``), the node before its
    first sample.
    """
    _lti_run(np.eye(2), np.zeros((1, 2)), np.zeros(2), 1, np.empty((1, 1)))


@dataclass(frozen=True)
class Covariances:
    """Noise covariances of the DKF (diagonal): per-input ``Q_p``, scalar ``Q_x``, ``R``."""

    q_p: np.ndarray       # (n_in,) m^2 per sample
    q_x: float            # state units^2 per sample, times I
    r: np.ndarray         # (n_out,) (m/s^2)^2

    def __post_init__(self):
        for name in ('q_p', 'r'):
            value = np.asarray(getattr(self, name), dtype=float)
            if np.any(~np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f'{name} must be finite and > 0')
        if not np.isfinite(self.q_x) or self.q_x < 0:
            raise ValueError('q_x must be finite and >= 0')


def _gain(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Kalman gain ``P H^T (H P H^T + R)^-1`` by a Cholesky solve; returns gain and S."""
    import scipy.linalg as sla          # here: a cached filter needs none of scipy.linalg
    S = H @ P @ H.T + R
    S = 0.5 * (S + S.T)
    factor = sla.cho_factor(S)
    gain = sla.cho_solve(factor, H @ P).T
    return gain, S


class DualKalmanFilter:
    """Time-varying DKF; ``step`` one sample, ``run`` many. ``mask`` marks present outputs."""

    def __init__(self, ss: StateSpace, cov: Covariances, p0_var: float = 1e-8,
                 x0_var: float = 0.0, readout: Optional[np.ndarray] = None):
        self.readout, self.last_readout, self._previous = readout, None, None
        self.A, self.B, self.C, self.D = ss.A, ss.B, ss.C, ss.D
        n, m = ss.A.shape[0], ss.B.shape[1]
        self.Q_p = np.diag(np.broadcast_to(cov.q_p, (m,)).astype(float))
        self.Q_x = cov.q_x * np.eye(n)
        self.R = np.diag(np.broadcast_to(cov.r, (ss.C.shape[0],)).astype(float))
        self.x = np.zeros(n)
        self.p = np.zeros(m)
        self.P_x = x0_var * np.eye(n)
        self.P_p = p0_var * np.eye(m)

    def step(self, y: np.ndarray, mask: Optional[np.ndarray] = None) -> np.ndarray:
        """Update with one output sample ``y`` (n_out,); returns the input estimate ``p_k``."""
        if mask is None:
            mask = np.isfinite(y)
        x_pred = self.A @ self.x + self.B @ self.p
        P_x = self.A @ self.P_x @ self.A.T + self.Q_x
        P_p = self.P_p + self.Q_p
        if mask.any():
            y_m, C, D = y[mask], self.C[mask], self.D[mask]
            R = self.R[np.ix_(mask, mask)]
            G_p, S_p = _gain(P_p, D, R)
            self.p = self.p + G_p @ (y_m - C @ x_pred - D @ self.p)
            P_p = P_p - G_p @ S_p @ G_p.T
            G_x, S_x = _gain(P_x, C, R)
            x_pred = x_pred + G_x @ (y_m - C @ x_pred - D @ self.p)
            P_x = P_x - G_x @ S_x @ G_x.T
        self.x = x_pred
        self.P_x = 0.5 * (P_x + P_x.T)
        self.P_p = 0.5 * (P_p + P_p.T)
        return self.p.copy()

    def run(self, Y: np.ndarray) -> np.ndarray:
        """Filter ``Y`` (n_samples, n_out), NaN where a sample is missing; returns inputs.

        With a :attr:`readout` (rows on ``[x; p]``), :attr:`last_readout` holds its values.
        """
        out = np.empty((len(Y), self.B.shape[1]))
        readout = None if self.readout is None else np.empty((len(Y), len(self.readout)))
        for k, y in enumerate(Y):
            out[k] = self.step(y)
            if readout is not None:
                readout[k] = self.readout @ np.concatenate([self.x, self.p])
        if readout is not None:
            self.last_readout, self._previous = _averaged(readout, self._previous)
        return out


def steady_state_gains(ss: StateSpace, cov: Covariances, mask: Optional[np.ndarray] = None):
    """Constant gains ``G_p, G_x`` and prior covariances from the two DAREs.

    Input stage: ``P_p^-`` solves the DARE of ``(A=I, C=D, Q=Q_p, R)``; state stage: ``P_x^-``
    solves that of ``(A, C, Q_x, R)`` (a tiny floor keeps ``Q_x = 0`` solvable).
    """
    import scipy.linalg as sla
    if mask is None:
        mask = np.ones(ss.C.shape[0], dtype=bool)
    C, D = ss.C[mask], ss.D[mask]
    R = np.diag(np.broadcast_to(cov.r, (ss.C.shape[0],))[mask].astype(float))
    m, n = ss.B.shape[1], ss.A.shape[0]
    Q_p = np.diag(np.broadcast_to(cov.q_p, (m,)).astype(float))
    P_p = sla.solve_discrete_are(np.eye(m), D.T, Q_p, R)
    G_p, _ = _gain(P_p, D, R)
    q_x = max(cov.q_x, 1e-30 * np.abs(ss.A).max())
    P_x = sla.solve_discrete_are(ss.A.T, C.T, q_x * np.eye(n), R)
    G_x, _ = _gain(P_x, C, R)
    return G_p, G_x, P_p, P_x


class SteadyStateDKF:
    """The DKF with constant gains: ``z_k = F z_{k-1} + H y_k``, ``z = [x; p]``.

    From the steps above with fixed ``G_p, G_x``:
    ``p_k = (I - G_p (C B + D)) p_{k-1} - G_p C A x_{k-1} + G_p y_k`` and
    ``x_k = (I - G_x C)(A x_{k-1} + B p_{k-1}) - G_x D p_k + G_x y_k``.

    Missing outputs. Acceleration outputs put a double zero at ``z = 1`` on every path, so the
    filter, an inverse, has double poles there: any error in one sample grows into a ramp
    (a single wrong sample: up to 0.6 mm of drift within 0.2 s on the default coach) until the
    drift high-pass removes it, and switching its gains sample by sample (other gains, or
    prediction only, whenever a sample is missing) makes it diverge outright (measured:
    +0.1 % growth per step at 5 % incomplete samples). So the filter never switches: a short
    gap of one output (up to ``max_hold`` samples) is bridged with its last value, a longer
    outage with a zero reading (the bias-free mean; the filter's own prediction, tried too,
    leaves larger errors once the output returns), and the input paired with that output
    (output ``i`` with input ``i``, a square ``D``) is reported as NaN from the gap until
    ``recover`` samples after it; the estimator leaves that wheel, and the other wheel of its
    wheelset, out of the fusion meanwhile.
    """

    def __init__(self, ss: StateSpace, cov: Covariances, max_hold: int = 5,
                 recover: int = 500, readout: Optional[np.ndarray] = None):
        self.ss, self.cov, self.max_hold, self.recover = ss, cov, max_hold, recover
        # Rows on z = [x; p] evaluated at every sample (the contact's deflection, contact.py).
        self.readout, self.last_readout, self._previous = readout, None, None
        self.n, self.m = ss.A.shape[0], ss.B.shape[1]
        self.z = np.zeros(self.n + self.m)
        G_p, G_x, self._P_p, self._P_x = cached(
            'steady_state_gains', [np.ascontiguousarray(a).tobytes() for a in (
                ss.A, ss.B, ss.C, ss.D, cov.q_p, cov.r, np.float64(cov.q_x))],
            lambda: steady_state_gains(ss, cov))
        A, B, C, D = ss.A, ss.B, ss.C, ss.D
        n, m = self.n, self.m
        F_pp = np.eye(m) - G_p @ (C @ B + D)
        F_px = -G_p @ C @ A
        I_GC = np.eye(n) - G_x @ C
        self.F = np.block([[I_GC @ A - G_x @ D @ F_px, I_GC @ B - G_x @ D @ F_pp],
                           [F_px, F_pp]])
        self.H = np.vstack([G_x - G_x @ D @ G_p, G_p])
        self.input_variance = np.diag(self._P_p).copy()
        n_out = ss.C.shape[0]
        self._last = np.full(n_out, np.nan)
        self._missing_run = np.zeros(n_out, dtype=int)
        self._count = 0                                   # samples filtered so far
        self._blank_until = np.full(n_out, -1, dtype=np.int64)   # absolute sample index

    def run(self, Y: np.ndarray, blank: bool = True) -> np.ndarray:
        """Filter ``Y`` (n_samples, n_out), NaN where missing; returns the inputs (n, n_in).

        Inputs disturbed by a gap are NaN; with ``blank=False`` they keep their (disturbed)
        values and :attr:`last_unknown` marks them instead.
        """
        Y = np.array(Y, dtype=float, ndmin=2)
        measured = np.isfinite(Y)
        base = self._count
        index = base + np.arange(len(Y))
        blank_mask = index[:, None] <= self._blank_until[None, :]   # spans from earlier calls
        for k in np.flatnonzero(~measured.all(axis=1)):
            if k > 0:
                self._last = np.where(measured[k - 1], Y[k - 1], self._last)
                # A run of missing samples ends with a sample: count consecutive ones only
                # (as the end of a call does), or the count would depend on the chunking.
                self._missing_run[measured[k - 1]] = 0
            gap = ~measured[k]
            self._missing_run[gap] += 1
            self._missing_run[~gap] = 0
            hold = gap & (self._missing_run <= self.max_hold) & np.isfinite(self._last)
            Y[k] = np.where(hold, self._last, np.where(gap, 0.0, Y[k]))
            self._blank_until[gap] = base + k + self.recover
            blank_mask[k:k + self.recover + 1, gap] = True
        if len(Y):
            self._last = np.where(measured[-1], Y[-1], self._last)
            self._missing_run = np.where(measured[-1], 0, self._missing_run)
        drive = np.ascontiguousarray(Y @ self.H.T)
        if self.readout is None:
            out = np.empty((len(Y), self.m))
            self.z = _lti_run(self.F, drive, self.z, self.n, out)
        else:
            states = np.empty((len(Y), self.n + self.m))
            self.z = _lti_run(self.F, drive, self.z, 0, states)
            out = states[:, self.n:].copy()
            self.last_readout, self._previous = _averaged(states @ self.readout.T,
                                                          self._previous)
        self._count += len(Y)
        m = min(self.m, blank_mask.shape[1])
        self.last_unknown = np.zeros(out.shape, dtype=bool)
        self.last_unknown[:, :m] = blank_mask[:, :m]
        if blank:
            out[self.last_unknown] = np.nan
        return out

    def run_with_residuals(self, Y: np.ndarray):
        """Filter complete ``Y``; returns the inputs and the a posteriori output residuals.

        ``e_k = y_k - C x_k - D p_k`` (n, n_out), for the L-curve of :mod:`tune`.
        """
        Y = np.asarray(Y, dtype=float)
        z_all = np.empty((len(Y), self.n + self.m))
        self.z = _lti_run(self.F, np.ascontiguousarray(Y @ self.H.T), self.z, 0, z_all)
        p = z_all[:, self.n:]
        return p, Y - z_all[:, :self.n] @ self.ss.C.T - p @ self.ss.D.T
