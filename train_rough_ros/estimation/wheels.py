"""What turns with a wheel: its periodic profile, learned and subtracted bin by bin (issue #16).

A wheel's estimated input on the chainage grid (:class:`~.binning.WheelGrid`, raw, i.e. with
the filter's random-walk drift) is ``y(x) = r(x) + w(phi(x)) + drift + noise``: the rail
``r`` it rolls over, its own out-of-roundness ``w`` at the rolled phase
``phi(x) = (x - x_0) / C mod 1``, ``C`` its circumference. What repeats every revolution is
the wheel's (the synchronous average over revolutions, Pieringer & Kropp 2022; the comb
filter at the circumference of Carrigan & Talbot 2023 is its fixed-gain form). One
:class:`WheelProfileTracker` per wheel:

1. **Drift.** Learning reads ``d = y - m_C(y)``, ``m_C`` the moving mean over exactly one
   circumference (fractional end weights): its transfer ``sinc(f C)`` is zero at every
   harmonic ``k / C``, so ``1 - sinc`` leaves them untouched and removes the drift.
2. **Warm-up.** The first ``warmup_m`` of learnable bins are held. ``C`` is sought within
   ``+-search_fraction`` of the nominal by the whitened harmonic sum
   ``J(C) = sum_k Q(k / C)``, ``Q`` the periodogram of ``d`` over its local median (the
   generalised likelihood of a line spectrum in coloured noise), then refined by the phase
   slope of the harmonics from revolution to revolution (Gauss-Newton, below). The held bins
   go out with the profile learned from them subtracted.
3. **Revolutions.** Each revolution ``j`` is resampled onto ``n_phase`` points
   ``x_0 + (j + m / n_phase) C`` (Lanczos-4 interpolation: flat to 0.3 cycles per bin,
   where linear interpolation would lose 1-2 dB at 4-5 cm). The last ``window_revolutions``
   are kept. Per phase point, values off the median of the revolutions by more than
   ``outlier_sigma`` robust standard deviations (and ``outlier_dilate_m`` around them) are
   not used: a weld or a squat meets a wheel once, a flat every revolution (it is the median).
4. **Profile.** ``P_k`` (harmonic ``k`` of the mean revolution) with its noise ``var_k``
   (the revolution-to-revolution scatter over the revolutions used) is shrunk by the Wiener
   gain ``g_k = max(0, 1 - var_k / |P_k|^2)``: a wheel without roughness subtracts ~nothing.
   The profile ``sum_k g_k P_k e^(2 pi i k phi)`` is kept 8x oversampled and read at each
   bin's phase by linear interpolation (band-limited to 0.1 %).
5. **Subtraction, causal.** After the warm-up each bin gets the profile learned from the
   revolutions complete before it (a revolution completes half a circumference plus the
   kernel after its end); so the output does not depend on how the bins are chunked.
6. **Phase slope.** If the true circumference is ``C (1 + eps)``, harmonic ``k`` of
   revolution ``j`` turns as ``e^(-2 pi i k eps j)``; the weighted least-squares slope of
   ``Im(F_jk conj(P_k)) / |P_k|^2`` over the strong harmonics gives ``eps`` and its standard
   error. Every ``refine_every`` revolutions ``C`` is corrected where the slope is
   significant (3 sigma), the kept revolutions rotated into the new frame: the tracker
   follows slow slip and odometry scale drift.

NaN bins and flagged bins are not learned from but get the profile subtracted; flags pass
through. Memory is bounded: the window's revolutions and about one circumference of bins.
"""
from dataclasses import dataclass, field, replace
from typing import List, Optional, Tuple

import numpy as np

from . import quality
from .wheel_flats import (MASK_AFTER_M, STRIKE_AFTER_M, STRIKE_BEFORE_M, SAME_FLAT_M, Flat,
                          FlatParams, circular_distance_m, wheel_flats)
from ..jit import njit

LANCZOS_A = 4                 # Lanczos kernel half-width (taps each side)
OVERSAMPLE = 8                # profile table points per phase point
MIN_VALID_FRACTION = 0.8      # of the moving mean's window, for a bin's drift removal
MIN_REVOLUTION_FRACTION = 0.5  # of its phase points used, for a revolution's scatter
SLOPE_MIN_SNR = 9.0           # |P_k|^2 / var_k of a harmonic used in the phase slope (3 sigma)
# Harmonics of wavelengths above this are not used to find C: the filter's random-walk drift
# there varies slowly from revolution to revolution, so its phases drift like a slip would.
SEARCH_LONGEST_M = 1.0
SLOPE_SIGNIFICANCE = 3.0      # a slope applied when this many standard errors off zero
GAUSS_NEWTON_STEPS = 6
MAX_TRACKED_FLATS = 6         # flats kept per wheel (memory bounded whatever the data)
MAX_HOLD_FACTOR = 3.0         # the warm-up ends at this many warmup_m held, learnable or not


