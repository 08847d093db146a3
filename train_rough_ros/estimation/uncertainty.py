"""Standard deviation of the band-limited roughness, per bin, and of a section's band levels.

The fused, band-limited roughness of a bin, ``r_hat = r + e``, is wrong by ``e = e_n + e_m``:

(a) ``e_n``, what the filter sees: the measurement noise ``v ~ N(0, R)`` through the
    steady-state DKF (``z_k = F z_{k-1} + H y_k``, :class:`~.dkf.SteadyStateDKF`), as the
    input-error spectrum of Maes et al. (2016, MSSP 75), then through what the estimator does
    to each wheel's input: the drift high-pass, the Lanczos interpolation onto the chainage
    grid, the inverse-variance fusion of the rail's wheels and the spatial band-pass ``B``.
    With ``T(w) = [0 I] (I - F e^{-iw})^{-1} H`` (inputs from outputs) the input noise has the
    cross-spectral density ``Phi(w) = T(w) R T(w)^H`` per sample, and at the speed ``v``::

        var_n(v) = sum_jl a_j a_l  2/fs int_0^{fs/2} Re[Phi_jl(w) e^{i 2 pi f (o_l - o_j) / v}]
                   |H_hp(f)|^2 I(f / fs) |B(f / v)|^2 df,     w = 2 pi f / fs,

    ``a_j = w_j / sum w`` the fusion weights (``w_j = 1 / P_p,jj``, as :mod:`.binning`),
    ``o_j`` the wheels' offsets (two wheels see the same noise sample at chainages
    ``o_l - o_j`` apart), ``I`` the interpolation's power response, its images included
    (:func:`~.binning.interpolation_power`). For the linear
    filter at a constant speed it is within ~1 % of a Monte Carlo (``test/test_uncertainty.py``;
    3.9 % low where the grid is commensurate with the samples, e.g. exactly 20 m/s at 1 kHz on
    1 cm bins, whose interpolation images add coherently); tabulated over speed, so the
    per-bin value follows the local speed.

(b) ``e_m``, what it cannot see (nonlinear contact and flights, the reduced vs the full and the
    real vehicle and track, the discretisation, chainage error, the wheel envelope, the other
    rail through roll when only one side is instrumented): errors that scale with the
    roughness the wheels ride on and grow towards the short wavelengths (the wheelset-on-
    contact resonance). Modelled as a relative error per octave band of the estimate itself::

        var_m(x) = sum_b alpha_b^2 P_b(x),   P_b(x) = < (h_b * r_hat)^2 >_{W_b}(x),

    ``h_b`` an FIR band-pass of octave ``b`` (2 longest wavelengths long), ``<.>_W`` a box
    mean over ``W_b = max(1 m, lambda_long,b)``: the local power of the estimate in the band;
    ``alpha_b`` from a :class:`ModelErrorTable` per layout (:data:`MODEL_ERROR`), CALIBRATED on
    simulated truth (``scripts/bench_coverage.py --calibrate``: the band's share of the error
    beyond the noise floor, one level factor for the whole error variance, then that level
    scaled so that +-1.96 std covers 93.5-94.5 % of the training runs' valid bins, since the
    errors are heavier-tailed than a normal law) on training runs and verified on others
    (``docs/uncertainty_results.md``). Not covered: errors that do not scale with the
    roughness (a track whose support varies along the line: sleeper passing, a stiff zone).

``std = sqrt(var_n(v) + var_m)`` per bin: :class:`BinUncertainty` (streaming, chunk-invariant);
per 1/3-octave section level: :func:`section_level_error_db` (calibrated on the section
levels' own errors).
"""
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from .binning import interpolation_power
from .dsp import fft_convolve, firwin_bandpass

DEFAULT_SPEEDS_MPS = np.geomspace(0.5, 100.0, 97)     # the noise table: 2.8 % steps in speed


