"""Voided (hanging) sleepers: the support's local jump in a rail's bins, the sleepers counted.

A run of ``N`` sleepers that carry a fraction ``f`` of their support lets the rail sink under
the wheel by ``u_0 (1 / f - 1)`` more than around it (``u_0`` the static deflection,
:func:`~train_rough_ros.estimation.sleepers.static_deflection_m`). The filter, whose track
model is the nominal one, reports that as a dip of the rail over the voided sleepers' spans:
``N d_s`` long, its ends at the mid-bays either side, its edges about ``d_s / 2`` long (where
the next sleeper takes the load). In the bins after the sleeper line is removed
(:mod:`~train_rough_ros.estimation.sleepers`; ``d_s`` its spacing in use) its model is

    v_N(xi) = -D w_N(xi),   w_N = 1 for |xi| <= (N - 1/2) d_s / 2, 0 beyond (N + 1/2) d_s / 2,
                            a raised cosine between (1/2 at |xi| = N d_s / 2).         (1)

The statistics work on the bins' slope ``s`` (their central difference), which whitens the
rail's roughness as for the weld detector (:mod:`~train_rough_ros.analysis.defects`); ``t[w]``
below is the slope of a dip ``-w``.

1. **Detection**, on span-averaged templates. The least-squares depth of a dip ``w`` centred at
   ``x`` is ``a[w](x) = <s, t[w]>(x) / <t[w], t[w]>`` (m, positive for a dip). It is taken for

       h_N = box_(N d_s) * hann_(2 d_s)                                                (2)

   (the box of the voided spans averaged over two sleeper spans with Hann weights), whose
   transform vanishes at every sleeper harmonic ``n / d_s`` twice over: whatever periodic
   line the removal left (where the line's size changes faster than its 25 m window follows,
   as at a stiff zone's ends) does not enter. ``z_N = a[h_N] / sigma_N``, ``sigma_N`` a robust
   (MAD) spread of ``a[h_N]`` over the trailing ``background_m``, taken in blocks on the grid;
   a candidate is a bin whose ``z = max_N z_N`` reaches ``threshold_sigma`` and is the
   largest within ``exclusion_m``.

2. **Count, place, not a weld**, on the sharp model. About a candidate (within one spacing),
   eq. (1)'s best fit over position and ``N = 1 .. max_sleepers`` gives the count, the
   centre of the spans and the depth ``D``, and explains ``E_V = a[w_N]^2 <t[w_N], t[w_N]>``
   of the slope's energy. A weld is a dip too (a cos^2 of 0.2-0.9 m; a squat one of 4-10 cm:
   the weld detector's templates, :data:`WELD_LENGTHS_M`); between the two hypotheses the
   likelihood ratio compares ``E_V`` with ``E_W``, the most such a dip explains over the
   void's extent. A void is declared where

       z >= threshold_sigma   and   (E_V >= weld_ratio_min E_W  or  D > weld_depth_max_m),   (3)

   and none was within ``exclusion_m`` before. In the slope, eq. (1) is the pair of its edges
   ``N d_s`` apart: what the dip does between them (the wheel rings in the soft stretch: the
   bins of a three-sleeper void rise half way back in its middle) hardly enters the count.

3. **Measured** (``voided_sleepers`` with the voids' support factor ``f`` set to 0.1-0.8, at
   20 and 30 m/s, 8 sensors, ``--track ballasted``, both rails; the filter's ``u_0`` is
   1.25 mm). ``z`` of the voids of one to three sleepers: 89-180 at ``f`` = 0.1, 19-29 at 0.3
   (16-32 at 30 m/s), 8.4-12.9 at 0.5 (6.6-11.6 at 30 m/s), 3.0-6.0 at 0.7, below 4 at 0.8.
   Elsewhere, over 10 km of rail of three roughness seeds (ballasted with random ballast and
   a stiff zone, with welds of up to 1 mm, rigid; 20 and 30 m/s), at most 4.9; the welds of
   0.6-1.0 mm reach 3.9-7.3. Eq. (3)'s ratio: 0.82-4.3 for the voids (one-sleeper voids, the
   most weld-like, 0.82-1.12), 0.09-0.68 for the welds with ``z`` > 4; a single void, at
   ``f`` = 0.1 where the wheel flies 1.2 m, fell to 0.67, which ``weld_depth_max_m`` waives
   (it sank 6 mm; welds dip well under 1 mm). Hence ``threshold_sigma`` 6 and
   ``weld_ratio_min`` 0.75: voids of ``f <= 0.5`` are found and counted exactly, centred
   within 0.07 m (0.3 m at ``f`` = 0.1); at 0.7 and above they are as big as the rail's own
   roughness and a weld, and are not told apart (the weld detector reports them as welds).
   :data:`COUNT_TIE`: of the counts whose fit explains within 10 % of the best, the longest;
   at 30 m/s the wheel sinks late into a void (its entry looks shorter) and a two-sleeper
   void fitted one span nearly as well (0.91-0.96).

Nothing is computed where no sleeper line is in use (``spacing_m`` NaN: rigid track, or before
a line was found): the detector never fires there. Each bin's statistic depends only on the
bins within the templates' reach and the spacing in use at it, and the decisions are taken
bin by bin in order on a grid fixed by the first bin, so the voids found do not depend on how
the bins are cut into blocks. A void is decided :attr:`VoidDetector.delay_m` behind the newest
bin in (``exclusion_m`` plus the longest template's reach at the longest spacing: 5.6 m).
The first decisions wait for ``min_background_m`` with a line in use: over a shorter history
the spread came out too small after the simulated run-in (``z`` up to 6 within 50 m of the
start).
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from .dsp import _fast_length
from .sleepers import SPACING_RANGE_M

# The weld detector's templates (analysis/defects.py DetectorParams.template_lengths_m): the
# welds and squats a void must not be taken for.
WELD_LENGTHS_M = (0.04, 0.06, 0.1, 0.2, 0.3, 0.45, 0.65, 0.9)
_SLOPE = np.array([0.5, 0.0, -0.5])      # central difference (per bin), as the weld detector's
COUNT_TIE = 0.9                          # fits within this of the best energy: the longest
HISTORY_STEP = 8                         # sigma_N from every 8th bin (a[h_N] is smooth over d_s)


@dataclass(frozen=True)
class VoidParams:
    """Void detector settings (module doc; units in the names)."""

    threshold_sigma: float = 6.0          # z of eq. (3)
    weld_ratio_min: float = 0.75          # E_V / E_W of eq. (3)
    weld_depth_max_m: float = 2e-3        # a dip deeper than this is no weld (eq. 3 waived)
    max_sleepers: int = 4                 # N = 1 .. this tried
    background_m: float = 50.0            # sigma_N over this much trailing track
    min_background_m: float = 50.0        # no decision before this much with a line in use
    block_m: float = 5.0                  # sigma_N updated every block
    exclusion_m: float = 3.0              # one void within this (a void rings 2-3 m)
    weld_lengths_m: Tuple[float, ...] = WELD_LENGTHS_M


@dataclass(frozen=True)
class VoidFound:
    """One void: the centre of its spans, the sleepers counted, ``D`` of eq. (1) (m), tests."""

    chainage_m: float
    sleepers: int
    depth_m: float
    spacing_m: float
    z: float                              # of eq. (3)
    weld_ratio: float                     # E_V / E_W of eq. (3)

    @property
    def length_m(self) -> float:
        """Return the voided sleepers' spans, ``N d_s``."""
        return self.sleepers * self.spacing_m


