"""Sleeper passing: the track's periodic support, found in a rail's bins and taken out of them.

On ballasted track the support stiffness under a rolling wheel rises and falls with the
sleeper spacing ``d_s``; the wheel rides up and down at ``v / d_s`` even on a smooth rail and
the filter reports that motion as roughness. In a rail's fused bins (chainage ``x``, grid
``bin_m``) the response is phase-locked to the track: exactly periodic in ``x`` at ``d_s``,
with harmonics, its amplitude changing slowly along the line, while the rail's own roughness is
broadband.

1. **Spacing** (:func:`detect_spacing`). The harmonic comb statistic of a stretch of bins,

       S(d) = sum_{n=1}^{N(d)} P(n / d) / B(n / d),                                   (1)

   ``P`` the Hann-windowed periodogram of the stretch (bins beyond :func:`outlier_level_m`
   clipped), ``B`` its background (a running median over +-10 % in wavenumber, which a line
   does not move), ``N(d)`` the harmonics below ``0.8 / shortest_m`` (clear of the
   band-pass's roll-off), is searched over ``d`` in ``[0.45, 0.85]`` m on a grid of a
   quarter of the top harmonic's resolution cell, then refined on the exact transform. A
   line exists if ``S`` at the best ``d`` is at least :data:`CONTRAST_MIN` = 10 times its
   median over the grid: on broadband roughness ``S`` is a sum of ``N`` exponential
   variables and the contrast stays within 2.3-3.5 (measured on synthetic roughness and on
   the filter's output on rigid track and on ballasted track without sleeper modulation),
   while a sleeper line gives 50-400 per 100 m section. The range holds no pair ``d, 2 d``,
   so the sum cannot prefer a sub-multiple of the true spacing.

2. **Removal** (:class:`SleeperLine`). With ``theta_n(x) = 2 pi n phi(x)``, ``phi`` the
   sleeper phase in cycles (``x / d_s`` for a constant spacing), the periodic component

       l(x) = sum_{n in H} 2 Re(c_n(x) exp(i theta_n(x)))                          (2)

   (``H`` the harmonics significant in the sections so far: ``P / B`` of eq. 1 at least
   :data:`HARMONIC_MIN`; on the simulated lines the fundamental and the second) has slowly
   varying complex amplitudes, estimated by a weighted least-squares fit over a
   Hann window ``h`` of length ``W`` (``window_m``) about each bin. The harmonics are
   orthogonal over a window of many periods, so the fit decouples into complex demodulation:

       c_n(x) = sum_j h_j v_(x+j) y_(x+j) exp(-i theta_n(x+j)) / sum_j h_j v_(x+j)     (3)

   (``v`` 1 where the bin is known and not an outlier, :func:`outlier_level_m`, 0 else).
   The published bins are ``y - l``: a comb of notches at ``n / d_s``. Each takes the
   fraction ``2.5 / (W B_k)`` of the rail's true roughness power in a 1/3-octave band of
   width ``B_k`` cycles/m holding a harmonic (:func:`band_loss_fraction`, for a spectrum flat
   across the band): at the default ``W`` = 25 m, 27 % of the 63 cm band (-1.4 dB) and 14 %
   of the 31.5 cm band (-0.6 dB); measured on the simulator's rails (a spectrum falling
   across the band) 23 % (-1.1 dB) and 9 % (-0.4 dB). A shorter ``W`` follows the line's
   amplitude and phase better (they wander by ~15 % and ~20 degrees over ~10 m: the phase
   follows the local ballast stiffness, correlation 0.88 on a simulated line, where the
   filter's fixed track model meets the varying one) but takes more roughness; 25 m left
   the least error in the 63 cm band over the scenarios measured. Each
   bin is published :attr:`SleeperLine.delay_m` = ``W / 2 + CLIP_MARGIN_M`` (13 m) behind
   the newest bin in, in steps of ``EMIT_M`` (2 m).

3. **Support condition** (:class:`SupportSection`, per section of ``section_m``): the spacing
   found in the section, and the line's rms amplitude there, of the fundamental
   (``|2 c_1| / sqrt 2``) and of all harmonics, as an equivalent rail displacement (m). For a
   wheel of static load ``P0`` on a support ``k(x) = k0 (1 + eps cos(2 pi x / d_s))`` the
   static deflection ``P0 / k(x)`` varies by ``eps P0 / k0`` to first order in ``eps``:

       eps = sqrt(2) a_1 / u_0,   u_0 = P0 / k0                                    (4)

   (:func:`relative_stiffness_variation`, ``a_1`` the fundamental's rms, ``k0`` the whole
   support in series, :func:`static_deflection_m`). Quasi-static: the line is the track's
   free rail displacement, which the filter's track model reports at ``|G(f)| k_pad`` times
   its static value (:func:`pad_line_factor`: 1.03 at 33 Hz, 1.06 at 50 Hz on the default
   ballasted track, +0.2 / +0.5 dB); the wheelset's resonance on the track does not enter.

Bins pass through unchanged (the same values) until a line has been found, and on track where
none is found, ever. Every decision is taken on whole sections of fixed chainage, and every
output bin depends only on the bins within the delay of it and those decisions, so the result
does not depend on how the bins are cut into blocks.
"""
from dataclasses import dataclass, field, replace
from typing import List, Optional, Tuple