@dataclass(frozen=True)
class WheelParams:
    """Parameters of the per-wheel separation (module docstring; the report gives the why).

    ``warmup_m``: 120 m is ~41 revolutions of a 2.9 m wheel: enough for the circumference's
    phase slope to reach 1e-5 on a polygon or on ISO-level tread roughness, and for the
    profile's noise to be 1/41 of the rail's per revolution (-16 dB). ``window_revolutions``
    64 (185 m): the rail's part left in the profile is 1/64 of its power at the harmonics
    (0.07 dB on a band), and it follows a slip of a revolution within ~32 revolutions.
    ``shortest_m``: the harmonics used in the circumference search (None: 3 bins).
    ``refit_every``: revolutions between refits of the profile (4: a quarter of the cost of
    refitting every revolution, 0.7 of the offline pass's time on 8 wheels before).
    ``flat_every``: revolutions between looks for flats (:mod:`.wheel_flats`; 32, 92 m: a
    look costs about three refits); ``flat_shortest_m`` the shortest wavelength the flat search
    uses (None: 4 bins, the estimate's short end at 20 m/s and 1 kHz; give the estimate's).
    """

    warmup_m: float = 120.0
    window_revolutions: int = 64
    search_fraction: float = 0.03
    n_phase: Optional[int] = None
    shortest_m: Optional[float] = None
    outlier_sigma: float = 5.0
    outlier_dilate_m: float = 0.03
    min_revolutions: int = 8
    refine_every: int = 8
    refit_every: int = 4
    detection_z: float = 8.0
    flat_every: int = 32
    flat_shortest_m: Optional[float] = None
    flats: FlatParams = FlatParams()


@dataclass
class WheelEstimate:
    """One wheel's periodic part as learned so far.

    ``circumference_m`` and its standard error (NaN if not detected: the nominal is used);
    ``profile_m`` (n_phase,) the shrunk profile over one revolution, point ``m`` at chainage
    ``phase_origin_m + m C / n_phase`` (+ any whole number of revolutions);
    ``revolutions`` used (effective count); per harmonic ``k = 0..n_phase // 2`` the
    amplitude of its sinusoid ``2 |P_k|`` (unshrunk), the noise on it ``2 sqrt(var_k)``
    and the gain applied. ``flats`` the flats found so far (:mod:`.wheel_flats`),
    ``masked_bins`` the bins left out of the rail's fusion at their strikes.
    """

    circumference_m: float
    circumference_std_m: float
    profile_m: np.ndarray
    phase_origin_m: float
    revolutions: float
    harmonic_amplitude_m: np.ndarray
    harmonic_std_m: np.ndarray
    gain: np.ndarray
    detected: bool
    flats: List[Flat] = field(default_factory=list)
    masked_bins: int = 0