def void_shape(xi_m: np.ndarray, sleepers: int, spacing_m: float) -> np.ndarray:
    """Return ``w_N(xi)`` of eq. (1): 1 over the spans, raised-cosine edges ``d_s / 2`` long."""
    a = np.abs(np.asarray(xi_m, dtype=float))
    edge = 0.5 * spacing_m
    s = np.clip((a - (0.5 * sleepers * spacing_m - 0.5 * edge)) / edge, 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * s)


def span_averaged_shape(xi_m: np.ndarray, sleepers: int, spacing_m: float,
                        bin_m: float) -> np.ndarray:
    """Return ``h_N(xi)`` of eq. (2) on the grid ``xi_m`` (of ``bin_m``, centred, odd length)."""
    xi = np.asarray(xi_m, dtype=float)
    box = (np.abs(xi) <= 0.5 * sleepers * spacing_m + 1e-9).astype(float)
    m = max(1, int(round(spacing_m / bin_m)))
    hann = np.hanning(2 * m + 1)
    return np.convolve(box, hann / hann.sum(), mode='same')


def _slope_template(shape: np.ndarray) -> Tuple[np.ndarray, float]:
    """Return ``t[w]``, the slope of a dip ``-shape``, and its ``<t, t>``."""
    t = np.convolve(-shape, _SLOPE, mode='same')
    return t, float(np.dot(t, t))