import numpy as np

from .binning import Bins

SPACING_RANGE_M = (0.45, 0.85)      # sleeper spacings in service lie well inside
CONTRAST_MIN = 10.0                 # S(best) / median(S) of a line (eq. 1; noise: < 3.5)
DEFAULT_WINDOW_M = 25.0             # W of eq. (3): chosen by measurement (module doc)
MIN_SECTION_FRACTION = 0.5          # a section decides once its known bins cover this much
CLIP_SIGMAS = 4.0                   # outliers: beyond 4 robust standard deviations
CLIP_MARGIN_M = 0.5                 # ... and this close to one
EMIT_M = 2.0                        # engaged, the bins are published in steps this long
SWITCH_TOLERANCE = 0.01             # a new spacing replaces the one in use beyond this
BACKGROUND_HALF_WIDTH = 0.1         # B(k): median over k / 1.1 .. 1.1 k
DETECTION_TOP = 0.8                 # the comb's harmonics below 0.8 / shortest_m
HARMONIC_MIN = 8.0                  # P / B of a harmonic removed (noise: exceeded 0.4 %)
REFINE_STEPS = 4                    # grid steps either side searched by the refinement
REFINE_TRIALS = 33                  # trials per grid of the refinement
BLOCK_M = 1.2                       # length summed at once in the spacing's refinement
PAD_FACTOR = 2                      # zero padding of the periodogram searched on the grid


@dataclass(frozen=True)
class SpacingFit:
    """A stretch's sleeper spacing (NaN if no line), comb contrast, significant harmonics.

    ``harmonics``: the ``n`` whose ``P(n / d) / B(n / d)`` (eq. 1) reaches
    :data:`HARMONIC_MIN`, those eq. (2) removes; empty if no line.
    """

    spacing_m: float
    contrast: float
    harmonics: Tuple[int, ...] = ()

    @property
    def found(self) -> bool:
        """Return True if a line was found: its eq. 1 contrast reached the threshold."""
        return bool(np.isfinite(self.spacing_m))


def band_loss_fraction(window_m: float, band_width_per_m: float) -> float:
    """Return the fraction of a band's roughness power one notch of eq. (3) removes.

    Subtracting the fit ``g * y`` leaves ``|1 - H(k)|^2`` of the power at ``k`` (``H`` the
    kernel's transform, ``H(0) = 1``): the notch removes ``int (2 H - H^2) dk = (2 h_0 -
    sum h^2) / bin_m = (4 - 1.5) / W`` cycles/m' worth for the Hann window (its centre tap
    ``2 bin_m / W``, its equivalent noise bandwidth ``1.5 / W``), here over the band's width,
    for a roughness spectrum flat across the band.
    """
    return min(1.0, 2.5 / window_m / band_width_per_m)


def _background(power: np.ndarray, wavenumber: np.ndarray, k_lo: float, k_hi: float):
    """Return ``log B(k)`` (eq. 1) as a function: medians over +-10 % on a log grid."""
    centres = np.geomspace(k_lo, k_hi, 32)
    medians = np.empty(len(centres))
    for i, k in enumerate(centres):
        lo = np.searchsorted(wavenumber, k / (1.0 + BACKGROUND_HALF_WIDTH))
        hi = np.searchsorted(wavenumber, k * (1.0 + BACKGROUND_HALF_WIDTH))
        medians[i] = np.median(power[lo:max(hi, lo + 1)])
    # Floored 60 dB below its peak: a profile without background (a pure tone) would
    # otherwise give its numerical noise the weight of a line.
    log_b = np.log(np.maximum(medians, np.max(medians) * 1e-6 + 1e-300))
    log_c = np.log(centres)
    return lambda k: np.interp(np.log(k), log_c, log_b)


def _comb(power_at, log_b, q: np.ndarray, top_per_m: float) -> np.ndarray:
    """Return eq. (1) at wavenumbers ``q = 1 / d``: harmonics below ``top_per_m``, summed."""
    counts = np.maximum(1, np.ceil(top_per_m / q).astype(int) - 1)
    total = np.zeros(len(q))
    for n in range(1, int(counts.max()) + 1):
        use = counts >= n
        k = n * q[use]
        total[use] += power_at(k) / np.exp(log_b(k))
    return total


