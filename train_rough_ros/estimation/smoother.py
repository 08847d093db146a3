"""A steady-state fixed-lag smoother of the input (the roughness under each wheel).

Model: the joint ("augmented") state ``z = [x; p]`` of the same discrete system as the DKF
(:mod:`.dkf`), with the input a random walk leaking towards zero at a corner far below the
band,

    x_k = A x_{k-1} + B p_{k-1} + w,    w ~ N(0, Q_x)
    p_k = a p_{k-1} + eta,              eta ~ N(0, Q_p),  a = exp(-2 pi f_leak / fs)
    y_k = C x_k + D p_k + v,            v ~ N(0, R)

i.e. ``z_k = Phi z_{k-1} + noise``, ``y_k = H z_k + v`` with ``H = [C D]``. The leak is
there because accelerations cannot see a constant input (a double zero at ``z = 1`` on every
path): with ``a = 1`` that mode is unobservable on the unit circle and the Riccati equation
has no stabilising solution (the joint filter drifts, Naets, Cuadrado & Desmet 2015, who
add dummy displacement measurements for the same reason). At ``f_leak`` = 0.01 Hz the
leak acts two decades below the drift high-pass (1 Hz) and leaves the band alone.

Smoother (Anderson & Moore 1979, ch. 7, the fixed-lag smoother with steady-state gains).
The steady-state one-step predictor of the joint filter, ``P`` its prior covariance
(the DARE), ``S = H P H^T + R``, ``K = P H^T S^-1``, ``L_c = Phi (I - K H)``:

    zp_{k+1} = L_c zp_k + Phi K y_k,       e_k = y_k - H zp_k    (innovations)

and, because ``Cov(z_k, e_{k+j}) = P (L_c^T)^j H^T``,

    z_{k|k+L} = zp_k + sum_{j=0..L} P (L_c^T)^j H^T S^-1 e_{k+j}

(``j = 0`` alone is the filtered estimate), with error covariance
``P - sum_j P (L_c^T)^j H^T S^-1 H L_c^j P``. Only the input rows are kept (and a
``readout``'s, the DKF's contact deflection): an FIR of ``L + 1`` taps (each
``n_rows x n_out``) on the innovations, after the filter's own recursion. Cost per sample:
``N^2 + 2 N n_out + (L + 1) n_rows n_out`` multiply-adds (``N = n + n_in``), ~13-20 µs at
``L`` = 400 for 8 sensors; ring buffers of ``L + 1`` innovations and predicted rows are the
only memory; the output does not depend on the chunking.

The lag must cover the joint filter's slow dynamics: the filtered estimate alone (lag 0)
carries almost nothing of the input in the band (its error spectrum is the input's own: the
accelerations see the input's changes, and the one sample they have of ``p_k`` cannot tell
a change of ``p_k`` from an error in ``p_{k-1}``); the look-ahead does the work. On the
vehicle models at 1 kHz the estimate has converged at 0.4 s (``docs/smoother_results.md``:
accuracy equal to the DKF's there, on four scenarios).

Why this and not the DKF with a smoother after it: the DKF (two stages with separate gains)
is not the Kalman filter of any one model, so it has no smoother of its own; the joint filter
is the optimal filter of the model the DKF assumes (up to the leak), and its fixed-lag
smoother the optimal estimate of ``p_{k-L}`` from the data up to ``k``. An augmented state
holding the last ``L`` inputs would give the same estimates through a Riccati equation of
size ``N + L n_in`` (~1600 at ``L`` = 200): the closed form above needs only the filter's.
A block RTS (backward passes over overlapping blocks) gives the same too, at two passes and
a block of latency more.

Missing outputs: the same strategy as :class:`~.dkf.SteadyStateDKF` (the gains never switch;
a short gap of one output is held, a longer one read as zero; the input paired with that
output is unknown from the gap until ``recover`` samples after it) and, since the smoother
looks ``L`` samples ahead, also for the ``L`` samples before the gap.
"""
from typing import Optional

import numpy as np

from ..jit import njit
from ..model.linear import StateSpace
from .cache import cached
from .dkf import Covariances

LEAK_HZ = 0.01          # the input's leak towards zero (module docstring)