def _mad(history: np.ndarray) -> np.ndarray:
    """Robust spread (1.4826 x median absolute deviation) along the last axis."""
    centred = history - np.median(history, axis=-1, keepdims=True)
    return 1.4826 * np.median(np.abs(centred), axis=-1)


class _Rows:
    """Per-bin rows from the detector's ``base`` on, grown in large steps (amortised)."""

    def __init__(self, rows: int):
        self.data = np.zeros((rows, 0))
        self.size = 0

    def append(self, block: np.ndarray) -> None:
        """Add ``block`` (rows, n) after the last bin."""
        n = block.shape[1]
        if self.size + n > self.data.shape[1]:
            grown = np.zeros((self.data.shape[0], max(self.size + n, 2 * self.size, 4096)))
            grown[:, :self.size] = self.data[:, :self.size]
            self.data = grown
        self.data[:, self.size:self.size + n] = block
        self.size += n

    def drop(self, count: int) -> None:
        """Forget the first ``count`` bins."""
        self.data = self.data[:, count:].copy()
        self.size -= count

    def __getitem__(self, key):
        """Index the rows held (``[row, bins]``)."""
        return self.data[:, :self.size][key]


def _best_fit(slope: np.ndarray, kernels, norms, reach: int) -> Tuple[np.ndarray, np.ndarray]:
    """Return ``a`` and the energy explained (dips only) of each kernel about the centre.

    Arrays (kernels, 2 reach + 1), at the slope's centre +-``reach`` bins; ``slope`` reaches
    the kernels' common half length further.
    """
    half = len(slope) // 2 - reach
    amplitude = np.empty((len(kernels), 2 * reach + 1))
    for k, t in enumerate(kernels):
        h = len(t) // 2
        amplitude[k] = np.correlate(slope[half - h:len(slope) - half + h], t,
                                    mode='valid') / norms[k]
    return amplitude, np.maximum(amplitude, 0.0) ** 2 * np.asarray(norms)[:, None]