def detect_spacing(roughness_m: np.ndarray, bin_m: float, shortest_m: float,
                   range_m: Tuple[float, float] = SPACING_RANGE_M,
                   contrast_min: float = CONTRAST_MIN) -> SpacingFit:
    """Find the sleeper spacing of a stretch of bins by eq. (1) of the module; NaN if none.

    ``roughness_m`` (n,) on a grid of ``bin_m`` (NaN: unknown, counted as zero). The spacing
    is searched in ``range_m`` and needs ``contrast_min``.
    """
    y = np.asarray(roughness_m, dtype=float)
    known = np.isfinite(y)
    n = len(y)
    d_lo, d_hi = range_m
    if known.sum() < 4 * d_hi / bin_m:
        return SpacingFit(np.nan, 0.0)
    clip = outlier_level_m(y)
    y = np.clip(np.where(known, y - y[known].mean(), 0.0), -clip, clip) * np.hanning(n)
    size = PAD_FACTOR * (1 << int(np.ceil(np.log2(n))))
    power = np.abs(np.fft.rfft(y, size)) ** 2
    k_grid = np.fft.rfftfreq(size, d=bin_m)
    # The background from the unpadded resolution (every PAD_FACTOR-th value): independent
    # values, so the median is that of the periodogram's own scatter.
    # The comb stops short of the band's end, where the band-pass's roll-off would fall
    # inside the background's median window (B too low: noise would look like lines).
    top_per_m = DETECTION_TOP / shortest_m
    log_b = _background(power[::PAD_FACTOR], k_grid[::PAD_FACTOR], 0.8 / d_hi, top_per_m)
    length_m = n * bin_m
    q_lo, q_hi = 1.0 / d_hi, 1.0 / d_lo
    q = np.arange(q_lo, q_hi, 1.0 / (4.0 * top_per_m * d_hi * length_m))
    comb = _comb(lambda k: np.interp(k, k_grid, power), log_b, q, top_per_m)
    best = int(np.argmax(comb))
    contrast = float(comb[best] / np.median(comb))
    if contrast < contrast_min:
        return SpacingFit(np.nan, contrast)
    # The grid's best can sit a few steps off the peak where B has a steep slope (a line
    # far above a weak background); refine until the maximum lies inside the interval.
    reach = REFINE_STEPS * (q[1] - q[0])
    q_best = q[best]
    for _ in range(4):
        q_new = _refine(y, bin_m, log_b, q_best, reach, top_per_m)
        inside = abs(q_new - q_best) < 0.95 * reach
        q_best = q_new
        if inside:
            break
    ratios = _harmonic_ratios(y, bin_m, log_b, q_best, top_per_m)
    significant = tuple(int(n) for n in np.flatnonzero(ratios >= HARMONIC_MIN) + 1)
    return SpacingFit(float(1.0 / q_best), contrast, significant or (1,))


def _harmonic_ratios(y: np.ndarray, bin_m: float, log_b, q: float,
                     top_per_m: float) -> np.ndarray:
    """Return ``P(n q) / B(n q)`` (eq. 1) of the harmonics below ``top_per_m``, exactly."""
    count = max(1, int(np.ceil(top_per_m / q)) - 1)
    phasor = np.exp(-2j * np.pi * q * bin_m * np.arange(len(y)))
    z = y * phasor
    power = np.empty(count)
    for k in range(count):
        power[k] = np.abs(z.sum()) ** 2
        z = z * phasor
    return power / np.exp(log_b(q * np.arange(1, count + 1)))


def _refine(y: np.ndarray, bin_m: float, log_b, q0: float, reach: float,
            top_per_m: float) -> float:
    """Maximise eq. (1) on the exact transform within ``reach`` either side of ``q0``.

    Each harmonic's demodulated profile ``y exp(-2 pi i n q0 x)`` is summed over blocks of a
    whole number of periods ``1 / q0`` (about ``BLOCK_M``) once: the sum's nulls then fall on
    every other harmonic, which would otherwise alias into it. A trial ``q0 + dq`` costs one
    phase per block (the phase moves by ``n dq BLOCK_M`` ~ 0.01 cycle within a block:
    negligible). A grid over the reach (the comb need not be unimodal over it), a finer
    grid about its best, then the vertex of the parabola through the best three.
    """
    block = max(1, int(round(max(1, round(BLOCK_M * q0)) / (q0 * bin_m))))
    usable = len(y) // block * block
    x = bin_m * np.arange(usable)
    count = max(1, int(np.ceil(top_per_m / q0)) - 1)
    n = np.arange(1, count + 1)
    centres = x.reshape(-1, block).mean(axis=1)
    # exp(-2 pi i n q0 x) as powers of the fundamental's phasor: one exponential, not n.
    phasor = np.exp(-2j * np.pi * q0 * x)
    z = np.empty((count, usable), dtype=complex)
    z[0] = y[:usable] * phasor
    for k in range(1, count):
        z[k] = z[k - 1] * phasor
    sums = z.reshape(count, -1, block).sum(axis=2)                   # (harmonics, blocks)
    weights = np.exp(-log_b(n * q0))

    def comb(dq: np.ndarray) -> np.ndarray:
        # exp(-2 pi i dq n c) as the n-th power of the fundamental's: one exponential.
        base = np.exp(-2j * np.pi * dq[:, None] * centres)          # (trials, blocks)
        phase, total = base, np.zeros(len(dq))
        for k in range(count):
            total += weights[k] * np.abs(phase @ sums[k]) ** 2
            phase = phase * base
        return total

    centre, half = 0.0, reach
    for _ in range(2):
        trials = centre + np.linspace(-half, half, REFINE_TRIALS)
        values = comb(trials)
        best = int(np.clip(np.argmax(values), 1, REFINE_TRIALS - 2))
        centre, half = trials[best], trials[1] - trials[0]
    a, b, c = values[best - 1:best + 2]
    curvature = a - 2.0 * b + c
    offset = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
    return q0 + centre + float(np.clip(offset, -1.0, 1.0)) * half