@njit(cache=True, nogil=True, fastmath={'reassoc', 'nsz', 'contract'})
def _window_dot(w_flat, e_lin, begin, out_row):
    """``out_row += w_flat @ e_lin[begin:begin + len]`` (the FIR over one window).

    Reassociation lets the reduction vectorise (~1.4x faster); each sample's sum is still formed
    the same way whatever the chunking.
    """
    width = w_flat.shape[1]
    for i in range(w_flat.shape[0]):
        total = 0.0
        for j in range(width):
            total += w_flat[i, j] * e_lin[begin + j]
        out_row[i] += total


@njit(cache=True, nogil=True)
def _fixed_lag_run(Lc, PK, Hm, M, w_flat, Y, zp, e_lin, o_ring, count, out):
    """Filter ``Y``; write the smoothed rows ``M z_{g-L|g}`` of each sample ``g`` into ``out``.

    Rows of samples before the first (``g < L``) are NaN. ``zp`` (the predicted joint state),
    ``o_ring`` (``L + 1`` rows, row ``g % (L + 1)`` holds ``M zp_g``) and ``e_lin`` (the
    innovations, each written twice, at ``g % (L + 1)`` and ``L + 1`` rows further, so that
    the last ``L + 1`` of them are always contiguous) are updated in place.
    ``w_flat[i, j n_out + c] = W[j, i, c]``. Written out, not with ``@``: a product allocates
    a vector per sample (as :func:`.dkf._lti_run`).
    """
    N, n_out, q = zp.shape[0], Y.shape[1], M.shape[0]
    taps = o_ring.shape[0]
    nxt = np.empty(N)
    for k in range(Y.shape[0]):
        g = count + k
        pos = g % taps
        for i in range(n_out):
            total = Y[k, i]
            for j in range(N):
                total -= Hm[i, j] * zp[j]
            e_lin[pos * n_out + i] = total
            e_lin[(pos + taps) * n_out + i] = total
        for i in range(q):
            total = 0.0
            for j in range(N):
                total += M[i, j] * zp[j]
            o_ring[pos, i] = total
        for i in range(N):
            total = 0.0
            for j in range(N):
                total += Lc[i, j] * zp[j]
            for j in range(n_out):
                total += PK[i, j] * Y[k, j]
            nxt[i] = total
        for i in range(N):
            zp[i] = nxt[i]
        first = g - (taps - 1)
        if first < 0:
            for i in range(q):
                out[k, i] = np.nan
            continue
        for i in range(q):
            out[k, i] = o_ring[first % taps, i]
        _window_dot(w_flat, e_lin, (first % taps) * n_out, out[k])


def warm_up() -> None:
    """Load the compiled smoother loop now (from numba's cache), as :func:`.dkf.warm_up`."""
    _fixed_lag_run(np.eye(2), np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 2)),
                   np.zeros((1, 2)), np.zeros((1, 1)), np.zeros(2), np.zeros(4),
                   np.zeros((2, 1)), 0, np.empty((1, 1)))


def _joint_model(ss: StateSpace, cov: Covariances, leak_hz: float):
    """``Phi, H, Q, R`` of the joint state ``[x; p]`` (module docstring)."""
    n, m, n_out = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]
    a = np.exp(-2 * np.pi * leak_hz * ss.dt_s)
    Phi = np.block([[ss.A, ss.B], [np.zeros((m, n)), a * np.eye(m)]])
    H = np.hstack([ss.C, ss.D])
    Q = np.diag(np.concatenate([np.full(n, float(cov.q_x)),
                                np.broadcast_to(cov.q_p, (m,)).astype(float)]))
    R = np.diag(np.broadcast_to(cov.r, (n_out,)).astype(float))
    return Phi, H, Q, R


def joint_prior_covariance(Phi, H, Q, R) -> np.ndarray:
    """Solve the filter DARE for its stabilising ``P``, in scaled coordinates.

    Model units span ~15 decades (m, m/s, ``D`` ~ 1e6 (m/s^2)/m, ``Q_x`` ~ 1e-18): unscaled,
    the QZ reordering fails. Each joint state is scaled by its column of ``R^-1/2 H`` (every
    state's unit effect on the whitened outputs becomes 1), the outputs are whitened.
    """
    import scipy.linalg as sla          # here: a cached smoother needs none of scipy.linalg
    r_half = np.sqrt(np.diag(R))
    scale = np.linalg.norm(H / r_half[:, None], axis=0)
    scale[scale == 0] = 1.0
    Phi_s = Phi * scale[:, None] / scale[None, :]
    H_s = H / r_half[:, None] / scale[None, :]
    Q_s = Q * np.outer(scale, scale)
    # A floor on the process noise keeps a Q_x = 0 problem solvable, as steady_state_gains.
    Q_s = Q_s + np.diag(np.full(len(scale), 1e-30 * np.abs(Q_s).max()))
    P = sla.solve_discrete_are(Phi_s.T, H_s.T, Q_s, np.eye(len(r_half))) / np.outer(scale, scale)
    P = 0.5 * (P + P.T)
    S = H @ P @ H.T + R
    gain = P @ H.T @ np.linalg.inv(S)
    residual = Phi @ (P - gain @ S @ gain.T) @ Phi.T + Q - P
    if np.abs(residual).max() > 1e-6 * np.abs(P).max():
        raise ValueError('the joint Riccati equation was not solved to 1e-6')
    return P