class VoidDetector:
    """Streaming void detector for one rail (module doc); feed it the support stage's bins.

    :meth:`push` takes the bins with the sleeper line removed and the spacing in use at each
    (NaN: none), increasing chainage on the grid of ``bin_m`` (skipped bins allowed);
    :meth:`flush` ends the data. Both return the voids now decided.
    """

    def __init__(self, bin_m: float, params: Optional[VoidParams] = None,
                 longest_spacing_m: float = SPACING_RANGE_M[1]):
        p = self.params = params or VoidParams()
        if p.max_sleepers < 1:
            raise ValueError('max_sleepers must be at least 1')
        self.bin_m, self.longest_spacing_m = float(bin_m), float(longest_spacing_m)
        self.counts = tuple(range(1, p.max_sleepers + 1))
        # Every spacing's templates get the length of the longest's (eq. 2: N d / 2 + d):
        # one reach for all.
        self.half = int(np.ceil((0.5 * p.max_sleepers + 1.0) * longest_spacing_m / bin_m)) + 1
        self.reach = self.half + 1                     # + the slope's own bin
        self.welds = [_slope_template(self._weld(L)) for L in p.weld_lengths_m]
        self.weld_half = max(len(t) for t, _ in self.welds) // 2
        self.exclusion = int(round(p.exclusion_m / bin_m))
        self.block = max(1, int(round(p.block_m / bin_m)))
        self.background = int(round(p.background_m / bin_m))
        self.min_known = int(round(p.min_background_m / bin_m)) // HISTORY_STEP
        self.keep = max(self.background + self.block,
                        self.exclusion + 3 * self.reach + self.weld_half) + 2
        self._kernels: Dict[float, tuple] = {}
        self._spectra: Dict[tuple, np.ndarray] = {}    # the kernels' transforms per length
        self._block = (-1, None)               # the newest block's sigma_N
        self.x0: Optional[float] = None
        self.base = 0                          # global index of the buffers' first bin
        self.end = 0                           # one past the newest bin in (global)
        self.inputs = _Rows(2)                 # the bins (0 where skipped), the spacing in use
        self.stats = _Rows(2 * len(self.counts))   # a[h_N] of eq. (2) (NaN: no line), sigma_N
        self.computed = 0                      # global: a[h_N] known below
        self.decided = 0                       # global: bins below are decided
        self.last_void = -10 ** 9
        self.flushed = False

    @property
    def delay_m(self) -> float:
        """How far behind the newest bin a void is decided (m): exclusion and template reach."""
        return (self.exclusion + self.reach) * self.bin_m

    @property
    def final_m(self) -> float:
        """Chainage below which every void has been reported (-inf before any bin; +inf at end).

        A void is placed within one spacing of the bin that decides it.
        """
        if self.flushed:
            return np.inf
        if self.x0 is None:
            return -np.inf
        return self.x0 + self.decided * self.bin_m - self.longest_spacing_m

    def _weld(self, length_m: float) -> np.ndarray:
        """Return a weld's cos^2 dip of ``length_m`` on the grid (the weld detector's shape)."""
        half = int(np.ceil(length_m / (2 * self.bin_m)))
        xi = np.arange(-half, half + 1) * self.bin_m / length_m
        return np.where(np.abs(xi) < 0.5, np.cos(np.pi * xi) ** 2, 0.0)

    def _templates(self, spacing_m: float):
        """Return a spacing's slope templates: eq. (2)'s and eq. (1)'s, each with ``<t, t>``."""
        if spacing_m not in self._kernels:
            xi = np.arange(-self.half, self.half + 1) * self.bin_m
            averaged = [_slope_template(span_averaged_shape(xi, n, spacing_m, self.bin_m))
                        for n in self.counts]
            sharp = [_slope_template(void_shape(xi, n, spacing_m)) for n in self.counts]
            if len(self._kernels) > 16:
                self._kernels.clear()
            self._kernels[spacing_m] = tuple(([t for t, _ in pairs],
                                              np.array([norm for _, norm in pairs]))
                                             for pairs in (averaged, sharp))
        return self._kernels[spacing_m]

    # -- input ---------------------------------------------------------------------------------
    def push(self, chainage_m, roughness_m, spacing_m) -> List[VoidFound]:
        """Add bins (chainage, values, spacing in use; see the class doc); return new voids."""
        x = np.asarray(chainage_m, dtype=float)
        if not len(x):
            return []
        if self.x0 is None:
            self.x0 = float(x[0])
        index = np.rint((x - self.x0) / self.bin_m).astype(np.int64)
        if index[0] < self.end or np.any(np.diff(index) <= 0):
            raise ValueError('bins must come in increasing chainage, each once')
        count = int(index[-1]) + 1 - self.end
        values = np.zeros(count)
        spacing = np.full(count, np.nan)
        r = np.asarray(roughness_m, dtype=float)
        known = np.isfinite(r)
        values[index[known] - self.end] = r[known]
        spacing[index - self.end] = np.asarray(spacing_m, dtype=float)
        self.inputs.append(np.array([values, spacing]))
        self.end += count
        self._compute(self.end - self.reach)
        return self._decide(self.computed - self.exclusion)

    def flush(self) -> List[VoidFound]:
        """End of the data: decide every bin left (the bins end there: zeros beyond)."""
        found = []
        if self.x0 is not None:
            self._compute(self.end)
            found = self._decide(self.end)
        self.flushed = True
        return found

    # -- eq. (2) and its spread ----------------------------------------------------------------
    def _segment(self, lo: int, hi: int) -> np.ndarray:
        """Return the bins of global ``lo .. hi-1`` (zeros outside what is held)."""
        out = np.zeros(hi - lo)
        a, b = max(lo, self.base), min(hi, self.end)
        if b > a:
            out[a - lo:b - lo] = self.inputs[0, a - self.base:b - self.base]
        return out

    def _slope(self, lo: int, hi: int) -> np.ndarray:
        """Return the bins' slope at global ``lo .. hi-1``."""
        return np.convolve(self._segment(lo - 1, hi + 1), _SLOPE, mode='valid')

    def _compute(self, upto: int) -> None:
        """Eq. (2) and ``sigma_N`` for the bins from :attr:`computed` to ``upto``."""
        start = self.computed
        if upto <= start:
            return
        spacing = self.inputs[1, start - self.base:upto - self.base]
        amplitude = np.full((len(self.counts), upto - start), np.nan)
        key = np.where(np.isfinite(spacing), spacing, -1.0)    # a stretch without a line: one
        for run in np.split(np.arange(upto - start), np.flatnonzero(np.diff(key) != 0) + 1):
            d = spacing[run[0]]
            if not np.isfinite(d):
                continue
            lo, hi = start + run[0], start + run[-1] + 1
            kernels, norms = self._templates(float(d))[0]
            sums = self._correlate(self._slope(lo - self.half, hi + self.half), float(d), kernels)
            amplitude[:, run] = sums / norms[:, None]
        self.stats.append(np.concatenate([amplitude, np.zeros_like(amplitude)]))
        self.computed = upto
        self.stats.data[len(self.counts):, start - self.base:upto - self.base] = \
            self._spread(start, upto)

    def _correlate(self, slope: np.ndarray, spacing_m: float, kernels) -> np.ndarray:
        """Return ``<s, t>`` of each kernel at each bin ``slope`` reaches by ``half`` both ways.

        By FFT, the kernels' transforms kept per length (a live run repeats a few lengths).
        """
        n = len(slope)
        size = _fast_length(n)
        key = (spacing_m, size)
        if key not in self._spectra:
            if len(self._spectra) > 32:
                self._spectra.clear()
            self._spectra[key] = np.fft.rfft(np.array([k[::-1] for k in kernels]), size, axis=-1)
        full = np.fft.irfft(np.fft.rfft(slope, size) * self._spectra[key], size, axis=-1)
        # Circular: the wrap-around reaches only the first 2 half outputs, not the valid part.
        return full[:, 2 * self.half:n]

    def _spread(self, start: int, stop: int) -> np.ndarray:
        """``sigma_N`` of bins ``start .. stop-1``: per block, from the trailing background.

        Blocks start at multiples of ``block`` (global bins), and a block's spread uses every
        ``HISTORY_STEP``-th bin of the ``background`` before it: the same whatever the chunking.
        """
        first = start - start % self.block
        blocks = np.arange(first, stop, self.block)
        spreads = np.full((len(self.counts), len(blocks)), np.inf)
        steps = np.arange(-self.background, 0, HISTORY_STEP)
        for k, b in enumerate(blocks):
            if b == self._block[0]:
                spreads[:, k] = self._block[1]          # a block begun by the last push
                continue
            index = b + steps
            history = self.stats[:len(self.counts), index[index >= self.base] - self.base]
            history = history[:, np.isfinite(history[0])]     # a line in use there
            if history.shape[1] >= self.min_known:
                spreads[:, k] = _mad(history)
        self._block = (int(blocks[-1]), spreads[:, -1])
        sigma = np.repeat(spreads, self.block, axis=1)
        return sigma[:, start - first:stop - first]

    # -- decisions -----------------------------------------------------------------------------
    def _z(self, lo: int, hi: int) -> np.ndarray:
        """Return ``z = max_N z_N`` (eq. 3; -inf where no line) of bins ``lo .. hi-1``."""
        n = len(self.counts)
        a = self.stats[:n, lo - self.base:hi - self.base]
        with np.errstate(invalid='ignore', divide='ignore'):
            z = a / self.stats[n:, lo - self.base:hi - self.base]
        return np.where(np.isfinite(z), z, -np.inf).max(axis=0)

    def _decide(self, upto: int) -> List[VoidFound]:
        """Decide the bins from :attr:`decided` to ``upto`` (their neighbourhood computed)."""
        found = []
        if upto <= self.decided:
            return found
        lo = max(self.base, self.decided - self.exclusion)
        hi = min(self.computed, upto + self.exclusion)
        z = self._z(lo, hi)
        for i in np.flatnonzero(z[self.decided - lo:upto - lo] >= self.params.threshold_sigma):
            i += self.decided
            if i - self.last_void <= self.exclusion:
                continue
            a, b = max(lo, i - self.exclusion), min(hi, i + self.exclusion + 1)
            if i != a + int(np.argmax(z[a - lo:b - lo])):
                continue                         # a larger z nearby decides
            void = self._void(int(i), float(z[i - lo]))
            if void is not None:
                found.append(void)
                self.last_void = int(i)
        self.decided = upto
        self._forget()
        return found

    def _void(self, i: int, z: float) -> Optional[VoidFound]:
        """Return the void about candidate bin ``i`` (module doc, 2); None if it is a weld."""
        d = float(self.inputs[1, i - self.base])
        kernels, norms = self._templates(d)[1]
        near = int(np.ceil(d / self.bin_m))
        slope = self._slope(i - near - self.half, i + near + self.half + 1)
        amplitude, energy = _best_fit(slope, kernels, norms, near)
        best = energy.max(axis=1)
        if best.max() <= 0.0:
            return None
        # Of fits explaining nearly as much the longest: the wheel sinks late into a void
        # (its entry looks shorter), while the next sleeper lifts it sharply at the exit.
        k = int(np.flatnonzero(best >= COUNT_TIE * best.max())[-1])
        j = int(np.argmax(energy[k]))
        centre = i - near + int(j)
        extent = int(np.ceil((self.counts[k] + 1) * d / 2 / self.bin_m))
        weld_slope = self._slope(centre - extent - self.weld_half,
                                 centre + extent + self.weld_half + 1)
        weld = max(float(_best_fit(weld_slope, [t], [norm], extent)[1].max())
                   for t, norm in self.welds)
        ratio = float(energy[k, j] / weld) if weld > 0 else np.inf
        if ratio < self.params.weld_ratio_min and amplitude[k, j] <= self.params.weld_depth_max_m:
            return None
        return VoidFound(chainage_m=float(self.x0 + centre * self.bin_m),
                         sleepers=self.counts[k], depth_m=float(amplitude[k, j]), spacing_m=d,
                         z=z, weld_ratio=ratio)

    def _forget(self) -> None:
        """Drop what no later bin needs (bounded memory on long runs), in large steps."""
        cut = self.decided - self.keep - self.base
        if cut > 50_000:
            self.inputs.drop(cut)
            self.stats.drop(cut)
            self.base += cut


def detect_voids(chainage_m: np.ndarray, roughness_m: np.ndarray, spacing_m,
                 bin_m: float, params: Optional[VoidParams] = None) -> List[VoidFound]:
    """Find the voids of a whole stretch at once: the streaming detector fed in one piece.

    ``spacing_m``: the sleeper spacing in use, one per bin or one for all (NaN: none).
    """
    x = np.asarray(chainage_m, dtype=float)
    spacing = np.broadcast_to(np.asarray(spacing_m, dtype=float), x.shape)
    detector = VoidDetector(bin_m, params)
    return detector.push(x, roughness_m, spacing) + detector.flush()