def outlier_level_m(values_m: np.ndarray) -> float:
    """Return ``CLIP_SIGMAS`` robust standard deviations (1.4826 MAD) of the known values.

    Beyond it a bin is an isolated event (a squat, a deep weld, a voided sleeper), not roughness
    or sleeper passing (a sinusoid of amplitude ``A`` has a robust deviation of ``1.05 A``):
    it does not enter the spacing's search nor the line's fit.
    """
    known = values_m[np.isfinite(values_m)]
    if not len(known):
        return np.nan
    centre = np.median(known)
    return float(CLIP_SIGMAS * 1.4826 * np.median(np.abs(known - centre)))


def hann_kernel(window_m: float, bin_m: float) -> np.ndarray:
    """Return ``h`` of eq. (3): a Hann window ``W`` long (odd length, no zero ends), sum 1."""
    half = max(1, int(round(0.5 * window_m / bin_m)))
    j = np.arange(-half, half + 1)
    h = 0.5 * (1.0 + np.cos(np.pi * j / (half + 1)))
    return h / h.sum()


def _fft_size(n: int) -> int:
    """Return the smallest ``2^a 3^b >= n`` (lengths the FFT does quickly)."""
    best = 1 << int(np.ceil(np.log2(max(n, 1))))
    three = 1
    while three < best:
        best = min(best, three << max(0, int(np.ceil(np.log2(n / three)))))
        three *= 3
    return best


class _ValidConvolver:
    """``np.convolve(row, kernel, 'valid')`` of rows by FFT, the kernels' transforms kept.

    A circular convolution as long as the input suffices for the valid part (the wrap-around
    reaches only the first ``len(kernel) - 1`` outputs); a live run repeats the same lengths.
    """

    def __init__(self):
        self._spectra = {}

    def __call__(self, rows: np.ndarray, kernel: np.ndarray, key) -> np.ndarray:
        """Return the valid part of each row's convolution with ``kernel`` (named ``key``)."""
        n, k = rows.shape[-1], len(kernel)
        size = _fft_size(n)
        spectrum = self._spectra.get((key, size))
        if spectrum is None:
            if len(self._spectra) > 32:
                self._spectra.clear()
            spectrum = self._spectra[(key, size)] = np.fft.rfft(kernel, size)
        full = np.fft.irfft(np.fft.rfft(rows, size, axis=-1) * spectrum, size, axis=-1)
        return full[..., k - 1:n]


@dataclass
class LineBins:
    """What :class:`SleeperLine` returns: the bins with the line removed, and the line.

    All (n,): ``roughness_m`` the published bins (the input where not engaged), ``line_m`` the
    periodic component taken out (eq. 2; 0 where not engaged), ``fundamental_m`` the rms
    amplitude of its fundamental about each bin (``|2 c_1| / sqrt 2``, NaN where not
    engaged) and ``spacing_m`` the spacing in use (NaN where not engaged).
    """

    chainage_m: np.ndarray
    roughness_m: np.ndarray
    line_m: np.ndarray
    fundamental_m: np.ndarray
    spacing_m: np.ndarray

    @classmethod
    def empty(cls) -> 'LineBins':
        """No bins."""
        z = np.zeros(0)
        return cls(z, z, z, z, z)

    @classmethod
    def concatenate(cls, parts: List['LineBins']) -> 'LineBins':
        """Join consecutive pieces."""
        parts = [p for p in parts if len(p.chainage_m)]
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        names = ('chainage_m', 'roughness_m', 'line_m', 'fundamental_m', 'spacing_m')
        return cls(*[np.concatenate([getattr(p, a) for p in parts]) for a in names])

    def bins(self) -> Bins:
        """Return the published bins as :class:`~.binning.Bins`."""
        return Bins(self.chainage_m, self.roughness_m)


@dataclass(frozen=True)
class SupportSection:
    """One section's support condition (module doc, item 3).

    ``spacing_m`` found in the section (NaN: no line), ``contrast`` of eq. (1); the line's rms
    equivalent displacement over the section's published bins, of the fundamental
    (``fundamental_m``, the mean square of :attr:`LineBins.fundamental_m`) and of all
    harmonics (``harmonics_m``, the rms of the line removed), NaN where none was removed;
    ``engaged_fraction`` of its bins had a line removed.
    """

    start_m: float
    spacing_m: float
    contrast: float
    fundamental_m: float
    harmonics_m: float
    engaged_fraction: float


@dataclass
class _Phase:
    """Sleeper phase ``phi`` (cycles) from bin ``start``: ``phi0 + (i - start) step``."""

    start: int
    phi0: float
    step: float              # cycles per bin: bin_m / d_s
    spacing_m: float
    harmonics: Tuple[int, ...]


@dataclass
class _SectionSums:
    start_m: float           # the section's nominal start (a multiple of section_m)
    start: int               # bin index of the section's first bin
    stop: int                # one past its last
    fit: Optional[SpacingFit]
    count: int = 0
    engaged: int = 0
    fundamental_sq: float = 0.0
    harmonics_sq: float = 0.0