def fixed_lag_gains(ss: StateSpace, cov: Covariances, lag_samples: int,
                    leak_hz: float = LEAK_HZ, readout: Optional[np.ndarray] = None):
    """Gains of the fixed-lag smoother (module docstring) and its input error covariances.

    Returns ``Lc, PK, H, M, W``: ``M`` the rows smoothed (the inputs, then the ``readout``
    rows on ``[x; p]`` if any), ``W[j] = M P (L_c^T)^j H^T S^-1``; and the input error
    covariances of the prediction, the filtered and the smoothed estimates.
    """
    Phi, H, Q, R = _joint_model(ss, cov, leak_hz)
    n, m = ss.A.shape[0], ss.B.shape[1]
    M = np.hstack([np.zeros((m, n)), np.eye(m)])
    if readout is not None:
        M = np.vstack([M, np.atleast_2d(readout)])
    P = joint_prior_covariance(Phi, H, Q, R)
    S = H @ P @ H.T + R
    S_inv = np.linalg.inv(0.5 * (S + S.T))
    K = P @ H.T @ S_inv
    Lc = Phi - Phi @ K @ H
    W = np.empty((lag_samples + 1, len(M), ss.C.shape[0]))
    reduction = np.zeros((m, m))
    filtered = None
    cross = M @ P                        # M P (L_c^T)^j
    for j in range(lag_samples + 1):
        X = cross @ H.T
        W[j] = X @ S_inv
        reduction += W[j][:m] @ X[:m].T
        if j == 0:
            filtered = P[n:, n:] - reduction
        cross = cross @ Lc.T
    return Lc, Phi @ K, H, M, W, {'predicted': P[n:, n:].copy(), 'filtered': filtered,
                                  'smoothed': P[n:, n:] - reduction}