def _sos_response(sos: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Complex response of second-order sections at ``omega`` (rad per sample)."""
    z1 = np.exp(-1j * omega)
    out = np.ones_like(z1)
    for b0, b1, b2, a0, a1, a2 in np.atleast_2d(sos):
        out *= (b0 + b1 * z1 + b2 * z1 * z1) / (a0 + a1 * z1 + a2 * z1 * z1)
    return out


def input_noise_spectrum(F: np.ndarray, H: np.ndarray, n_state: int, r_mps2_sq,
                         omega: np.ndarray, inputs: Optional[Sequence[int]] = None) -> np.ndarray:
    """Cross-spectral density of the input estimate from white measurement noise.

    ``Phi(w) = T(w) R T(w)^H``, ``T(w) = S (I - F e^{-iw})^{-1} H``, ``S`` selecting the
    inputs ``p = z[n_state:]`` (``inputs``: which of them; default all); per sample, two-sided,
    so that ``var = 1/pi int_0^pi Re Phi dw``. Returns (len(omega), m, m) complex.
    Solved per frequency, not by eigenvalues: ``F`` has a double pole at ``z = 1``
    (:class:`~.dkf.SteadyStateDKF`) and may be defective; ``omega`` must avoid 0.
    """
    F, H = np.asarray(F, dtype=float), np.asarray(H, dtype=float)
    size = F.shape[0]
    rows = n_state + (np.arange(size - n_state) if inputs is None else np.asarray(inputs))
    r = np.broadcast_to(np.asarray(r_mps2_sq, dtype=float), (H.shape[1],))
    out = np.empty((len(omega), len(rows), len(rows)), dtype=complex)
    eye = np.eye(size)
    for start in range(0, len(omega), 256):        # bounded memory: 256 systems at a time
        w = omega[start:start + 256]
        system = eye[None] - F[None] * np.exp(-1j * w)[:, None, None]
        T = np.linalg.solve(system, np.broadcast_to(H, (len(w),) + H.shape))[:, rows, :]
        out[start:start + len(w)] = np.einsum('kio,o,kjo->kij', T, r, T.conj())
    return out


def noise_omega(n_freq: int) -> np.ndarray:
    """Return the frequency grid (rad per sample) of :class:`NoiseFloor`.

    Midpoints of a uniform grid on (0, pi): never w = 0, where F has its double pole.
    """
    return (np.arange(n_freq) + 0.5) * np.pi / n_freq


class NoiseFloor:
    """Variance of one rail's fused band-limited roughness from the measurement noise, (a).

    ``F, H, n_state``: the steady-state filter; ``r_mps2_sq``: its measurement noise (scalar or
    per output); ``inputs``: the rail's input indices (columns of ``p``); ``weights`` their
    fusion weights; ``offsets_m`` their wheels' offsets; ``taps`` the spatial band-pass on
    ``bin_m``; ``drift_sos``: the drift high-pass (None: none). :meth:`variance_m2` gives
    ``var_n(v)`` of the module docstring, interpolated in a table over ``speeds_mps``.
    ``cross_terms``: keep the noise shared by two wheels of the rail (the reduced model has no
    coupling between wheelsets, so there is none; the full model couples them via the bogie).
    ``phi``: :func:`input_noise_spectrum` of ``inputs`` on :func:`noise_omega` if already
    computed (the costly part: one solve per frequency, the same for every rail).
    """

    def __init__(self, F, H, n_state: int, r_mps2_sq, fs_hz: float, inputs: Sequence[int],
                 weights: Sequence[float], offsets_m: Sequence[float], taps: np.ndarray,
                 bin_m: float, drift_sos: Optional[np.ndarray] = None,
                 speeds_mps: np.ndarray = DEFAULT_SPEEDS_MPS, n_freq: int = 4096,
                 cross_terms: bool = True, phi: Optional[np.ndarray] = None):
        self.fs_hz, self.bin_m = float(fs_hz), float(bin_m)
        omega = noise_omega(n_freq)
        self.f_hz = omega * fs_hz / (2 * np.pi)
        if phi is None:        # else given: the inputs' block of one computed for all wheels
            phi = input_noise_spectrum(F, H, n_state, r_mps2_sq, omega, inputs)
        a = np.asarray(weights, dtype=float)
        a = a / a.sum()
        # One-sided density (2 / fs per sample) times df, the interpolation's response and
        # the drift high-pass: what multiplies |B(f / v)|^2 in the integral.
        shaping = interpolation_power(self.f_hz / fs_hz) * (2.0 / fs_hz) * (fs_hz / (2 * n_freq))
        if drift_sos is not None:
            shaping = shaping * np.abs(_sos_response(drift_sos, omega)) ** 2
        self.diagonal = shaping * np.real(np.einsum('i,kii->k', a ** 2, phi))
        offsets = np.asarray(offsets_m, dtype=float)
        coupled = cross_terms and len(a) > 1 and np.any(
            np.abs(phi - phi * np.eye(len(a))[None]) > 1e-9 * np.abs(phi).max())
        self.speeds_mps = np.asarray(speeds_mps, dtype=float)
        self.taps = np.asarray(taps, dtype=float)
        spectrum = _taps_spectrum(self.taps)            # once: the same for every speed
        variance = np.empty(len(self.speeds_mps))
        for i, v in enumerate(self.speeds_mps):
            gain = _power_at(spectrum, self.f_hz / v * bin_m)
            if coupled:
                shift = np.exp(2j * np.pi * self.f_hz[:, None, None]
                               * (offsets[None, None, :] - offsets[None, :, None]) / v)
                fused = shaping * np.real(np.einsum('i,kij,j->k', a, phi * shift, a))
            else:
                fused = self.diagonal
            variance[i] = float(np.sum(fused * gain))
        self.table_m2 = variance

    def variance_m2(self, speed_mps) -> np.ndarray:
        """``var_n`` (m^2) at ``speed_mps`` (any shape); interpolated in log speed."""
        v = np.asarray(speed_mps, dtype=float)
        log_v = np.log(np.clip(v, self.speeds_mps[0], self.speeds_mps[-1]))
        return np.exp(np.interp(log_v, np.log(self.speeds_mps), np.log(self.table_m2)))

    def variance_with_taps_m2(self, taps: np.ndarray, speed_mps: float) -> float:
        """``var_n`` through other spatial ``taps`` (one band's) at one speed, no cross terms."""
        spectrum = _taps_spectrum(np.asarray(taps, dtype=float))
        return float(np.sum(self.diagonal * _power_at(spectrum, self.f_hz / speed_mps
                                                      * self.bin_m)))


_SPECTRUM_SIZE = 1 << 18         # the taps' zero-padded FFT: |B|^2 on a fine grid


def _taps_spectrum(taps: np.ndarray) -> np.ndarray:
    """``|B|^2`` of the taps on ``_SPECTRUM_SIZE`` points per cycle (half of them kept)."""
    return np.abs(np.fft.rfft(taps, _SPECTRUM_SIZE)) ** 2


def _power_at(spectrum: np.ndarray, cycles_per_bin: np.ndarray) -> np.ndarray:
    """``|B|^2`` at ``cycles_per_bin``, interpolated in :func:`_taps_spectrum`'s grid."""
    nu = np.mod(cycles_per_bin, 1.0)
    nu = np.minimum(nu, 1.0 - nu)                        # |B| is even and 1-periodic
    return np.interp(nu * _SPECTRUM_SIZE, np.arange(len(spectrum)), spectrum)


# ---------------------------------------------------------------------------- (b) model error
def octave_bands_m(shortest_m: float, longest_m: float) -> np.ndarray:
    """Edges (long to short) of the octave bands that split ``[shortest_m, longest_m]``.

    Octaves down from ``longest_m``; a last piece narrower than half an octave joins the band
    before it.
    """
    edges = [float(longest_m)]
    while edges[-1] / 2.0 > shortest_m * 2 ** 0.5:
        edges.append(edges[-1] / 2.0)
    edges.append(float(shortest_m))
    return np.array(edges)


def band_filters(bin_m: float, edges_m: np.ndarray):
    """Linear-phase FIR band-passes per band (Kaiser), two longest wavelengths long."""
    out = []
    for long_m, short_m in zip(edges_m[:-1], edges_m[1:]):
        n = int(round(2.0 * long_m / bin_m)) | 1
        out.append(firwin_bandpass(n, 1.0 / long_m, 1.0 / short_m, 1.0 / bin_m, beta=6.0))
    return out


def _centred_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Box mean over ``n`` (odd) values centred on each element, zeros beyond the ends."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = n // 2
    idx = np.arange(len(x))
    hi = np.minimum(idx + half + 1, len(x))
    lo = np.maximum(idx - half, 0)
    return (c[hi] - c[lo]) / n


@dataclass(frozen=True)
class ModelErrorTable:
    """Relative model error ``alpha`` per band, interpolated in log (flat beyond the ends).

    ``axis = 'frequency'``: ``points`` are temporal frequencies (Hz) and a band of centre
    wavelength ``lambda_b`` at speed ``v`` takes ``alpha(v / lambda_b)`` (a vehicle model's
    mismatch is a matter of frequency: the resonance); ``'wavenumber'``: ``points`` are
    cycles per metre and the band takes ``alpha(1 / lambda_b)`` whatever the speed.
    """

    points: Tuple[float, ...]
    alpha: Tuple[float, ...]
    axis: str = 'frequency'

    def at(self, speed_mps, centre_m: float) -> np.ndarray:
        """``alpha`` of the band centred on ``centre_m`` at ``speed_mps``."""
        x = np.asarray(speed_mps, dtype=float) / centre_m if self.axis == 'frequency' else \
            np.full(np.shape(speed_mps), 1.0 / centre_m)
        return np.interp(np.log(np.clip(x, 1e-3, None)), np.log(self.points), self.alpha)


# Fitted by ``scripts/bench_coverage.py --calibrate`` on its TRAINING runs (rigid8, fast8:
# 8 sensors, rigid 20 m/s and ballasted 30 m/s; ballast4, rigid4: 4 sensors, ballasted
# 19.8-24.2 m/s and rigid 20 m/s; fresh simulations with their sensor description), over the
# bins the output calls valid, the level set for a mean 95 % coverage of 94.5 % (two rails)
# and 93.5 % (one side): the errors are heavier-tailed than a normal law; verified on the others
# (docs/uncertainty_results.md). 'both_rails': the other rail is
# instrumented too; 'one_side': it is not (its roughness reaches this rail's estimate through
# the wheelset's roll, unseen by the filter). Against wavenumber: it verified better than
# against frequency at 14-30 m/s.
MODEL_ERROR = {
    'both_rails': ModelErrorTable((0.47, 0.94, 1.89, 3.77, 7.54, 13.06),
                                  (0.2054, 0.1468, 0.1564, 0.341, 0.5402, 0.4886), 'wavenumber'),
    'one_side': ModelErrorTable((0.47, 0.94, 1.89, 3.77, 7.54, 8.41, 13.06),
                                (0.2951, 0.2758, 0.2733, 0.2861, 0.5626, 0.5826, 0.6544),
                                'wavenumber'),
}


class BinUncertainty:
    """Standard deviation per bin of one rail's band-limited roughness: ``sqrt(var_n + var_m)``.

    ``var_n(v)``: :class:`NoiseFloor` at the bin's speed. ``var_m = sum_b alpha(v / lambda_b)^2
    P_b``, over octave bands ``b`` of the identifiable band (:func:`octave_bands_m`):
    ``P_b`` is the local power of the estimate itself in band ``b`` (its FIR band-pass,
    :func:`band_filters`, squared and averaged over ``max(window_m, lambda_long_b)``), so the
    model error follows the roughness the wheels ride on and its spectrum; ``alpha`` is the
    relative error of the layout's :class:`ModelErrorTable` at the band's centre frequency
    ``v / lambda_b`` (``lambda_b`` the geometric centre). NaN bins give NaN.

    Streaming: :meth:`push` takes the finished bins (roughness, speed) in any chunking and
    returns the std of the bins ``delay_bins`` behind the last one pushed; :meth:`flush` the
    rest (zeros beyond the end, as :func:`~.binning.apply_bandpass`). The outputs do not depend
    on the chunking. A band whose centred window reaches further ahead than ``lookahead_m``
    uses its power from ``lag`` bins earlier (causal for it): ``lookahead_m = None`` centres
    every band (delay = the longest band's reach, ~4.5 m on a 3 m band).
    :meth:`std_m` does push + flush on a fresh copy: the offline form, the same numbers.
    """

    def __init__(self, bin_m: float, shortest_m: float, longest_m: float, noise: NoiseFloor,
                 table: ModelErrorTable, layout: str = '', window_m: float = 1.0,
                 lookahead_m: Optional[float] = 1.0):
        self.bin_m, self.noise, self.table, self.layout = float(bin_m), noise, table, layout
        self.edges_m = octave_bands_m(shortest_m, longest_m)
        self.centres_m = np.sqrt(self.edges_m[:-1] * self.edges_m[1:])
        self.filters = band_filters(bin_m, self.edges_m)
        self.windows = [int(round(max(window_m, long_m) / bin_m)) | 1
                        for long_m in self.edges_m[:-1]]
        self.reach = [len(h) // 2 + w // 2 for h, w in zip(self.filters, self.windows)]
        ahead = max(self.reach) if lookahead_m is None else int(round(lookahead_m / bin_m))
        self.delay_bins = min(ahead, max(self.reach))
        self.lags = [max(0, r - self.delay_bins) for r in self.reach]
        self.span = max(r + lag for r, lag in zip(self.reach, self.lags)) + self.delay_bins
        self._reset()

    def _reset(self) -> None:
        self._r = np.full(self.span, np.nan)      # the last `span` bins (NaN before the start)
        self._v = np.full(self.span, np.nan)
        self._pushed = 0
        self._emitted = 0

    def noise_variance_m2(self, speed_mps) -> np.ndarray:
        """Component (a) alone at ``speed_mps``."""
        return self.noise.variance_m2(speed_mps)

    def band_powers_m2(self, roughness_m: np.ndarray) -> np.ndarray:
        """``P_b`` (bands, n) of a whole profile, centred (NaN as 0): for calibration."""
        r = np.where(np.isfinite(roughness_m), roughness_m, 0.0)
        return np.array([_centred_mean(fft_convolve(r, h, mode='same') ** 2, w)
                         for h, w in zip(self.filters, self.windows)])

    def push(self, roughness_m: np.ndarray, speed_mps) -> np.ndarray:
        """Take finished bins; return the std (m) of those now ``delay_bins`` behind."""
        r = np.asarray(roughness_m, dtype=float)
        v = np.broadcast_to(np.asarray(speed_mps, dtype=float), r.shape)
        m = len(r)
        if m == 0:
            return np.zeros(0)
        buf_r = np.concatenate([self._r, r])
        buf_v = np.concatenate([self._v, v])
        k = self._pushed                        # position of r[0]; buf starts at k - span
        # Outputs for positions k - delay .. k + m - delay - 1 (index j0 .. in the buffer).
        j0 = self.span - self.delay_bins
        filled = np.where(np.isfinite(buf_r), buf_r, 0.0)
        var_m = np.zeros(m)
        for h, w, lag, centre in zip(self.filters, self.windows, self.lags, self.centres_m):
            power = _centred_mean(fft_convolve(filled, h, mode='same') ** 2, w)
            at = power[j0 - lag:j0 - lag + m]
            speed = buf_v[j0:j0 + m]
            var_m += self.table.at(speed, centre) ** 2 * at
        speed = buf_v[j0:j0 + m]
        with np.errstate(invalid='ignore'):
            std = np.sqrt(self.noise.variance_m2(np.where(np.isfinite(speed), speed, 1.0))
                          + var_m)
        std[~np.isfinite(buf_r[j0:j0 + m]) | ~np.isfinite(speed)] = np.nan
        self._r, self._v = buf_r[-self.span:], buf_v[-self.span:]
        self._pushed += m
        first = k - self.delay_bins                 # position of std[0]
        keep = min(m, max(0, self._emitted - first))   # positions < 0, or already out
        self._emitted = max(self._emitted, first + m)
        return std[keep:]

    def flush(self) -> np.ndarray:
        """End of the bins: the std of those still held (the profile ends with zeros)."""
        n_left = self._pushed - self._emitted
        if self.delay_bins == 0 or n_left <= 0:
            return np.zeros(0)
        last_v = self._v[-1]
        total = self._pushed
        out = self.push(np.full(self.delay_bins, np.nan), np.full(self.delay_bins, last_v))
        self._pushed = total
        return out[:n_left]

    def std_m(self, roughness_m: np.ndarray, speed_mps) -> np.ndarray:
        """Return the std of a whole profile at once (push + flush on a fresh state)."""
        saved = (self._r, self._v, self._pushed, self._emitted)
        self._reset()
        try:
            return np.concatenate([self.push(roughness_m, speed_mps), self.flush()])
        finally:
            self._r, self._v, self._pushed, self._emitted = saved

    def noise_share(self, speed_mps: float, band_variance_m2) -> np.ndarray:
        """Return the noise floor's share ``var_n,b / P_b`` of 1/3-octave bands (variance ``P_b``).

        ``var_n`` spread over the identifiable band in proportion to the bandwidth in log
        wavelength (a flat noise level per octave: an approximation).
        """
        octaves = np.log2(self.edges_m[0] / self.edges_m[-1])
        noise = float(self.noise.variance_m2(speed_mps)) / (3.0 * octaves)
        return noise / np.maximum(np.asarray(band_variance_m2, dtype=float), 1e-30)

    def fit_samples(self, estimate_m: np.ndarray, error_m: np.ndarray, valid: np.ndarray,
                    speed_mps: np.ndarray) -> dict:
        """Calibration data of one rail (see :func:`fit_table`), over its ``valid`` bins.

        ``f_hz``: the bands' centre frequencies at the median speed; ``ratio2``:
        ``(mean e_b^2 - var_n,b) / mean P_b`` per band, ``e_b`` the error (estimate -
        band-limited truth) through band ``b``'s filter and ``var_n,b`` the noise floor through
        it; ``model2``: ``sum_b ratio2_b P_b`` per bin; ``excess2``: ``e^2 - var_n`` per bin.
        """
        power = self.band_powers_m2(estimate_m)
        e = np.where(np.isfinite(error_m), error_m, 0.0)
        v = float(np.median(speed_mps[valid]))
        ratio2 = []
        for b, h in enumerate(self.filters):
            e_b = fft_convolve(e, h, mode='same')
            noise = self.noise.variance_with_taps_m2(np.convolve(self.noise.taps, h), v)
            ratio2.append(max(0.0, (np.mean(e_b[valid] ** 2) - noise) / np.mean(power[b][valid])))
        return {'f_hz': v / self.centres_m, 'per_m': 1.0 / self.centres_m,
                'ratio2': np.array(ratio2),
                'power': power[:, valid],
                'excess2': error_m[valid] ** 2 - self.noise.variance_m2(speed_mps[valid])}


def fit_table(samples, axis: str = 'frequency') -> ModelErrorTable:
    """One :class:`ModelErrorTable` from :meth:`BinUncertainty.fit_samples` of several rails.

    Two steps. The shape: ``alpha_b^2`` = the mean over the rails of ``ratio2_b``, the model
    error's share of each band. The level: one factor ``c^2 = sum (e^2 - var_n) /
    sum sum_b alpha_b^2 P_b`` (each rail's bins divided by its mean squared error, so every
    training rail counts alike whatever its roughness level), because the octave filters'
    cross-overs (-6 dB each) miss part of the error and of the power alike, and the std must
    carry the whole error variance. ``alpha = c alpha_b``; the centre frequencies are
    averaged in log.
    """
    key = 'f_hz' if axis == 'frequency' else 'per_m'
    # The rails' bands differ with the band's short end (the top speed): the shape on the
    # union of their band points (within 10 % one point), each averaged over the rails that
    # reach it, interpolated in log.
    points = np.sort(np.concatenate([s[key] for s in samples]))
    grid = [points[0]]
    for x in points[1:]:
        if x > grid[-1] * 1.1:
            grid.append(x)
    grid = np.array(grid)
    shape2 = np.array([np.mean([np.interp(np.log(g), np.log(s[key]), s['ratio2'])
                                for s in samples
                                if s[key].min() / 1.1 <= g <= s[key].max() * 1.1])
                       for g in grid])
    excess = model = 0.0
    for s in samples:
        rail_shape2 = np.interp(np.log(s[key]), np.log(grid), shape2)
        excess += np.sum(s['excess2']) / np.mean(s['excess2'])
        model += np.sum(rail_shape2 @ s['power']) / np.mean(s['excess2'])
    alpha = np.sqrt(shape2 * excess / model)
    f = grid
    return ModelErrorTable(tuple(float(round(x, 2)) for x in f),
                           tuple(float(round(x, 4)) for x in alpha), axis)


def rail_uncertainties(estimator, model=None, window_m: float = 1.0,
                       lookahead_m: Optional[float] = 1.0, shortest_m: Optional[float] = None,
                       taps: Optional[np.ndarray] = None) -> dict:
    """One :class:`BinUncertainty` per rail of a ``RoughnessEstimator`` (duck-typed).

    Reads what the estimator already has: its steady-state filter's ``F, H`` (a steady-state
    one is built for a time-varying filter), measurement noise, inputs, fusion weights,
    wheel offsets, band-pass taps and drift high-pass. ``model``: the layout's tables
    (default :data:`MODEL_ERROR`); ``shortest_m`` and ``taps``: another band than the
    estimator's (the offline refinement's).
    """
    from .dkf import SteadyStateDKF
    model = MODEL_ERROR if model is None else model
    steady = estimator.filter if isinstance(estimator.filter, SteadyStateDKF) else \
        SteadyStateDKF(estimator.ss, estimator.covariances)
    layout = 'both_rails' if len(estimator.rails) > 1 else 'one_side'
    longest = estimator.params.longest_wavelength_m
    # The noise spectrum of every input at once; each rail takes its block.
    phi = input_noise_spectrum(steady.F, steady.H, steady.n, estimator.covariances.r,
                               noise_omega(4096))
    out = {}
    for rail, wheels in estimator.rails.items():
        columns = [estimator.inputs.index(w) for w in wheels]
        noise = NoiseFloor(steady.F, steady.H, steady.n, estimator.covariances.r,
                           estimator.fs_hz, columns, [estimator.weights[w] for w in wheels],
                           [estimator.offsets[w] for w in wheels],
                           estimator.taps if taps is None else taps,
                           estimator.params.bin_m, estimator._drift_sos,
                           phi=phi[:, columns][:, :, columns])
        out[rail] = BinUncertainty(estimator.params.bin_m, shortest_m or estimator.shortest_m,
                                   longest, noise, model[layout], layout, window_m, lookahead_m)
    return out


# A section's band level against the same section's truth (valid bins, defect zones
# bridged): the rms of the error per 1/3-octave band over the 100 m sections of the TRAINING
# runs (rigid8, fast8, ballast4, rigid4 of scripts/bench_coverage.py), dB; on the
# verification runs (ballast8, varspeed8, study4fast) the errors are within twice these in
# every band (docs/uncertainty_results.md). Per-bin errors at short wavelengths are mostly
# errors of position and phase, which leave a band's level nearly as it is: the per-bin
# model error (MODEL_ERROR) would overstate the level's uncertainty several times.
SECTION_LEVEL_ERROR_DB = ((1.0, 0.79, 0.63, 0.5, 0.4, 0.315, 0.25, 0.2, 0.16, 0.125, 0.1, 0.08),
                          (0.29, 0.29, 0.42, 0.41, 0.54, 0.74, 0.80, 0.64, 0.64, 0.92, 1.15,
                           1.20))
SECTION_REFERENCE_M = 100.0      # the sections the table was measured on


def section_level_error_db(centre_m, valid_m: float, noise_share=None) -> np.ndarray:
    """Return the std (dB) of a section's band levels against the section's own roughness.

    The calibrated model part (:data:`SECTION_LEVEL_ERROR_DB`, interpolated in log
    wavelength, flat beyond its ends), grown as ``sqrt(100 m / valid_m)`` for a section of
    which only ``valid_m`` held (its error averages over fewer bins), and the noise floor's
    share of the band (``noise_share = var_n,b / P_b``, :meth:`BinUncertainty.noise_share`):
    ``10 lg(1 + share)``, in quadrature.
    """
    centre = np.atleast_1d(np.asarray(centre_m, dtype=float))
    lam, u = (np.array(a, dtype=float) for a in SECTION_LEVEL_ERROR_DB)
    model = np.interp(-np.log(centre), -np.log(lam), u) * \
        np.sqrt(SECTION_REFERENCE_M / max(valid_m, 1.0))
    noise = 0.0 if noise_share is None else 10.0 * np.log10(1.0 + np.asarray(noise_share))
    return np.hypot(model, noise)