@dataclass
class _Stream:
    """The bins held: from bin index ``base`` on, ``size`` of them (arrays hold spare room)."""

    base: int = 0
    size: int = 0
    chainage_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    raw_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    real: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    clip_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def append(self, chainage_m, raw_m, real, clip_m: float) -> None:
        """Add bins after the last (growing the arrays by at least their size: amortised)."""
        count = len(chainage_m)
        if self.size + count > len(self.raw_m):
            room = max(self.size + count, 2 * len(self.raw_m), 4096)
            for name in ('chainage_m', 'raw_m', 'real', 'clip_m'):
                old = getattr(self, name)
                new = np.zeros(room, dtype=old.dtype)
                new[:self.size] = old[:self.size]
                setattr(self, name, new)
        end = self.size + count
        self.chainage_m[self.size:end] = chainage_m
        self.raw_m[self.size:end] = raw_m
        self.real[self.size:end] = real
        self.clip_m[self.size:end] = clip_m
        self.size = end

    def drop(self, count: int) -> None:
        """Forget the first ``count`` bins."""
        for name in ('chainage_m', 'raw_m', 'real', 'clip_m'):
            setattr(self, name, getattr(self, name)[count:].copy())
        self.size -= count
        self.base += count


class SleeperLine:
    """Remove the sleeper-passing line from one rail's bins as they arrive (module doc, 2).

    ``push(bins)`` the rail's finished bins (increasing chainage, on the grid of ``bin_m``;
    skipped bins are allowed), ``flush()`` at the end of the data; each returns the
    :class:`LineBins` now final. Each section of ``section_m`` (starting at multiples of it,
    as the section spectra's) is searched for a line (:func:`detect_spacing`) once complete:

    - until the first decision (a section whose known bins cover ``MIN_SECTION_FRACTION`` of
      it) the bins are held (``hold``: at most a section at the start of a run; without it
      they pass unchanged meanwhile, and a line found is removed from that section's end);
    - no line: the bins pass unchanged, at once, until a section finds one;
    - a line: it is removed (eq. 2-3) from there on, each bin published :attr:`delay_m`
      (``W / 2 + CLIP_MARGIN_M``) behind the newest; a later section whose spacing differs
      from the one in use by more than ``SWITCH_TOLERANCE`` changes it from its end on (the
      phase continuous), one with more significant harmonics adds them likewise. A line
      once found is removed to the end of the run.

    :meth:`take_sections` returns the sections whose bins have all been published.
    """

    def __init__(self, bin_m: float, shortest_m: float, window_m: float = DEFAULT_WINDOW_M,
                 section_m: float = 100.0, range_m: Tuple[float, float] = SPACING_RANGE_M,
                 contrast_min: float = CONTRAST_MIN, hold: bool = True):
        if not 0 < bin_m < 0.5 * shortest_m:
            raise ValueError('need 0 < bin_m < shortest_m / 2')
        if window_m < 4 * range_m[1] or section_m < 8 * range_m[1]:
            raise ValueError('the window and the section must hold several sleeper spacings')
        self.bin_m, self.shortest_m = float(bin_m), float(shortest_m)
        self.window_m, self.section_m = float(window_m), float(section_m)
        self.range_m, self.contrast_min, self.hold = tuple(range_m), float(contrast_min), hold
        self.kernel = hann_kernel(window_m, bin_m)
        self.half = len(self.kernel) // 2
        self.margin = int(round(CLIP_MARGIN_M / bin_m))
        self.reach = self.half + self.margin     # an output bin depends on bins this far
        self.emit = max(1, int(round(EMIT_M / bin_m)))
        self._clip_next = np.nan         # the outlier level of the section being filled
        self.mode = 'search' if hold else 'pass'     # 'search': holding until a decision
        self.phases: List[_Phase] = []
        self._origin_m: Optional[float] = None
        self._stream = _Stream()
        self._end = 0                    # one past the newest bin index in
        self._out = 0                    # next bin index to publish
        self._sections: List[_SectionSums] = []
        self._done: List[SupportSection] = []
        self._kernels = {}               # g of eq. (2-3) per (step, harmonics)
        self._convolve = _ValidConvolver()

    @property
    def delay_m(self) -> float:
        """How far behind the newest bin the bins are published once a line is removed.

        The fit's reach, ``W / 2 + CLIP_MARGIN_M``; the bins come out in steps of ``EMIT_M``,
        so the newest published lies up to ``EMIT_M`` further back.
        """
        return self.reach * self.bin_m

    @property
    def spacing_m(self) -> Optional[float]:
        """The sleeper spacing in use (None until a line has been found)."""
        return self.phases[-1].spacing_m if self.phases else None

    def push(self, bins: Bins) -> LineBins:
        """Take a block of bins; return those now final (module doc, item 2)."""
        x = np.asarray(bins.chainage_m, dtype=float)
        r = np.asarray(bins.roughness_m, dtype=float)
        if not len(x):
            return LineBins.empty()
        if self._origin_m is None:
            self._origin_m = float(x[0])
            self._open_section(0)
        index = np.rint((x - self._origin_m) / self.bin_m).astype(np.int64)
        if index[0] < self._end or np.any(np.diff(index) <= 0):
            raise ValueError('bins must come in increasing chainage, each once')
        out = []
        while len(index):
            stop = self._sections[-1].stop
            take = int(np.searchsorted(index, stop))
            if take:
                self._append(index[:take], x[:take], r[:take])
                out.append(self._emit(flush=False))
                index, x, r = index[take:], x[take:], r[take:]
            if len(index):
                self._close_section()
                self._open_section(stop)
        return LineBins.concatenate(out)

    def flush(self) -> LineBins:
        """End of the data: decide on the last section, return every bin still held."""
        if self._origin_m is None:
            return LineBins.empty()
        self._close_section(last=True)
        out = self._emit(flush=True)
        self._finish_sections(final=True)
        return out

    def take_sections(self) -> List[SupportSection]:
        """Return the sections completed since the last call (every bin of each published)."""
        done, self._done = self._done, []
        return done

    # -- the bins held -------------------------------------------------------------------------
    def _index_of(self, chainage_m: float) -> int:
        """First bin index at or past ``chainage_m``."""
        return int(np.ceil((chainage_m - self._origin_m) / self.bin_m - 1e-6))

    def _append(self, index: np.ndarray, x: np.ndarray, r: np.ndarray) -> None:
        s = self._stream
        count = int(index[-1]) + 1 - self._end
        # Skipped bins get their grid chainage, NaN and real False: held, never published.
        chainage = self._origin_m + self.bin_m * np.arange(self._end, self._end + count)
        raw = np.full(count, np.nan)
        real = np.zeros(count, dtype=bool)
        chainage[index - self._end] = x
        raw[index - self._end] = r
        real[index - self._end] = True
        s.append(chainage, raw, real, self._clip_next)
        self._end += count
        self._trim()

    def _trim(self) -> None:
        s = self._stream
        keep = min(self._out - self.reach, self._sections[-1].start) - s.base
        if keep > 50_000:        # in large steps: amortised, bounded memory on long runs
            s.drop(keep)

    def _outliers(self, lo: int, hi: int) -> np.ndarray:
        """Bins ``lo .. hi-1`` within ``CLIP_MARGIN_M`` of one beyond its outlier level."""
        m = self.margin
        s = self._stream
        values = self._values(lo - m, hi + m)
        clip = np.full(len(values), np.inf)
        a, b = max(lo - m, s.base), min(hi + m, self._end)
        if b > a:
            clip[a - lo + m:b - lo + m] = s.clip_m[a - s.base:b - s.base]
        with np.errstate(invalid='ignore'):
            beyond = (np.abs(values) > clip).astype(float)
        if not beyond.any():
            return np.zeros(hi - lo, dtype=bool)
        return np.convolve(beyond, np.ones(2 * m + 1), mode='valid') > 0.5

    def _values(self, lo: int, hi: int) -> np.ndarray:
        """Raw values of bins ``lo .. hi-1`` (NaN outside what is held)."""
        s = self._stream
        out = np.full(hi - lo, np.nan)
        a, b = max(lo, s.base), min(hi, self._end)
        if b > a:
            out[a - lo:b - lo] = s.raw_m[a - s.base:b - s.base]
        return out

    # -- sections and decisions ----------------------------------------------------------------
    def _open_section(self, start: int) -> None:
        x0 = self._origin_m + start * self.bin_m
        k = np.floor(x0 / self.section_m + 1e-9)
        stop = self._index_of((k + 1) * self.section_m)
        self._sections.append(_SectionSums(k * self.section_m, start, max(stop, start + 1),
                                           None))

    def _close_section(self, last: bool = False) -> None:
        section = self._sections[-1]
        values = self._values(section.start, min(section.stop, self._end))
        enough = np.isfinite(values).sum() * self.bin_m >= MIN_SECTION_FRACTION * self.section_m
        fit = (detect_spacing(values, self.bin_m, self.shortest_m, self.range_m,
                              self.contrast_min) if enough or last
               else SpacingFit(np.nan, 0.0, 0))
        section.fit = fit
        self._set_clip(section, values)
        if self.mode == 'search' and (enough or last):
            if fit.found:
                self._engage(self._out, fit)
            else:
                self.mode = 'pass'
        elif not enough:
            return                       # a short last section: reported, not acted on
        elif self.mode == 'pass' and fit.found:
            self._engage(max(self._out, section.stop), fit)
        elif self.mode == 'engaged' and fit.found:
            current = self.phases[-1]
            if abs(fit.spacing_m / current.spacing_m - 1.0) > SWITCH_TOLERANCE:
                self._engage(section.stop, fit)
            elif not set(fit.harmonics) <= set(current.harmonics):
                # The same spacing (the phase goes on), more harmonics significant. None is
                # dropped: a section whose line hides (a stiff zone) would leave the next
                # one's harmonic in the bins, as decisions act from their section's end.
                more = tuple(sorted(set(fit.harmonics) | set(current.harmonics)))
                self._engage(section.stop, replace(fit, spacing_m=current.spacing_m,
                                                   harmonics=more))

    def _set_clip(self, section: _SectionSums, values: np.ndarray) -> None:
        """Outlier level (eq. 3's weights) of the next section's bins: from this section.

        The first section, held until its decision, takes its own.
        """
        clip = outlier_level_m(values)
        if not np.isfinite(clip):
            return
        s = self._stream
        lo, hi = max(section.start - s.base, 0), min(section.stop, self._end) - s.base
        unknown = np.isnan(s.clip_m[lo:hi])
        s.clip_m[lo:hi][unknown] = clip
        self._clip_next = clip

    def _engage(self, start: int, fit: SpacingFit) -> None:
        """Use ``fit``'s spacing from bin ``start`` on, the phase continuous (eq. 2)."""
        step = self.bin_m / fit.spacing_m
        if self.phases:
            phi0 = float(self._phase(np.array([start]))[0])
        else:
            phi0 = ((self._origin_m + start * self.bin_m) / fit.spacing_m) % 1.0
        self.phases.append(_Phase(start, phi0, step, fit.spacing_m, fit.harmonics))
        self.mode = 'engaged'

    def _phase(self, index: np.ndarray) -> np.ndarray:
        """Return ``phi`` (cycles, eq. 2) at bin ``index``; before the first segment, its own."""
        out = np.empty(len(index))
        for k, p in enumerate(self.phases):
            later = self.phases[k + 1].start if k + 1 < len(self.phases) else None
            use = (index < later) if later is not None else np.ones(len(index), dtype=bool)
            if k:
                use &= index >= p.start
            out[use] = (p.phi0 + (index[use] - p.start) * p.step) % 1.0
        return out

    # -- publishing ------------------------------------------------------------------------------
    def _emit(self, flush: bool) -> LineBins:
        """Publish the bins now final (all held ones with ``flush``)."""
        a = self._out
        if self.mode == 'search':
            return LineBins.empty()
        b = self._end if flush or self.mode == 'pass' else self._end - self.reach
        if not flush and self.mode == 'engaged':
            # Whole steps of EMIT_M: a small block in costs no fit of its own.
            b = a + (b - a) // self.emit * self.emit
        if b <= a:
            return LineBins.empty()
        s = self._stream
        span = slice(a - s.base, b - s.base)
        real = s.real[span]
        raw = s.raw_m[span]
        if self.mode == 'pass':
            zeros, nans = np.zeros(b - a), np.full(b - a, np.nan)
            parts = (raw, zeros, nans, nans)
        else:
            parts = self._fit(a, b)
        self._out = b
        self._account(a, real, parts[1], parts[2])
        keep = np.flatnonzero(real)
        return LineBins(s.chainage_m[span][keep], *[p[keep] for p in parts])

    def _fit(self, a: int, b: int):
        """Eq. (2-3) for bins ``a .. b-1``: (published, line, fundamental, spacing)."""
        lo, hi = a - self.half, b + self.half
        y = self._values(lo, hi)
        known = np.isfinite(y) & ~self._outliers(lo, hi)
        y0 = np.where(known, y, 0.0)
        phi = self._phase(np.arange(lo, hi))
        theta = 2.0 * np.pi * phi
        sums = self._convolve(np.array([known.astype(float), y0 * np.cos(theta),
                                        y0 * np.sin(theta)]), self.kernel, 'h')
        weight = np.maximum(sums[0], 1e-3)
        fundamental = np.sqrt(2.0 * (sums[1] ** 2 + sums[2] ** 2)) / weight
        starts = np.array([p.start for p in self.phases])
        segment = np.maximum(np.searchsorted(starts, np.arange(a, b), 'right') - 1, 0)
        if np.any((starts[1:] > lo) & (starts[1:] < hi)):
            line = self._line_across(y0, phi, segment, weight)
        else:
            # One spacing over the whole reach: eq. (2-3) is the single convolution
            # l = (g * v y) / (h * v), g_k = 2 h_k sum_n cos(2 pi n k step).
            phase = self.phases[segment[0]]
            line = self._convolve(y0, self._comb_kernel(phase),
                                  ('g', phase.step, phase.harmonics)) / weight
        spacing = np.array([p.spacing_m for p in self.phases])[segment]
        return y[self.half:self.half + b - a] - line, line, fundamental, spacing

    def _comb_kernel(self, phase: _Phase) -> np.ndarray:
        """Return ``g`` of one spacing: the kernel's taps times the harmonics' cosines."""
        key = (phase.step, phase.harmonics)
        if key not in self._kernels:
            k = np.arange(-self.half, self.half + 1)
            n = np.array(phase.harmonics)[:, None]
            self._kernels[key] = 2.0 * self.kernel * np.cos(
                2.0 * np.pi * n * ((k * phase.step) % 1.0)).sum(axis=0)
        return self._kernels[key]

    def _line_across(self, y0: np.ndarray, phi: np.ndarray, segment: np.ndarray,
                     weight: np.ndarray) -> np.ndarray:
        """Eq. (2-3) harmonic by harmonic, where the reach spans a change of spacing."""
        top = max(max(p.harmonics) for p in self.phases)
        rows = []
        for n in range(1, top + 1):
            theta = 2.0 * np.pi * n * phi
            rows += [y0 * np.cos(theta), y0 * np.sin(theta)]
        sums = self._convolve(np.array(rows), self.kernel, 'h') / weight
        n = np.arange(1, top + 1)[:, None]
        used = np.array([[k in p.harmonics for p in self.phases] for k in range(1, top + 1)])
        used = used[:, segment]
        theta = 2.0 * np.pi * n * phi[self.half:len(phi) - self.half][None, :]
        return 2.0 * np.sum(np.where(used, sums[0::2] * np.cos(theta)
                                     + sums[1::2] * np.sin(theta), 0.0), axis=0)

    def _account(self, a: int, real: np.ndarray, line: np.ndarray,
                 fundamental: np.ndarray) -> None:
        """Add published bins ``a ..`` (``real`` marks those that came in) to their sections."""
        index = a + np.flatnonzero(real)
        for section in self._sections:
            inside = index[(index >= section.start) & (index < section.stop)] - a
            if not len(inside):
                continue
            section.count += len(inside)
            engaged = inside[np.isfinite(fundamental[inside])]
            section.engaged += len(engaged)
            section.fundamental_sq += float(np.sum(fundamental[engaged] ** 2))
            section.harmonics_sq += float(np.sum(line[engaged] ** 2))
        self._finish_sections(final=False)

    def _finish_sections(self, final: bool) -> None:
        """Move the sections decided and all published to :meth:`take_sections`."""
        while self._sections and self._sections[0].fit is not None and \
                (final or self._sections[0].stop <= self._out):
            section = self._sections.pop(0)
            engaged = section.engaged or np.nan
            self._done.append(SupportSection(
                section.start_m, section.fit.spacing_m, section.fit.contrast,
                float(np.sqrt(section.fundamental_sq / engaged)),
                float(np.sqrt(section.harmonics_sq / engaged)),
                section.engaged / section.count if section.count else 0.0))