def _lanczos_weights(u: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Taps (first tap index per point) and normalised Lanczos weights (n, 2a) at ``u``."""
    base = np.floor(u).astype(np.int64) - (LANCZOS_A - 1)
    taps = base[:, None] + np.arange(2 * LANCZOS_A)
    x = u[:, None] - taps
    w = np.sinc(x) * np.sinc(x / LANCZOS_A)
    return taps, w / w.sum(axis=1, keepdims=True)


@njit(cache=True, nogil=True)
def _sinc(x):
    if x == 0.0:
        return 1.0
    y = np.pi * x
    return np.sin(y) / y


@njit(cache=True, nogil=True)
def _resample_revolution(seg, u, period_bins, min_valid):
    """Lanczos resampling at ``u`` (bins of ``seg``, increasing) of ``seg`` minus its drift.

    The same as ``sum(drift_removed(seg, period_bins)[taps] * w)`` with
    :func:`_lanczos_weights`' taps and weights, the drift computed only for the bins a tap
    reads and the kernel's sines from two per point (``sin(pi (f + n)) = (-1)^n sin(pi f)``,
    the angle sum for ``x / a``): a revolution learned cost 0.3 of the tracker in numpy.
    """
    n = len(seg)
    cs_y = np.zeros(n + 1)
    cs_v = np.zeros(n + 1)
    for i in range(n):
        ok = np.isfinite(seg[i])
        cs_y[i + 1] = cs_y[i] + (seg[i] if ok else 0.0)
        cs_v[i + 1] = cs_v[i] + (1.0 if ok else 0.0)
    first = int(np.floor(u[0])) - (LANCZOS_A - 1)
    last = int(np.floor(u[len(u) - 1])) + LANCZOS_A
    d = np.empty(last - first + 1)
    for i in range(first, last + 1):
        centre = i + 0.5
        lo = centre - 0.5 * period_bins
        hi = centre + 0.5 * period_bins
        d[i - first] = np.nan
        if lo >= 0 and hi <= n and np.isfinite(seg[i]):
            s_v = _interp_unit(hi, cs_v) - _interp_unit(lo, cs_v)
            if s_v >= min_valid * period_bins:
                d[i - first] = seg[i] - (_interp_unit(hi, cs_y) - _interp_unit(lo, cs_y)) / s_v
    taps = 2 * LANCZOS_A
    sin_b = np.empty(taps)
    cos_b = np.empty(taps)
    sign = np.empty(taps)
    for t in range(taps):
        b = np.pi * (LANCZOS_A - 1 - t) / LANCZOS_A
        sin_b[t], cos_b[t] = np.sin(b), np.cos(b)
        sign[t] = 1.0 if (LANCZOS_A - 1 - t) % 2 == 0 else -1.0
    out = np.empty(len(u))
    for m in range(len(u)):
        floor_u = np.floor(u[m])
        f = u[m] - floor_u
        base = int(floor_u) - (LANCZOS_A - 1)
        sin_f = np.sin(np.pi * f)
        a = np.pi * f / LANCZOS_A
        sin_a, cos_a = np.sin(a), np.cos(a)
        acc = 0.0
        wsum = 0.0
        for t in range(taps):
            x = f + (LANCZOS_A - 1 - t)          # u - tap
            if x == 0.0:
                w = 1.0
            else:
                w = (sign[t] * sin_f) * (sin_a * cos_b[t] + cos_a * sin_b[t]) \
                    / (np.pi * x * np.pi * x / LANCZOS_A)
            wsum += w
            acc += d[base + t - first] * w
        out[m] = acc / wsum
    return out


@njit(cache=True, nogil=True)
def _residuals(V, ordered):
    """``|V - med|`` per column (NaN where ``V`` is) and its finite values, in one pass.

    ``ordered`` (columns, rows): each column of ``V`` sorted, NaNs last; ``med`` the median
    of its finite values (0 where none), as :func:`_column_median`.
    """
    rows, cols = V.shape
    med = np.zeros(cols)
    for c in range(cols):
        cnt = rows
        while cnt > 0 and not np.isfinite(ordered[c, cnt - 1]):
            cnt -= 1
        if cnt > 0:
            med[c] = 0.5 * (ordered[c, (cnt - 1) // 2] + ordered[c, cnt // 2])
    resid = np.empty((rows, cols))
    pool = np.empty(rows * cols)
    k = 0
    for r in range(rows):
        for c in range(cols):
            v = V[r, c]
            if np.isfinite(v):
                e = abs(v - med[c])
                resid[r, c] = e
                pool[k] = e
                k += 1
            else:
                resid[r, c] = np.nan
    return resid, pool[:k]


@njit(cache=True, nogil=True)
def _robust_mean(V, resid, limit, dilate):
    """Return the values to learn from, each column's mean of them, each row's share used.

    Used: finite and not within ``dilate`` points (circularly) of a residual above ``limit``
    (``_Profile._used``; a NaN residual is not above).
    """
    rows, cols = V.shape
    use = np.isfinite(V)
    for r in range(rows):
        for c in range(cols):
            if resid[r, c] > limit:
                for s in range(-dilate, dilate + 1):
                    use[r, (c + s) % cols] = False
    total = np.zeros(cols)
    count = np.zeros(cols)
    frac = np.zeros(rows)
    for r in range(rows):
        n_used = 0
        for c in range(cols):
            if use[r, c]:
                total[c] += V[r, c]
                count[c] += 1.0
                n_used += 1
        frac[r] = n_used / cols
    mean = np.zeros(cols)
    for c in range(cols):
        if count[c] > 0:
            mean[c] = total[c] / count[c]
    return use, mean, frac


@njit(cache=True, nogil=True)
def _scatter(F, P, used):
    """``sum_j |F_jk - P_k|^2`` over the rows ``used``, per harmonic ``k``."""
    out = np.zeros(F.shape[1])
    for r in range(F.shape[0]):
        if used[r]:
            for k in range(F.shape[1]):
                e = F[r, k] - P[k]
                out[k] += e.real * e.real + e.imag * e.imag
    return out


@njit(cache=True, nogil=True)
def _profile_at(first, n, origin_m, bin_m, x_ref_m, circumference_m, table):
    """Return the profile table at bins ``first .. first + n - 1`` (``_Profile.at``, fused)."""
    out = np.empty(n)
    cells = len(table) - 1
    for i in range(n):
        x = origin_m + bin_m * (first + i)
        u = (((x - x_ref_m) / circumference_m) % 1.0) * cells
        out[i] = _interp_unit(u, table)
    return out


@njit(cache=True, nogil=True)
def _interp_unit(x, fp):
    """``np.interp(x, arange(len(fp)), fp)`` for ``0 <= x <= len(fp) - 1``."""
    j = int(np.floor(x))
    if j >= len(fp) - 1:
        return fp[len(fp) - 1]
    return (fp[j + 1] - fp[j]) * (x - j) + fp[j]


def drift_removed(y: np.ndarray, period_bins: float) -> np.ndarray:
    """``y`` minus its moving mean over ``period_bins`` (fractional), NaN where not known.

    Bins are cells of unit width; the mean is over the valid cells of the window (NaN not
    counted) and needs :data:`MIN_VALID_FRACTION` of it; within half a window of the ends,
    NaN.
    """
    valid = np.isfinite(y)
    cs_y = np.concatenate([[0.0], np.cumsum(np.where(valid, y, 0.0))])
    cs_v = np.concatenate([[0.0], np.cumsum(valid.astype(float))])
    edges = np.arange(len(cs_y), dtype=float)
    centre = np.arange(len(y)) + 0.5
    lo, hi = centre - 0.5 * period_bins, centre + 0.5 * period_bins
    inside = (lo >= 0) & (hi <= len(y))
    s_y = np.interp(hi, edges, cs_y) - np.interp(lo, edges, cs_y)
    s_v = np.interp(hi, edges, cs_v) - np.interp(lo, edges, cs_v)
    ok = inside & valid & (s_v >= MIN_VALID_FRACTION * period_bins)
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(ok, y - s_y / np.where(ok, s_v, 1.0), np.nan)


def phase_slope(F: np.ndarray, P: np.ndarray, var_rev: np.ndarray, t: np.ndarray,
                use: np.ndarray, k_min: int = 1) -> Tuple[float, float]:
    """Relative circumference error ``eps`` and its standard error from the phase slope.

    ``F`` (revolutions, harmonics) per-revolution harmonics, ``P`` their mean, ``var_rev``
    the per-revolution noise variance per harmonic, ``t`` revolution indices, ``use`` the
    revolutions to use (module docstring, step 6), harmonics from ``k_min``. (nan, nan)
    without a strong harmonic.
    """
    k = np.arange(len(P))
    n = max(int(use.sum()), 1)
    power = np.abs(P) ** 2
    with np.errstate(invalid='ignore', divide='ignore'):
        strong = (k >= max(k_min, 1)) & (power * n > SLOPE_MIN_SNR * var_rev) & (var_rev > 0)
    if not strong.any() or n < 3:
        return float('nan'), float('nan')
    Fs, Ps, ks = F[use][:, strong], P[strong], k[strong]
    y = np.imag(Fs * np.conj(Ps)) / power[strong]
    tc = t[use] - t[use].mean()
    a = -2 * np.pi * ks[None, :] * tc[:, None]
    w = (2 * power[strong] / var_rev[strong])[None, :]
    info = float(np.sum(w * a * a))
    if info <= 0:
        return float('nan'), float('nan')
    return float(np.sum(w * a * y) / info), float(1.0 / np.sqrt(info))


def _block_median(p: np.ndarray, block: int) -> np.ndarray:
    """Local median of ``p``: medians of blocks of ``block`` cells, interpolated between."""
    n_blocks = max(len(p) // block, 1)
    med = np.median(p[:n_blocks * block].reshape(n_blocks, -1), axis=1)
    centres = (np.arange(n_blocks) + 0.5) * (len(p) / n_blocks)
    return np.interp(np.arange(len(p)), centres, med)


def harmonic_search(d: np.ndarray, bin_m: float, nominal_m: float, fraction: float,
                    shortest_m: float) -> Tuple[float, float]:
    """Best circumference in ``nominal_m (1 +- fraction)`` by the whitened harmonic sum.

    Returns (C, z): ``z = (J - K) / sqrt(K)`` over ``K`` harmonics, the peak's significance
    (``J ~ K`` for no periodic part). ``Q``'s local median is scaled by ``ln 2`` (the median
    of an exponential), so its mean is 1 on noise.
    """
    z0 = np.where(np.isfinite(d), d, 0.0)
    n = len(z0)
    nfft = 1 << int(np.ceil(np.log2(4 * n)))
    power = np.abs(np.fft.rfft(z0, nfft)) ** 2
    background = _block_median(power, 64) / np.log(2.0)
    q = power / np.maximum(background, 1e-30 + 1e-12 * background.max())
    c_lo, c_hi = nominal_m * (1 - fraction), nominal_m * (1 + fraction)
    n_harm = max(int(c_lo / shortest_m), 1)
    k_min = min(max(int(np.ceil(c_hi / SEARCH_LONGEST_M)), 1), n_harm)
    length_m = n * bin_m
    step = c_lo / (4.0 * n_harm * length_m)             # a quarter of the top line's width
    grid = nominal_m * np.arange(1 - fraction, 1 + fraction + step, step)
    cells_per_hz = nfft * bin_m                          # rfft cell per cycle per metre
    k = np.arange(k_min, n_harm + 1)
    j = np.zeros(len(grid))
    cells = np.arange(len(q), dtype=float)
    for start in range(0, len(grid), 256):               # bounded memory per step
        c = grid[start:start + 256]
        pos = (k[None, :] / c[:, None]) * cells_per_hz
        j[start:start + 256] = np.interp(pos, cells, q).sum(axis=1)
    best = int(np.argmax(j))
    return float(grid[best]), float((j[best] - len(k)) / np.sqrt(len(k)))


def _column_median(V: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """Median of each column's finite values (0 where none): one sort, NaNs last."""
    ordered = np.sort(V, axis=0)
    cnt = finite.sum(axis=0)
    lo = np.clip((cnt - 1) // 2, 0, None)[None, :]
    hi = np.clip(cnt // 2, 0, len(V) - 1)[None, :]
    med = 0.5 * (np.take_along_axis(ordered, lo, 0) + np.take_along_axis(ordered, hi, 0))[0]
    return np.where(cnt > 0, med, 0.0)


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array, by one single-index partition.

    numpy partitions at one index with SIMD but falls back to a scalar selection for two (an
    even count's middle pair): 40 us against 220 on 18 000 values.
    """
    k = len(x) // 2
    part = np.partition(x, k)
    if len(x) % 2:
        return float(part[k])
    return float(0.5 * (part[:k].max() + part[k]))


class _Profile:
    """The kept revolutions (phase domain) and the shrunk profile learned from them."""

    def __init__(self, n_phase: int, window: int, outlier_sigma: float, dilate: int,
                 min_revolutions: int):
        self.n = n_phase
        self.window = window
        self.outlier_sigma, self.dilate = outlier_sigma, dilate
        self.min_revolutions = min_revolutions
        self.k_min = 1                  # harmonics below this are not subtracted (refit)
        self.revs = np.full((window, n_phase), np.nan)
        # Each kept revolution's harmonics with its NaNs as zeros: a refit corrects only the
        # revolutions with values not used (the FFT of all 64 was 0.15 of a refit).
        self.spec = np.zeros((window, n_phase // 2 + 1), complex)
        # Per revolution and phase point: 1 the wheel in flight, 0 not, NaN not known.
        self.flight = np.full((window, n_phase), np.nan)
        self.index = np.zeros(window, np.int64)        # revolution number in each slot
        self.filled = np.zeros(window, bool)
        self.count = 0
        self.table = np.zeros(n_phase * OVERSAMPLE + 1)
        n_h = n_phase // 2 + 1
        self.P = np.zeros(n_h, complex)
        self.var = np.full(n_h, np.inf)
        self.var_rev = np.full(n_h, np.inf)
        self.gain = np.zeros(n_h)
        self.F = np.zeros((0, n_h), complex)
        self.t = np.zeros(0)
        self.used = np.zeros(0, bool)
        self.n_eff = 0.0

    def push(self, j: int, v: np.ndarray, flight: Optional[np.ndarray] = None) -> None:
        """Keep revolution ``j``'s phase-domain values (NaN: not learnable) and flights."""
        slot = self.count % self.window
        self.revs[slot] = v
        self.flight[slot] = np.nan if flight is None else flight
        self.spec[slot] = np.fft.rfft(np.where(np.isfinite(v), v, 0.0))
        self.index[slot] = j
        self.filled[slot] = True
        self.count += 1

    def rotate(self, eps: float, j_next: int) -> None:
        """Re-express the kept revolutions for ``C (1 + eps)`` with revolution ``j_next`` 0."""
        kept = self.filled
        if not kept.any():
            return
        ref = np.where(np.isfinite(self.revs[kept]), self.revs[kept],
                       np.fft.irfft(self.P, self.n)[None, :] * self.n)
        k = np.arange(self.n // 2 + 1)
        shift = eps * (j_next - self.index[kept])
        spec = np.fft.rfft(ref, axis=1) * np.exp(-2j * np.pi * k[None, :] * shift[:, None])
        rotated = np.where(np.isfinite(self.revs[kept]), np.fft.irfft(spec, self.n, axis=1),
                           np.nan)
        self.revs[kept] = rotated
        self.spec[kept] = np.fft.rfft(np.where(np.isfinite(rotated), rotated, 0.0), axis=1)
        rows = np.flatnonzero(kept)
        for r, s in zip(rows, np.round(shift * self.n).astype(int)):
            self.flight[r] = np.roll(self.flight[r], s)     # the same delay, whole points
        self.index[kept] -= j_next

    def _used(self, V: np.ndarray) -> np.ndarray:
        """Which values to learn from: finite, not a one-off outlier (module step 3)."""
        return self._robust(V)[0]

    def _robust(self, V: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (used, column means of the used, row shares used) of ``V`` (:meth:`_used`)."""
        # The columns sorted as rows of the transpose: numpy sorts contiguous rows with SIMD
        # (a window of 64 by 290: 30 us, against 170 along the strided axis 0).
        resid, pool = _residuals(V, np.sort(np.ascontiguousarray(V.T), axis=1))
        limit = self.outlier_sigma * 1.4826 * _median(pool) if len(pool) else np.inf
        return _robust_mean(V, resid, limit, self.dilate)

    def refit(self) -> None:
        """Robust mean revolution, its harmonics' scatter, the Wiener gains, the table."""
        kept = self.filled
        full = bool(kept.all())
        V = self.revs if full else self.revs[kept]
        use, mean, frac = self._robust(V)
        # The revolutions' harmonics with the values not used replaced by the mean: the kept
        # spectra (NaNs as zeros) plus the spectra of the replacements (by linearity).
        scale = 1.0 / self.n           # a real factor: numpy divides complex by complex
        F = (self.spec if full else self.spec[kept]) * scale
        partial = np.flatnonzero(~use.all(axis=1))
        if len(partial):
            V0 = np.where(np.isfinite(V[partial]), V[partial], 0.0)
            fill = np.where(use[partial], 0.0, mean[None, :] - V0)
            F[partial] += np.fft.rfft(fill, axis=1) * scale
        self.F = F
        self.P = np.fft.rfft(mean) * scale
        self.used = frac >= MIN_REVOLUTION_FRACTION
        self.t = self.index[kept].astype(float)
        n_used = int(self.used.sum())
        self.n_eff = float(frac[self.used].sum())
        if n_used >= 2:
            scatter = _scatter(self.F, self.P, self.used)
            self.var_rev = scatter / (n_used - 1) * (n_used / self.n_eff)
            self.var = self.var_rev / self.n_eff
        else:
            self.var_rev = np.full(len(self.P), np.inf)
            self.var = self.var_rev.copy()
        with np.errstate(invalid='ignore', divide='ignore'):
            gain = np.clip(1.0 - self.var / np.abs(self.P) ** 2, 0.0, 1.0)
        gain = np.where(np.isfinite(gain), gain, 0.0)
        # Not subtracted: the mean, and the orders longer than SEARCH_LONGEST_M, where the
        # filter's drift passes for periodic (~20 um at order 1 on a round wheel) and taking
        # it out added error (default, round wheels: bins within 1 std 67 -> 59 %).
        gain[:self.k_min] = 0.0
        if self.n % 2 == 0:
            gain[-1] = 0.0
        if n_used < self.min_revolutions:
            gain[:] = 0.0
        self.gain = gain
        fine = self.n * OVERSAMPLE
        table = np.empty(fine + 1)
        table[:fine] = np.fft.irfft(gain * self.P, fine)      # zero-padded to fine // 2 + 1
        table[:fine] *= fine
        table[fine] = table[0]
        self.table = table

    def at(self, phase: np.ndarray) -> np.ndarray:
        """Return the shrunk profile at phases (revolutions, any real) by table interpolation."""
        u = (phase % 1.0) * (self.n * OVERSAMPLE)
        return np.interp(u, np.arange(len(self.table), dtype=float), self.table)

    def profile_m(self) -> np.ndarray:
        """Return the shrunk profile on the phase grid."""
        return np.fft.irfft(self.gain * self.P, self.n) * self.n

    def flight_fraction(self) -> Tuple[np.ndarray, np.ndarray]:
        """(share of the kept revolutions in flight, how many known) per phase point."""
        rows = self.flight[self.filled]
        known = np.isfinite(rows)
        count = known.sum(axis=0)
        thrown = np.where(known, rows, 0.0).sum(axis=0)
        return thrown / np.maximum(count, 1), count


class WheelProfileTracker:
    """One wheel: learns its periodic profile and subtracts it from its bins (module doc).

    ``add(first_bin, values, flags)`` takes consecutive bins (``first_bin`` the index of the
    first, chainage ``origin_m + bin_m * index``) and returns ``(first_bin, values, flags)``
    of the bins released, the profile subtracted (none while the warm-up holds them);
    ``flush`` releases what is held; ``released_up_to`` is one past the last bin released.
    Bins skipped between calls go out NaN with :data:`.quality.NO_DATA`; bins before
    ``released_up_to`` given again are ignored.

    Flats (:mod:`.wheel_flats`) are looked for every ``flat_every`` revolutions (and at the
    warm-up's end). With ``mask_strikes`` (the rail has other wheels to give it there), a
    found flat's bins from ``STRIKE_BEFORE_M`` before to ``MASK_AFTER_M`` after each of its
    strikes go out NaN, flagged :data:`.quality.WHEEL_FLIGHT` (what the fuser shows only if
    no other wheel gives the bin), from the bin the flat was found at on (the held bins
    too, if found at the warm-up's end); they are still learned from (the flat is periodic,
    the wheel's).
    """

    def __init__(self, nominal_circumference_m: float, bin_m: float, origin_m: float,
                 params: Optional[WheelParams] = None, mask_strikes: bool = False):
        self.params = params or WheelParams()
        self.mask_strikes = mask_strikes
        self.flats: List[Flat] = []
        self.flat_from: List[int] = []          # per flat, the first bin masked
        self.masked_bins = 0
        self.now_bin = 0                        # the bin the output has reached (a look's)
        self.nominal_m, self.bin_m, self.origin_m = nominal_circumference_m, bin_m, origin_m
        p = self.params
        self.n_phase = p.n_phase or 2 * int(np.ceil(0.5 * nominal_circumference_m / bin_m))
        self.shortest_m = p.shortest_m or 3.0 * bin_m
        self.flat_shortest_m = p.flat_shortest_m or 4.0 * bin_m
        self.phase_fractions = np.arange(self.n_phase) / self.n_phase
        self.profile = _Profile(self.n_phase, p.window_revolutions, p.outlier_sigma,
                                int(round(p.outlier_dilate_m / bin_m)), p.min_revolutions)
        self.C: Optional[float] = None          # None: warming up
        self.x_ref = 0.0                        # chainage of phase 0 of revolution 0
        self.c_std = float('nan')
        self.detected = False
        self.next_rev = 0                       # next revolution to learn from
        self.revs_learned = 0
        self.released_up_to: Optional[int] = None
        self.end: Optional[int] = None          # one past the last bin received
        self.buf = np.zeros(0)                  # learnable values (NaN: not), from buf_first
        self.fbuf = np.zeros(0)                 # in flight 1, not 0, not known NaN (same bins)
        self.buf_first = 0
        self.hold: List[Tuple[np.ndarray, np.ndarray]] = []
        self.learnable_held = 0

    # -- input ---------------------------------------------------------------------------

    def _contiguous(self, first: int, values: np.ndarray, flags: Optional[np.ndarray]):
        """Return the bins from ``self.end`` on: a skip filled NaN/NO_DATA, repeats dropped."""
        values = np.asarray(values, dtype=float)
        flags = np.zeros(len(values), np.uint8) if flags is None else \
            np.asarray(flags, dtype=np.uint8)
        if self.end is None:
            self.end = self.buf_first = first
            self.released_up_to = first
        if first < self.end:
            cut = min(self.end - first, len(values))
            first, values, flags = first + cut, values[cut:], flags[cut:]
        if len(values) and first > self.end:
            gap = first - self.end
            values = np.concatenate([np.full(gap, np.nan), values])
            flags = np.concatenate([np.full(gap, quality.NO_DATA, np.uint8), flags])
            first = self.end
        return first, values, flags

    def add(self, first_bin: int, values: np.ndarray,
            flags: Optional[np.ndarray] = None) -> Tuple[int, np.ndarray, np.ndarray]:
        """Take bins; return those released with the wheel's profile subtracted.

        A call without bins changes nothing (its ``first_bin`` need not be meaningful).
        """
        if not len(values):
            return self._joined([])
        first, values, flags = self._contiguous(int(first_bin), values, flags)
        out: List[Tuple[np.ndarray, np.ndarray]] = []
        start = first
        if len(values) and self.C is None:
            taken = self._hold(values, flags)
            if self.C is not None:
                out.append(self._release_held())
            values, flags = values[taken:], flags[taken:]
            start = first + taken
        if len(values):
            out.append(self._live(start, values, flags))
        return self._joined(out)

    def flush(self) -> Tuple[int, np.ndarray, np.ndarray]:
        """End of the data: release what is held (a short warm-up learns what it can)."""
        if self.C is None and self.hold:
            self._warm_up()
            return self._joined([self._release_held()])
        return self._joined([])

    def _joined(self, parts) -> Tuple[int, np.ndarray, np.ndarray]:
        first = self.released_up_to if self.released_up_to is not None else 0
        if not parts:
            return first, np.zeros(0), np.zeros(0, np.uint8)
        values = np.concatenate([p[0] for p in parts])
        flags = np.concatenate([p[1] for p in parts]).astype(np.uint8)
        self.released_up_to = first + len(values)
        return first, values, flags

    def _append(self, values: np.ndarray, flags: np.ndarray) -> None:
        # Learned from where the estimate holds; a bin flagged only for the model's live
        # calibration still holds as an estimate (and when that flag ends depends on when
        # the fit completes: learning from it keeps the output independent of chunking).
        learn = np.where((flags & ~np.uint8(quality.CALIBRATION)) == 0, values, np.nan)
        self.buf = np.concatenate([self.buf, learn])
        flight = (flags & quality.WHEEL_FLIGHT) != 0
        self.fbuf = np.concatenate([self.fbuf, np.where(
            flight, 1.0, np.where(np.isfinite(values), 0.0, np.nan))])
        self.end += len(values)

    # -- warm-up -------------------------------------------------------------------------

    def _hold(self, values: np.ndarray, flags: np.ndarray) -> int:
        """Hold bins until the warm-up has its length; return how many were taken."""
        p = self.params
        need = int(round(p.warmup_m / self.bin_m))
        cap = int(round(MAX_HOLD_FACTOR * p.warmup_m / self.bin_m))
        learnable = np.isfinite(values) & ((flags & ~np.uint8(quality.CALIBRATION)) == 0)
        counts = self.learnable_held + np.cumsum(learnable)
        held = self.end - self.buf_first
        done = np.flatnonzero((counts >= need) | (held + np.arange(1, len(values) + 1) >= cap))
        taken = int(done[0]) + 1 if len(done) else len(values)
        self.hold.append((values[:taken], flags[:taken]))
        self.learnable_held = int(counts[taken - 1])
        self._append(values[:taken], flags[:taken])
        if len(done):
            self._warm_up()
        return taken

    def _warm_up(self) -> None:
        """Find the circumference in the held bins, learn the profile from them."""
        p = self.params
        self.x_ref = self.origin_m + self.bin_m * self.buf_first
        d = drift_removed(self.buf, self.nominal_m / self.bin_m)
        c, z = harmonic_search(d, self.bin_m, self.nominal_m, p.search_fraction,
                               self.shortest_m)
        self.detected = z >= p.detection_z and np.isfinite(z)
        self.C = c if self.detected else self.nominal_m
        if self.detected:
            for _ in range(GAUSS_NEWTON_STEPS):
                self._learn_held()
                eps, std = self._slope()
                if not np.isfinite(eps):
                    break
                self.c_std = std * self.C
                if abs(eps) < SLOPE_SIGNIFICANCE * std:
                    break
                self.C *= 1.0 + eps
        self._learn_held()
        self._look_for_flats(self.buf_first)

    def _learn_held(self) -> None:
        """Learn from every revolution complete in the held bins (from scratch)."""
        self.profile = _Profile(self.n_phase, self.params.window_revolutions,
                                self.params.outlier_sigma, self.profile.dilate,
                                self.params.min_revolutions)
        self.profile.k_min = int(np.ceil(self.C / SEARCH_LONGEST_M))
        self.next_rev = 0
        self.revs_learned = 0
        while self._ready_at(self.next_rev) <= self.end:
            self._learn_one(refit=False)
        self.profile.refit()

    def _release_held(self) -> Tuple[np.ndarray, np.ndarray]:
        values = np.concatenate([h[0] for h in self.hold])
        flags = np.concatenate([h[1] for h in self.hold]).astype(np.uint8)
        start = self.released_up_to
        self.hold = []
        out = values - self._wheel_at(start, len(values))
        self._mask(start, out, flags)
        return out, flags

    # -- live ----------------------------------------------------------------------------

    def _live(self, start: int, values: np.ndarray, flags: np.ndarray):
        """Subtract, learning each revolution as soon as it completes (chunk invariant)."""
        self._append(values, flags)
        out = np.empty(len(values))
        cursor = start
        stop = start + len(values)
        while True:
            ready = self._ready_at(self.next_rev)
            if ready > stop:
                break
            a = max(ready, cursor)
            out[cursor - start:a - start] = values[cursor - start:a - start] - \
                self._wheel_at(cursor, a - cursor)
            self._mask(cursor, out[cursor - start:a - start], flags[cursor - start:a - start])
            cursor = a
            self.now_bin = cursor
            self._learn_one(refit=True)
        out[cursor - start:] = values[cursor - start:] - self._wheel_at(cursor, stop - cursor)
        self._mask(cursor, out[cursor - start:], flags[cursor - start:])
        self._trim()
        return out, flags

    def _wheel_at(self, first: int, n: int) -> np.ndarray:
        if n <= 0:
            return np.zeros(0)
        return _profile_at(first, n, self.origin_m, self.bin_m, self.x_ref, self.C,
                           self.profile.table)

    def _span(self, j: int) -> Tuple[np.ndarray, int, int]:
        """Revolution ``j``'s phase points (bin units) and the bins its learning reads."""
        u = (self.x_ref + (j + self.phase_fractions) * self.C - self.origin_m) / self.bin_m
        return (u,) + self._bounds(j)

    def _bounds(self, j: int) -> Tuple[int, int]:
        """Return the bins revolution ``j``'s learning reads (:meth:`_span`'s, no points).

        From its first and last point, computed as :meth:`_span` computes them (the same
        floats): per revolution this was called thrice, with the array each time.
        """
        reach = int(np.ceil(0.5 * self.C / self.bin_m)) + LANCZOS_A + 2
        u_first = (self.x_ref + (j + self.phase_fractions[0]) * self.C - self.origin_m) / \
            self.bin_m
        u_last = (self.x_ref + (j + self.phase_fractions[-1]) * self.C - self.origin_m) / \
            self.bin_m
        return int(np.floor(u_first)) - reach, int(np.ceil(u_last)) + reach

    def _ready_at(self, j: int) -> int:
        """Bin index one past the last bin revolution ``j``'s learning needs."""
        return self._bounds(j)[1]

    def _learn_one(self, refit: bool) -> None:
        """Resample revolution ``next_rev`` and keep it; refit; now and then refine C."""
        j = self.next_rev
        u, lo, hi = self._span(j)
        a, b = lo - self.buf_first, hi - self.buf_first
        seg = np.full(hi - lo, np.nan)
        fseg = np.full(hi - lo, np.nan)
        sa, sb = max(a, 0), min(b, len(self.buf))
        if sb > sa:
            seg[sa - a:sb - a] = self.buf[sa:sb]
            fseg[sa - a:sb - a] = self.fbuf[sa:sb]
        flight = fseg[np.clip(np.floor(u - lo).astype(np.int64), 0, hi - lo - 1)]
        self.profile.push(j, _resample_revolution(seg, u - lo, self.C / self.bin_m,
                                                  MIN_VALID_FRACTION), flight)
        self.next_rev += 1
        self.revs_learned += 1
        refine = self.detected and self.revs_learned % self.params.refine_every == 0
        # The profile changes little from one revolution to the next: refitting every few
        # (a window of 64) costs a quarter as much and leaves it at most that many stale.
        if refit and (refine or self.revs_learned % self.params.refit_every == 0):
            self.profile.refit()
            if refine:
                self._refine()
        if refit and self.revs_learned % self.params.flat_every == 0:
            self._look_for_flats(self.now_bin)

    def _look_for_flats(self, from_bin: int) -> None:
        """Find the flats in what is learned; a new one is masked from ``from_bin`` on.

        A flat found again (within ``SAME_FLAT_M``) keeps where its masking began and takes
        the new sizes and place (the circumference is refined as the tracker goes).
        """
        prof = self.profile
        if not self.detected or prof.n_eff < self.params.min_revolutions:
            return
        fraction, count = prof.flight_fraction()
        found = wheel_flats(self._estimate(), self.flat_shortest_m, self.params.flats,
                            fraction, count)
        for flat in found:
            # The same flat: found again near it, or its strike found before what was taken
            # for it (its flights' start); a flat found just after a known one is its flight.
            same = [k for k, f in enumerate(self.flats) if circular_distance_m(
                f.chainage_m, flat.chainage_m, self.C) < SAME_FLAT_M or
                0.0 < (f.chainage_m - flat.chainage_m) % self.C <= STRIKE_AFTER_M]
            flight = any(0.0 < (flat.chainage_m - f.chainage_m) % self.C <= STRIKE_AFTER_M
                         for f in self.flats)
            if same:
                k = same[0]
                self.flats[k] = replace(flat, masked_from_m=self.flats[k].masked_from_m)
            elif flight:
                continue
            elif len(self.flats) < MAX_TRACKED_FLATS:       # bounded, whatever the data
                masked_from = self.origin_m + self.bin_m * from_bin if self.mask_strikes \
                    else float('nan')
                self.flats.append(replace(flat, masked_from_m=masked_from))
                self.flat_from.append(from_bin)

    def _mask(self, first: int, out: np.ndarray, flags: np.ndarray) -> None:
        """Leave out (NaN, flagged) the bins at found flats' strikes (class docstring)."""
        if not self.mask_strikes or not self.flats or not len(out):
            return
        index = first + np.arange(len(out))
        x = self.origin_m + self.bin_m * index
        hit = np.zeros(len(out), bool)
        for flat, from_bin in zip(self.flats, self.flat_from):
            after = (x - flat.chainage_m + STRIKE_BEFORE_M) % self.C - STRIKE_BEFORE_M
            hit |= (after <= MASK_AFTER_M) & (index >= from_bin)
        if hit.any():
            self.masked_bins += int(np.count_nonzero(hit & np.isfinite(out)))
            out[hit] = np.nan
            flags[hit] |= quality.WHEEL_FLIGHT

    def _refine(self) -> None:
        """Correct C by the window's phase slope where it is significant (module step 6)."""
        prof = self.profile
        eps, std = self._slope()
        if not np.isfinite(eps):
            return
        self.c_std = std * self.C
        if abs(eps) < SLOPE_SIGNIFICANCE * std:
            return
        self.x_ref += self.next_rev * self.C
        self.C *= 1.0 + eps
        prof.rotate(eps, self.next_rev)
        self.next_rev = 0
        prof.refit()

    def _slope(self) -> Tuple[float, float]:
        prof = self.profile
        k_min = int(np.ceil(self.C / SEARCH_LONGEST_M))
        return phase_slope(prof.F, prof.P, prof.var_rev, prof.t, prof.used, k_min)

    def _trim(self) -> None:
        """Forget bins no revolution still to learn needs (bounded memory)."""
        keep_from = self._bounds(self.next_rev)[0]
        cut = keep_from - self.buf_first
        if cut > 4096:
            self.buf = self.buf[cut:]
            self.fbuf = self.fbuf[cut:]
            self.buf_first += cut

    # -- output --------------------------------------------------------------------------

    def estimate(self) -> WheelEstimate:
        """Return the wheel as learned so far (before the warm-up ends: the nominal, nothing)."""
        return replace(self._estimate(), flats=list(self.flats), masked_bins=self.masked_bins)

    def _estimate(self) -> WheelEstimate:
        prof = self.profile
        return WheelEstimate(
            circumference_m=float(self.C if self.C is not None else self.nominal_m),
            circumference_std_m=float(self.c_std),
            profile_m=prof.profile_m(), phase_origin_m=float(self.x_ref),
            revolutions=float(prof.n_eff),
            harmonic_amplitude_m=2.0 * np.abs(prof.P),
            harmonic_std_m=2.0 * np.sqrt(np.where(np.isfinite(prof.var), prof.var, np.nan)),
            gain=prof.gain.copy(), detected=bool(self.detected))