class FixedLagSmoother:
    """Fixed-lag smoother of the inputs, the interface of :class:`~.dkf.SteadyStateDKF`.

    ``run(Y)`` returns as many rows as ``Y`` has, each ``lag_samples`` samples late: row ``i``
    of a call that began at sample ``c`` (samples counted from the start, or from the last
    :meth:`flush`) is the smoothed input of sample ``c + i - lag_samples``. The first
    ``lag_samples`` rows after a start are NaN (no such sample) and marked in
    :attr:`last_unknown`, whatever ``blank``. :meth:`flush` returns the last ``lag_samples``
    rows (each smoothed with the data there are after it) and starts the smoother afresh.
    ``readout`` (rows on ``[x; p]``, as the DKF's): :attr:`last_readout` holds their smoothed
    values for the same (delayed) samples. ``input_variance``: the model's error variance of
    the smoothed input (most of it the leaked constant the accelerations cannot see, as for
    the DKF's: fusion weights use only ratios); ``filtered_input_variance``: at lag 0.
    """

    def __init__(self, ss: StateSpace, cov: Covariances, max_hold: int = 5,
                 recover: int = 500, lag_samples: int = 200, leak_hz: float = LEAK_HZ,
                 readout: Optional[np.ndarray] = None):
        if int(lag_samples) != lag_samples or lag_samples < 0:
            raise ValueError('lag_samples must be an integer >= 0')
        self.ss, self.cov, self.max_hold, self.recover = ss, cov, max_hold, recover
        self.lag, self.readout, self.last_readout = int(lag_samples), readout, None
        self.n, self.m, self.n_out = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]
        extra = [] if readout is None else [np.ascontiguousarray(readout).tobytes()]
        self.Lc, self.PK, self.Hm, self.M, self.W, self.error_covariance = cached(
            'fixed_lag_gains', [np.ascontiguousarray(a).tobytes() for a in (
                ss.A, ss.B, ss.C, ss.D, cov.q_p, cov.r, np.float64(cov.q_x))] +
            [self.lag, float(leak_hz), float(ss.dt_s)] + extra,
            lambda: fixed_lag_gains(ss, cov, self.lag, leak_hz, readout))
        # The FIR's taps side by side, to meet the innovations' contiguous window.
        self._w_flat = np.ascontiguousarray(self.W.transpose(1, 0, 2).reshape(len(self.M), -1))
        self.input_variance = np.diag(self.error_covariance['smoothed']).copy()
        self.filtered_input_variance = np.diag(self.error_covariance['filtered']).copy()
        self.last_unknown = np.zeros((0, self.m), dtype=bool)
        self._start()

    def _start(self) -> None:
        """Set the state of a smoother that has seen no data."""
        taps = self.lag + 1
        self.z = np.zeros(self.n + self.m)                  # predicted joint state
        self._e_lin = np.zeros(2 * taps * self.n_out)      # innovations, twice (the loop)
        self._o_ring = np.zeros((taps, len(self.M)))
        self._last = np.full(self.n_out, np.nan)
        self._missing_run = np.zeros(self.n_out, dtype=int)
        self._count = 0
        self._blank_until = np.full(self.n_out, -1, dtype=np.int64)
        # Unknown flags of the samples filtered but not yet output (the padding at first).
        self._pending_unknown = np.ones((self.lag, self.m), dtype=bool)

    def _bridge_gaps(self, Y: np.ndarray, measured: np.ndarray):
        """Hold short gaps, zero long ones (as SteadyStateDKF.run); returns the gap mask."""
        gaps = np.zeros(Y.shape, dtype=bool)
        for k in np.flatnonzero(~measured.all(axis=1)):
            if k > 0:
                self._last = np.where(measured[k - 1], Y[k - 1], self._last)
                self._missing_run[measured[k - 1]] = 0       # consecutive ones only
            gap = ~measured[k]
            self._missing_run[gap] += 1
            self._missing_run[~gap] = 0
            hold = gap & (self._missing_run <= self.max_hold) & np.isfinite(self._last)
            Y[k] = np.where(hold, self._last, np.where(gap, 0.0, Y[k]))
            gaps[k] = gap
        if len(Y):
            self._last = np.where(measured[-1], Y[-1], self._last)
            self._missing_run = np.where(measured[-1], 0, self._missing_run)
        return gaps

    def _unknown(self, gaps: np.ndarray) -> np.ndarray:
        """Unknown flags of the rows output now; keeps those of the ``lag`` samples after.

        Rows of ``flags`` are samples ``c - lag ... c + n - 1``; a gap at sample ``g`` of an
        output makes its input unknown from ``g - lag`` (the look-ahead) to ``g + recover``.
        """
        n, lag, m = len(gaps), self.lag, min(self.m, self.n_out)
        index = self._count + np.arange(n)
        fresh = np.zeros((n, self.m), dtype=bool)
        fresh[:, :m] = index[:, None] <= self._blank_until[None, :m]   # spans from earlier
        flags = np.vstack([self._pending_unknown, fresh])
        for k in np.flatnonzero(gaps.any(axis=1)):
            gap = gaps[k, :m]
            self._blank_until[:m][gap] = self._count + k + self.recover
            flags[k:lag + k + self.recover + 1, :m][:, gap] = True
        self._pending_unknown = flags[n:]
        return flags[:n]

    def _split(self, rows: np.ndarray, unknown: np.ndarray, blank: bool) -> np.ndarray:
        """Split smoothed rows into inputs and readout; set the ``last_*`` attributes."""
        self.last_unknown = unknown
        self.last_readout = rows[:, self.m:] if self.readout is not None else None
        out = rows[:, :self.m].copy()
        if blank:
            out[unknown] = np.nan
        return out

    def run(self, Y: np.ndarray, blank: bool = True) -> np.ndarray:
        """Smooth ``Y`` (n_samples, n_out), NaN where missing; returns (n, n_in), ``lag`` late.

        Inputs disturbed by a gap (and the start's padding) are NaN; with ``blank=False``
        the disturbed ones keep their values and :attr:`last_unknown` marks them instead.
        """
        Y = np.array(Y, dtype=float, ndmin=2)
        gaps = self._bridge_gaps(Y, np.isfinite(Y))
        rows = np.empty((len(Y), len(self.M)))
        _fixed_lag_run(self.Lc, self.PK, self.Hm, self.M, self._w_flat,
                       np.ascontiguousarray(Y), self.z, self._e_lin, self._o_ring, self._count,
                       rows)
        unknown = self._unknown(gaps)
        self._count += len(Y)
        return self._split(rows, unknown, blank)

    def flush(self, blank: bool = True) -> np.ndarray:
        """Return the last ``lag`` samples' inputs (fewer if fewer were seen), then restart.

        Each is smoothed with the data that follow it (``p_{g|end}``); :attr:`last_unknown`
        and :attr:`last_readout` refer to them, as after :meth:`run`.
        """
        taps, count = self.lag + 1, self._count
        first = max(0, count - self.lag)
        rows = np.empty((count - first, len(self.M)))
        for row, g in enumerate(range(first, count)):
            ahead = np.arange(g, count) % taps
            e = self._e_lin[:taps * self.n_out].reshape(taps, self.n_out)[ahead]
            rows[row] = self._o_ring[g % taps] + np.einsum('jic,jc->i', self.W[:len(ahead)], e)
        unknown = self._pending_unknown[len(self._pending_unknown) - len(rows):].copy()
        self._start()
        return self._split(rows, unknown, blank)

    def error_psd(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Return the model's PSD of the smoothed input error, per input (n_f, n_in), m^2/Hz.

        See :func:`input_error_psd`.
        """
        return input_error_psd(self.ss, self.cov, smoother_response(self, freqs_hz), freqs_hz)


def smoother_response(smoother: FixedLagSmoother, freqs_hz: np.ndarray) -> np.ndarray:
    """Frequency response (n_f, n_in, n_out) from outputs to smoothed inputs, lag removed."""
    dt = smoother.ss.dt_s
    N, m = smoother.n + smoother.m, smoother.m
    out = np.empty((len(freqs_hz), m, smoother.n_out), dtype=complex)
    taps = np.arange(smoother.lag + 1)
    for i, f in enumerate(freqs_hz):
        z = np.exp(2j * np.pi * f * dt)
        zp = np.linalg.solve(z * np.eye(N) - smoother.Lc, smoother.PK)     # y -> zp
        innovation = np.eye(smoother.n_out) - smoother.Hm @ zp
        fir = np.tensordot(z ** taps, smoother.W[:, :m], axes=(0, 0))      # sum W_j z^j
        out[i] = zp[smoother.n:] + fir @ innovation
    return out


def dkf_response(dkf, freqs_hz: np.ndarray) -> np.ndarray:
    """Frequency response (n_f, n_in, n_out) of a :class:`~.dkf.SteadyStateDKF`'s inputs."""
    N = dkf.F.shape[0]
    out = np.empty((len(freqs_hz), dkf.m, dkf.H.shape[1]), dtype=complex)
    for i, f in enumerate(freqs_hz):
        z = np.exp(2j * np.pi * f * dkf.ss.dt_s)
        out[i] = np.linalg.solve(np.eye(N) - dkf.F / z, dkf.H)[dkf.n:]
    return out


def input_error_psd(ss: StateSpace, cov: Covariances, response: np.ndarray,
                    freqs_hz: np.ndarray) -> np.ndarray:
    """PSD of the input error ``p - T y`` (n_f, n_in), m^2/Hz, on the filters' model.

    ``y = G p + v`` with ``G(z) = C (zI - A)^-1 B + D``, ``p`` the random walk (PSD
    ``Q_p dt / |1 - z^-1|^2``), ``v`` white (``R dt``); ``Q_x`` neglected (it is ~1e-18).
    ``T``: :func:`smoother_response` or :func:`dkf_response`. Only a model's statement
    (Maes et al. 2016 use the same for the uncertainty of a steady-state input estimate):
    the real roughness is not a random walk.
    """
    dt, n = ss.dt_s, ss.A.shape[0]
    q_p = np.broadcast_to(cov.q_p, (ss.B.shape[1],)).astype(float)
    r = np.broadcast_to(cov.r, (ss.C.shape[0],)).astype(float)
    out = np.empty((len(freqs_hz), ss.B.shape[1]))
    for i, f in enumerate(freqs_hz):
        z = np.exp(2j * np.pi * f * dt)
        G = ss.C @ np.linalg.solve(z * np.eye(n) - ss.A, ss.B) + ss.D
        T = response[i]
        through_p = np.eye(len(q_p)) - T @ G
        s_p = q_p * dt / np.abs(1 - 1 / z) ** 2
        out[i] = 2 * ((np.abs(through_p) ** 2) @ s_p + (np.abs(T) ** 2) @ (r * dt))
    return out