def periodic_amplitude_m(chainage_m: np.ndarray, values: np.ndarray, spacing_m: float,
                         harmonic: int = 1) -> float:
    """Return the rms amplitude of the ``harmonic``-th sleeper harmonic of a stretch.

    ``sqrt(2) |mean(v(x) exp(-2 pi i n x / d_s))|`` over the known values: the least-squares
    amplitude of ``a cos + b sin`` over a stretch of many periods, as an rms. Applied to the
    static deflection along a known track (:func:`static_deflection_m`) it gives the truth's
    counterpart of :attr:`SupportSection.fundamental_m`.
    """
    known = np.isfinite(values)
    if not known.any():
        return np.nan
    x, v = np.asarray(chainage_m)[known], np.asarray(values)[known]
    c = np.mean((v - v.mean()) * np.exp(-2j * np.pi * harmonic * x / spacing_m))
    return float(np.sqrt(2.0) * np.abs(c))


def static_deflection_m(wheel_load_n: float, pad_stiffness_n_per_m,
                        ballast_stiffness_n_per_m):
    """Return ``u_0 = P0 (1 / k_pad + 1 / k_ballast)``: the wheel's static sinking (eq. 4)."""
    return wheel_load_n * (1.0 / np.asarray(pad_stiffness_n_per_m)
                           + 1.0 / np.asarray(ballast_stiffness_n_per_m))


def relative_stiffness_variation(fundamental_rms_m, deflection_m):
    """Return ``eps = sqrt(2) a_1 / u_0`` (eq. 4): the support's relative stiffness variation.

    ``deflection_m`` the static deflection ``u_0`` (:func:`static_deflection_m`). First order
    in ``eps`` and quasi-static; the relative variation of the whole support (pad and ballast
    in series). A variation of the pad alone by ``eps_pad`` gives ``eps = eps_pad k0 /
    k_pad``.
    """
    return np.sqrt(2.0) * np.asarray(fundamental_rms_m) / deflection_m


def pad_line_factor(track, frequency_hz) -> np.ndarray:
    """Return ``|G(f)| k_pad``: the line's dynamic amplitude over its quasi-static one.

    A pad stiffness ``k_pad (1 + eps cos)`` under a load ``P0`` adds the force pair
    ``eps P0 cos`` across the pad. Seen from the contact, the track is a source of free rail
    displacement (Thevenin): the wheel responds to it exactly as to a roughness of that
    size, so the filter, which inverts the vehicle and its own track model, reports the free
    displacement ``G(f) eps P0``, with ``G`` the rail's displacement per unit pair on the
    unloaded lumped track (rail mass on the pad on the sleeper on the ballast,
    :class:`~train_rough_ros.model.linear.Track`); ``G(0) = 1 / k_pad``. The wheelset's own
    resonance on the track does not enter (the filter's model holds it).
    """
    w = 2.0 * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    pad = track.pad_stiffness_n_per_m + 1j * w * track.pad_damping_ns_per_m
    ballast = track.ballast_stiffness_n_per_m + 1j * w * track.ballast_damping_ns_per_m
    rail = pad - w ** 2 * track.rail_mass_kg
    sleeper = pad + ballast - w ** 2 * track.sleeper_mass_kg
    # [[rail, -pad], [-pad, sleeper]] (z_r, z_s) = (1, -1): Cramer's rule for z_r.
    z_rail = (sleeper - pad) / (rail * sleeper - pad ** 2)
    return np.abs(z_rail) * track.pad_stiffness_n_per_m
