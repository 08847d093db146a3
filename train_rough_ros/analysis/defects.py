"""Isolated defects (welded joints, squats) on the fused, band-limited roughness of a rail.

Matched filtering, in two paths. For each template length ``L`` (a cos^2 dip,
``-cos^2(pi xi / L)``, passed through the profile's own band-pass) the least-squares
amplitude of the template at every bin is ``a_L(x) = <r, t_L>(x) / <t_L, t_L>`` (m; positive
for a dip) and its significance ``z_L(x) = |a_L(x)| / sigma_L``, ``sigma_L`` being a robust (MAD)
spread of ``a_L`` over the trailing ``background_m`` of track.

* welds (long, smooth; ``L >= weld_min_length_m``), threshold ``weld_threshold_sigma`` on the
  slope (below), ``weld_profile_threshold_sigma`` on the profile itself;
* squats and other short impacts (``L <= squat_max_length_m``), threshold
  ``squat_threshold_sigma``.

Both detect on the profile's slope (first difference, for profile and templates alike): the
random roughness falls steeply toward short wavelengths, so the slope whitens it. On the
``many_defects`` scenario this lifts the welds' significance from 2-9 to 3-23 at an unchanged
background maximum (4.4 over 2 km of rail), and the squats' from ~7 to 20-40. A weld's depth
and length come from the slope templates too (the best linear estimate where the background is
white); a squat's from the short templates on the profile itself.

Where the rail changes character (smooth to rough after a station or a freshly ground
section), the trailing window holds the old rail: each block's spread is also measured on the
``lead_m`` of track ahead of it (from ``LEAD_GUARD_M`` past the block, so that the block's own
defect stays out), and where the lead's spread exceeds the trailing one by more than
``change_ratio`` the lead's holds. Elsewhere the trailing spread is kept as it was (rough to
smooth: the trailing spread is the larger and stays). On ``smooth_start_ground`` (60 m smooth
start, a ground section 200 m long) this took the false alarms from 11 to 1 at unchanged
recall on ``default``, ``many_defects``, ``fast``, ``variable_speed`` (docs/alerts_results.md);
the look-ahead adds a block, the guard and the lead to the delay. Warm-up: no decision before
``min_background_m`` of known track lies in the trailing window, at the start and after a
stretch of unknown bins (NaN or flagged invalid: ``push(..., valid=)``), which the background
never learns and no alert comes from.

A defect is declared where a path's ``max_L z_L`` exceeds its threshold, the amplitude on the
profile exceeds ``min_depth_m`` and ``z / threshold`` is the largest within ``exclusion_m``
(over both paths); the best template gives length and depth. The detector is causal: a bin's
decision needs the profile up to the longest template's half-length plus ``exclusion_m``
ahead (:attr:`DefectDetector.delay_m`, the lead included) and, for the background, the past
and the lead, whose spread is taken in blocks on the grid (not per push), so the live node
and offline processing, fed the same bins in whatever chunks, find the same defects with the
same scores. Every defect below
:attr:`DefectDetector.final_m` has been reported (what the section spectra wait for). Kinds:
``squat`` (short path, a dip), ``weld`` (long path, a dip or a peak), else ``unknown``; and
``void``, voided sleepers, which :mod:`train_rough_ros.pipeline.support` finds
(:mod:`train_rough_ros.estimation.voids`) and hands out in the same :class:`Defect`, with the
sleepers counted in ``sleepers`` (0 for the other kinds).

A rise the weld path fits shorter than ``weld_min_rise_length_m`` is a wheel's flight, not a
weld: the estimate reads a wheel lifting off the rail as the rail rising (30 m/s on rigid
track: every false alarm of ``wheels_fast``, ``wheels_4sensors_fast``, ``fast_rigid_track``
and ``study_layout_fast``, 13 over 6 km of rail). It is reported only as the squat whose
impact threw the wheel, where the squat path holds a dip of ``RISE_SQUAT_FRACTION`` of its
threshold just before it; a squat the wheels fly over without such a dip is not found.

:func:`detector_params_from_dict` validates settings from a parameter file (``detector:``);
:func:`read_defects_csv` reads ``defects.csv`` back. Scoring against a simulator's truth is
:mod:`train_rough_ros.evaluation`'s.
"""
from dataclasses import dataclass, fields, replace
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..checks import check_keys, check_number, fail
from ..estimation.dsp import fft_convolve_many
from ..io.csvio import read_rows


@dataclass(frozen=True)
class DetectorParams:
    """Detector settings (units in the names)."""

    template_lengths_m: Sequence[float] = (0.04, 0.06, 0.1, 0.2, 0.3, 0.45, 0.65, 0.9)
    weld_threshold_sigma: float = 5.2
    # The weld path's profile (unwhitened) templates: their background is the long wavelengths,
    # few independent values per window, so their spread is noisier and their tail heavier.
    # At 5.2 they gave 2 of the 3 false alarms over 6 km of defect-free rail (long_no_defects)
    # and no counted weld of default, many_defects, fast, variable_speed needs them.
    weld_profile_threshold_sigma: float = 5.6
    squat_threshold_sigma: float = 15.0
    min_depth_m: float = 0.05e-3
    background_m: float = 30.0
    min_background_m: float = 30.0   # no decision before this much track has been seen
    exclusion_m: float = 3.0
    squat_max_length_m: float = 0.1
    weld_min_length_m: float = 0.2
    severe_depth_m: float = 0.5e-3
    block_m: float = 5.0             # the background spread is updated every block
    # The background's lead: measured also this far ahead of each block (0: trailing only),
    # and where the two sides disagree by more than change_ratio, the larger one holds.
    lead_m: float = 30.0
    change_ratio: float = 1.6        # lead / trailing spread above which the lead holds
    # A dip the long templates measure this deep (and at least half as deep as the short
    # ones do) is a weld even where the squat path fires: at speed a deep weld's edges
    # excite the short templates too (30 m/s: a 0.4 mm weld was reported as a 0.8 mm squat;
    # real squats measured at most 0.18 mm on the long templates).
    weld_over_squat_depth_m: float = 0.25e-3
    # A rise the weld path fits shorter than this is no alert (0: every rise is one). At
    # 30 m/s on rigid track the wheels leave the rail 0.5 % of the time (wheels_fast), in
    # trains of flights ~0.2 m apart, and the estimate reads a wheel lifting off as the rail
    # rising: every false alarm of wheels_fast and wheels_4sensors_fast (9 over 4 runs) was
    # such a rise on the shortest weld template (0.2 m), z 5.6-8.4, falling to <= 0.77 of it
    # at 0.3 m; no counted weld of the benches was a rise shorter than 0.65 m.
    weld_min_rise_length_m: float = 0.25


@dataclass
class Defect:
    """One detection: chainage (m), rail, kind, depth (m, positive), length (m), score.

    How far it stood above its background: ``significance`` = ``z`` (template amplitude over
    the background's robust spread, module docstring), against the alert's ``threshold``
    (``score`` = ``min(1, z / (2 threshold))``); ``background_m`` the background's spread as a
    depth (``depth_m / z``). NaN for detections read from a file without them, and voids.
    """

    chainage_m: float
    rail: str
    kind: str
    depth_m: float
    length_m: float
    score: float
    peak: bool = False
    severe: bool = False           # depth >= severe_depth_m: an error, not a warning
    sleepers: int = 0              # a void's voided sleepers (0: not a void)
    significance: float = float('nan')
    threshold: float = float('nan')
    background_m: float = float('nan')


_SLOPE = np.array([0.5, 0.0, -0.5])      # central difference (per bin)
SQUAT_BACK_M = 0.2         # a squat is placed up to this far before the bin that decides it
WELD_REACH_M = 0.5         # a weld-deep dip is looked for this far either side of a squat
BRIDGE_HALF_WIDTH_M = 1.0  # a defect's zone (bridged in the spectra): max(this, its length)
# A short rise (a wheel's flight) after a dip this near the squat threshold is that squat's.
# Measured, squat-path z of the deepest dip in the SQUAT_BACK_M before each short rise: true
# squats 12.2-13.4 of 15 (wheel_flats, a 1 mm squat on a rail a flat hammers; the 0.6 mm one
# of study_layout_fast at 30 m/s); the flights of the random roughness at 30 m/s on rigid
# track (wheels_fast, wheels_4sensors_fast, fast_rigid_track, study_layout_fast) <= 9.7, a
# flat's strikes <= 10.9 (alerts there are withheld by the pipeline anyway).
RISE_SQUAT_FRACTION = 0.75


def _template(length: float, bin_m: float, taps: np.ndarray, slope: bool) -> np.ndarray:
    half = int(np.ceil(length / (2 * bin_m)))
    xi = np.arange(-half, half + 1) * bin_m / length
    dip = -np.where(np.abs(xi) < 0.5, np.cos(np.pi * xi) ** 2, 0.0)
    shaped = np.convolve(dip, taps, mode='full')              # the profile's band-pass too
    if slope:
        shaped = np.convolve(shaped, _SLOPE, mode='full')
    # The band-pass's far tails carry nothing (-60 dB): trim them, symmetrically, to keep
    # the detector's delay short.
    keep = np.flatnonzero(np.abs(shaped) > 2e-3 * np.abs(shaped).max())
    cut = min(keep[0], len(shaped) - 1 - keep[-1])
    shaped = shaped[cut:len(shaped) - cut]
    return shaped / np.dot(shaped, shaped)                    # a = <r, t> / <t, t>


def _mad(history: np.ndarray) -> np.ndarray:
    """Robust spread (1.4826 x median absolute deviation) along the last axis."""
    centred = history - np.median(history, axis=-1, keepdims=True)
    return 1.4826 * np.median(np.abs(centred), axis=-1)


STRIDE = 4                 # neighbouring bins are strongly correlated: every 4th is as good
LEAD_GUARD_M = 1.0         # the lead window starts this far past its block (its own defect)


class _Path:
    """Matched filters of one path: amplitudes and their robust spread, block by block.

    Each block of ``block_m`` (aligned on the global grid) gets one spread per template from
    the amplitudes known in its windows: the trailing ``background_m`` before the block and,
    with ``lead_m > 0``, the lead ``lead_m`` starting ``LEAD_GUARD_M`` past its end (module
    docstring: how the two are combined). A block's spread is final once its lead has been
    seen, so a bin's significance does not depend on how the bins were chunked.
    """

    def __init__(self, lengths, bin_m, taps, slope, params: DetectorParams,
                 spread: bool = True):
        self.lengths = list(lengths)
        self.spread = spread              # False: amplitudes only (no significance needed)
        self.kernels = [_template(L, bin_m, taps, slope) for L in self.lengths]
        self.half = max(len(k) for k in self.kernels) // 2
        self.reach = self.half + (1 if slope else 0)   # profile bins one amplitude depends on
        self.block = int(round(params.block_m / bin_m))
        self.background = int(round(params.background_m / bin_m))
        self.min_background = int(round(params.min_background_m / bin_m))
        self.lead = int(round(params.lead_m / bin_m))
        self.guard = int(round(LEAD_GUARD_M / bin_m)) if self.lead else 0
        self.change_ratio = params.change_ratio
        self.amplitude = np.zeros((len(self.kernels), 0))   # bins offset, offset + 1, ...
        self.known = np.zeros(0, dtype=bool)                # amplitude from known bins only
        self.sigma_blocks = np.zeros((len(self.kernels), 0))  # per global block
        self.offset = 0
        self.norms = np.array([np.dot(k, k) for k in self.kernels])

    @property
    def end(self) -> int:
        """Global index one past the last bin with an amplitude."""
        return self.offset + self.amplitude.shape[1]

    @property
    def lookahead(self) -> int:
        """Bins past a block's end its spread needs (0: the trailing window only)."""
        return self.block + self.guard + self.lead if self.lead else 0

    def extend(self, segment: np.ndarray, pad: int, count: int,
               known: Optional[np.ndarray] = None) -> None:
        """Amplitudes of ``count`` new bins; ``segment`` holds them with ``pad`` either side.

        ``known`` (segment-aligned, or None: all known): the bins that are data; an amplitude
        whose template reaches an unknown bin is unknown (no alert, not in the background).
        """
        new = [a[pad:pad + count] for a in
               fft_convolve_many(segment, [k[::-1] for k in self.kernels], mode='same')]
        self.amplitude = np.concatenate([self.amplitude, np.array(new)], axis=1)
        if known is None or known.all():
            ok = np.ones(count, dtype=bool)
        else:
            bad = np.concatenate([[0], np.cumsum(~known)])
            j = np.arange(pad, pad + count)
            lo = np.maximum(j - self.reach, 0)
            hi = np.minimum(j + self.reach + 1, len(known))
            ok = bad[hi] == bad[lo]
        self.known = np.concatenate([self.known, ok])

    def ready(self, final: bool) -> int:
        """Compute the spreads now possible; return the global bin up to which they are known."""
        if not self.spread:
            return self.end
        done = self.sigma_blocks.shape[1]
        if final:
            last = -(-self.end // self.block)             # every block with a bin
        else:
            # A block is ready once its lead has been seen (without a lead: at its first bin).
            last = max(done, (self.end - self.lookahead) // self.block + 1 if self.lead
                       else -(-self.end // self.block))
        if last > done:
            blocks = np.arange(done, last) * self.block
            self.sigma_blocks = np.concatenate([self.sigma_blocks, self._spreads(blocks)],
                                               axis=1)
        return self.end if final else min(self.end, last * self.block)

    def _window(self, lo: int, hi: int):
        """Known amplitudes (every ``STRIDE``-th bin) of global ``lo .. hi-1``; their count."""
        lo, hi = max(lo, self.offset), min(hi, self.end)
        if hi <= lo:
            return self.amplitude[:, :0], 0
        index = np.arange(lo, hi, STRIDE) - self.offset
        known = self.known[index]
        values = self.amplitude[:, index] if known.all() else self.amplitude[:, index[known]]
        return values, int(np.count_nonzero(self.known[lo - self.offset:hi - self.offset]))

    def _spreads(self, blocks: np.ndarray) -> np.ndarray:
        """One spread per template for each block start in ``blocks`` (global bins)."""
        spreads = np.full((len(self.kernels), len(blocks)), np.inf)  # too little background
        lo = max(0, int(blocks[0]) - self.background - self.offset)
        hi = min(int(blocks[-1]) + self.lookahead, self.end) - self.offset
        # The common case, every bin of a block's windows known, the windows whole:
        # same-length windows, one median per group of blocks (groups stay in cache); the
        # rest one by one (an unknown bin slows only the blocks whose windows hold it).
        fast = (blocks >= self.background) & (blocks + self.lookahead <= self.end)
        unknown = np.concatenate([[0], np.cumsum(~self.known[lo:hi])])
        first = np.clip(blocks - self.background - self.offset - lo, 0, hi - lo)
        last = np.clip(blocks + self.lookahead - self.offset - lo, 0, hi - lo)
        fast &= unknown[last] == unknown[first]
        steps = np.arange(0, self.background, STRIDE)
        ahead = np.arange(0, self.lead, STRIDE) + self.block + self.guard
        ready = np.flatnonzero(fast)
        for group in np.array_split(ready, max(1, len(ready) // 16)) if len(ready) else []:
            index = blocks[group, None] - self.background - self.offset + steps
            sigma = _mad(self.amplitude[:, index])
            if self.lead:
                lead = _mad(self.amplitude[:, blocks[group, None] - self.offset + ahead])
                sigma = self._combined(sigma, lead)
            spreads[:, group] = sigma
        for b in np.flatnonzero(~fast & (blocks >= self.min_background)):
            spreads[:, b] = self._spread(int(blocks[b]))
        return spreads

    def _combined(self, sigma: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        """Return the trailing spread, or the lead's where it is ``change_ratio`` above.

        The sides agree: the trailing spread, as without a lead (pooling both sides would
        steady it but moves every significance: the weakest counted welds hang on it). The
        lead is more than ``change_ratio`` above: the rail changes character here and the
        larger holds (a bin just past a smooth-to-rough change is judged against the rough
        rail, not the smooth one the trailing window learnt). Below: rough to smooth, the
        trailing spread is the larger already.
        """
        return np.where(ahead > self.change_ratio * sigma, ahead, sigma)

    def _spread(self, start: int) -> np.ndarray:
        """Spread of the block starting at global bin ``start`` (class docstring)."""
        trailing, seen = self._window(start - self.background, start)
        if seen < self.min_background or trailing.shape[1] < 2:
            return np.full(len(self.kernels), np.inf)     # warm-up: no decision yet
        sigma = _mad(trailing)
        if not self.lead:
            return sigma
        first = start + self.block + self.guard
        lead, seen = self._window(first, first + self.lead)
        if seen < self.lead // 2 or lead.shape[1] < 2:
            return sigma                                  # the data end: trailing only
        return self._combined(sigma, _mad(lead))

    def forget_before(self, index: int) -> None:
        """Drop the bins before global ``index`` (bounded memory on long runs)."""
        cut = index - self.offset
        if cut > 0:
            self.amplitude = self.amplitude[:, cut:]
            self.known = self.known[cut:]
            self.offset = index

    def sigma(self, lo: int, hi: int) -> np.ndarray:
        """Spread of every template at global bins ``lo .. hi-1`` (their blocks')."""
        return self.sigma_blocks[:, np.arange(lo, hi) // self.block]

    def z_all(self, i: int) -> np.ndarray:
        """Significance of every template at global bin ``i`` (0 where unknown)."""
        if not self.known[i - self.offset]:
            return np.zeros(len(self.kernels))
        return np.abs(self.amplitude[:, i - self.offset]) / self.sigma(i, i + 1)[:, 0]

    def energy(self, i: int) -> np.ndarray:
        """Energy each template explains at bin ``i``: ``<r, t>^2 / <t, t> = a^2 <t, t>``."""
        return self.amplitude[:, i - self.offset] ** 2 / self.norms

    def a(self, k, i):
        """Amplitude of template(s) ``k`` at global bin(s) ``i``."""
        return self.amplitude[k, np.asarray(i) - self.offset]

    def z(self, lo: int, hi: int):
        """Best significance and its template index for bins ``lo .. hi-1`` (0: unknown)."""
        with np.errstate(divide='ignore', invalid='ignore'):
            z = np.abs(self.amplitude[:, lo - self.offset:hi - self.offset]) / self.sigma(lo, hi)
        z = np.where(np.isfinite(z) & self.known[lo - self.offset:hi - self.offset], z, 0.0)
        return z.max(axis=0), z.argmax(axis=0)


class DefectDetector:
    """Streaming two-path matched-filter detector for one rail; feed it finished bins."""

    def __init__(self, rail: str, bin_m: float, taps: np.ndarray,
                 params: Optional[DetectorParams] = None):
        self.rail, self.bin_m = rail, bin_m
        p = self.params = params or DetectorParams()
        lengths = list(p.template_lengths_m)
        long = [L for L in lengths if L >= p.weld_min_length_m]
        short = [L for L in lengths if L <= p.squat_max_length_m]
        self.weld = _Path(long, bin_m, taps, True, p)
        self.weld_depth = _Path(long, bin_m, taps, False, p)
        self.squat = _Path(short, bin_m, taps, True, p)
        # Squat depths are needed at detections only: those templates are applied there.
        self.depth_kernels = [_template(L, bin_m, taps, False) for L in short]
        self.paths = (self.weld, self.weld_depth, self.squat)
        self.half = max(path.half for path in self.paths) + 1
        self.exclusion = int(round(p.exclusion_m / bin_m))
        self.x0: Optional[float] = None          # chainage of global bin 0
        self.offset = 0                          # global index of the buffers' first bin
        self.profile = np.zeros(0)
        self.known = np.zeros(0, dtype=bool)     # per bin: finite and valid
        self.extended = 0                        # buffer-local: bins with amplitudes
        self.ratio_weld = np.zeros(0)            # z / threshold of each path, per bin
        self.ratio_squat = np.zeros(0)
        self.decided = 0                         # global: bins below are decided
        self.last_detection = -10 ** 9
        self.keep = (int(round(p.background_m / bin_m)) + 2 * self.half + 2 * self.exclusion
                     + int(round(0.5 / bin_m)) + self.weld.lookahead)
        self.batch = int(round(5.0 / bin_m))     # work in steps of >= 5 m: cheaper, same result
        self.flushed = False

    @property
    def delay_m(self) -> float:
        """How far behind the newest bin a decision can come (m): look-ahead plus batching.

        The look-ahead: the longest template's half-length, ``exclusion_m`` and, with a lead,
        a block, ``LEAD_GUARD_M`` and ``lead_m`` (the background ahead of a block).
        """
        return (self.half + self.exclusion + self.batch + self.weld.lookahead) * self.bin_m

    @property
    def final_m(self) -> float:
        """Chainage below which every defect has been reported (m; -inf before any decision).

        Bins below ``decided`` are decided, but a later decision places a squat up to
        ``SQUAT_BACK_M`` before its bin and a weld up to ``WELD_REACH_M`` either side of it.
        After :meth:`flush`, +inf.
        """
        if self.flushed:
            return np.inf
        if self.x0 is None:
            return -np.inf
        return self.x0 + self.decided * self.bin_m - max(SQUAT_BACK_M, WELD_REACH_M)

    def push(self, chainage_m: np.ndarray, roughness_m: np.ndarray,
             valid: Optional[np.ndarray] = None) -> List[Defect]:
        """Add finished bins (uniform grid, increasing); return the defects now decided.

        ``valid`` (optional, one bool per bin): bins flagged False are unknown, as NaN ones
        are: no alert comes from a template that reaches them, and they are not learnt into
        the background.
        """
        if not len(chainage_m):
            return []
        if self.x0 is None:
            self.x0 = float(chainage_m[0])
        roughness_m = np.asarray(roughness_m, dtype=float)
        known = np.isfinite(roughness_m)
        if valid is not None:
            known &= np.asarray(valid, dtype=bool)
        values = np.where(known, roughness_m, 0.0)
        self.profile = np.concatenate([self.profile, values])
        self.known = np.concatenate([self.known, known])
        if len(self.profile) - self.extended - self.half < self.batch:
            return []
        return self._decide(final=False)

    def flush(self) -> List[Defect]:
        """End of the data: decide the remaining bins (the profile ends there)."""
        found = self._decide(final=True)
        self.flushed = True
        return found

    def _decide(self, final: bool) -> List[Defect]:
        """Compute the new bins' significance and decide those far enough behind (local)."""
        self._extend(final)
        # Significance where every path's background is known (with a lead: seen ahead).
        ready = min(path.ready(final) for path in self.paths) - self.offset
        start = len(self.ratio_weld)
        if ready > start:
            p = self.params
            g0, g1 = self.offset + start, self.offset + ready
            weld = np.maximum(self.weld.z(g0, g1)[0] / p.weld_threshold_sigma,
                              self.weld_depth.z(g0, g1)[0] / p.weld_profile_threshold_sigma)
            squat = self.squat.z(g0, g1)[0] / p.squat_threshold_sigma
            self.ratio_weld = np.concatenate([self.ratio_weld, weld])
            self.ratio_squat = np.concatenate([self.ratio_squat, squat])
        local_last = len(self.ratio_weld) if final else len(self.ratio_weld) - self.exclusion
        last = self.offset + local_last
        found = self._candidates(last)
        self.decided = max(self.decided, last)
        self._forget()
        return found

    def _extend(self, final: bool) -> None:
        """Run the paths' templates over the bins new since the last call."""
        n = len(self.profile)                       # buffer-local indices in this block
        complete = n if final else n - self.half
        start = self.extended
        if complete > start:
            h = self.half
            lo, hi = max(start - h, 0), min(complete + h, n)
            before = h - (start - lo)
            segment = np.concatenate([np.zeros(before), self.profile[lo:hi],
                                      np.zeros(complete + h - hi)])
            # Beyond the data's ends the profile is taken as 0 and known (as it always was).
            known = np.concatenate([np.ones(before, dtype=bool), self.known[lo:hi],
                                    np.ones(complete + h - hi, dtype=bool)])
            slope = np.convolve(segment, _SLOPE, mode='same')
            count = complete - start
            self.weld.extend(slope, h, count, known)
            self.weld_depth.extend(segment, h, count, known)
            self.squat.extend(slope, h, count, known)
            self.extended = complete

    def _candidates(self, last: int) -> List[Defect]:
        """Decide the bins from ``decided`` up to ``last`` (global): the defects there."""
        found = []
        span = slice(self.decided - self.offset, max(self.decided, last) - self.offset)
        candidates = np.flatnonzero((self.ratio_squat[span] >= 1.0)
                                    | (self.ratio_weld[span] >= 1.0)) + self.decided
        for i in candidates:                    # global indices
            if i - self.last_detection <= self.exclusion:
                continue
            lo = max(self.offset, i - self.exclusion) - self.offset
            hi = i + self.exclusion + 1 - self.offset
            k = i - self.offset
            if self.ratio_squat[lo:hi].max() >= 1.0:
                # The long templates respond to an impact too: the squat wins.
                if self.ratio_squat[k] < self.ratio_squat[lo:hi].max():
                    continue
                defect = self._squat(i)
                weld_at = self._deep_long_dip(i, defect.depth_m)
                if weld_at is not None:
                    defect = self._weld(weld_at) or defect
            elif self.ratio_weld[k] >= 1.0 and self.ratio_weld[k] >= self.ratio_weld[lo:hi].max():
                defect = self._weld(i)
            else:
                continue
            if defect is not None:
                self.last_detection = i
                found.append(defect)
        return found

    def _forget(self) -> None:
        """Keep only what later decisions can look at: bounded memory on long runs."""
        surplus = len(self.ratio_weld) - self.keep
        if surplus < 4 * self.keep:
            return
        self.offset += surplus
        self.extended -= surplus
        self.profile, self.known = self.profile[surplus:], self.known[surplus:]
        self.ratio_weld, self.ratio_squat = self.ratio_weld[surplus:], self.ratio_squat[surplus:]
        for path in self.paths:
            path.forget_before(self.offset)

    def _weld(self, i: int) -> Optional[Defect]:
        p = self.params
        with np.errstate(divide='ignore', invalid='ignore'):
            z_all = np.maximum(self.weld.z_all(i), self.weld_depth.z_all(i))
        # All long templates fit a weld about equally well (z is flat in L); the length is
        # the one that explains most energy among those close to the best z. Both come from
        # the slope: there the random roughness is near white, so the least-squares amplitude
        # is close to the best linear estimate; fitted on the profile itself, the long
        # wavelengths of the background leak into it (weld depths +49 % at worst, now +26 %).
        energy = np.where(z_all >= 0.8 * z_all.max(), self.weld.energy(i), -1.0)
        k = int(np.argmax(energy))
        amplitude = float(self.weld.a(k, i))
        if abs(amplitude) < p.min_depth_m:
            return None
        if amplitude < 0 and self.weld.lengths[k] < p.weld_min_rise_length_m:
            return self._squat_before_rise(i)     # a wheel's flight, not a weld
        return self._make(i, 'weld', amplitude, self.weld.lengths[k], float(z_all.max()),
                          p.weld_threshold_sigma)

    def _squat_before_rise(self, i: int) -> Optional[Defect]:
        """Return the squat whose impact threw the wheel into the short rise at ``i``, or None.

        A rise shorter than ``weld_min_rise_length_m`` is a wheel's flight (DetectorParams).
        Where the squat path holds a dip of at least ``RISE_SQUAT_FRACTION`` of its threshold
        in the ``SQUAT_BACK_M`` before the rise, the flight is that squat's, which is then
        reported as a squat (its significance may lie below the squat threshold: the flight
        confirms it); else the flight's own (random roughness at speed), and no alert.
        """
        back = int(round(SQUAT_BACK_M / self.bin_m))
        first = max(self.offset, self.squat.offset, i - back)
        with np.errstate(divide='ignore', invalid='ignore'):
            dips = self.squat.amplitude[:, first - self.squat.offset:i + 1 - self.squat.offset] \
                / self.squat.sigma(first, i + 1)          # signed: positive for a dip
        known = self.squat.known[first - self.squat.offset:i + 1 - self.squat.offset]
        dips = np.where(np.isfinite(dips) & known, dips, 0.0).max(axis=0)
        j = int(np.argmax(dips))
        if dips[j] < RISE_SQUAT_FRACTION * self.params.squat_threshold_sigma:
            return None
        return self._squat(first + j)

    def _deep_long_dip(self, i: int, short_depth_m: float) -> Optional[int]:
        """Bin of a weld-deep dip on the long templates within 0.5 m of ``i``, or None."""
        reach = int(round(WELD_REACH_M / self.bin_m))
        lo = max(self.offset, i - reach)
        hi = min(i + reach + 1, self.offset + self.weld_depth.amplitude.shape[1])
        dips = self.weld_depth.amplitude[:, lo - self.offset:hi - self.offset].max(axis=0)
        j = int(np.argmax(dips))
        depth = float(dips[j])
        if depth >= self.params.weld_over_squat_depth_m and depth >= 0.5 * short_depth_m:
            return lo + j
        return None

    def _squat(self, i: int) -> Defect:
        p = self.params
        z, k = self.squat.z(i, i + 1)
        # The impact's ringing follows the squat: place and size it by the deepest dip the
        # short templates fit in the 0.2 m up to the detection.
        back = int(round(SQUAT_BACK_M / self.bin_m))
        first = max(self.offset, i - back)
        window = self._amplitudes(self.depth_kernels, first, i + 2)
        kk, j = np.unravel_index(int(np.argmax(window)), window.shape)
        amplitude = float(window[kk, j])
        if amplitude >= p.min_depth_m:
            return self._make(first + int(j), 'squat', amplitude,
                              self.squat.lengths[k[0]], float(z[0]), p.squat_threshold_sigma)
        here = float(self._amplitudes(self.depth_kernels, i, i + 1)[k[0], 0])
        return self._make(i, 'unknown', here,
                          self.squat.lengths[k[0]], float(z[0]), p.squat_threshold_sigma)

    def _amplitudes(self, kernels, lo: int, hi: int) -> np.ndarray:
        """Template amplitudes ``<r, t>`` at global bins ``lo .. hi-1`` (zeros past the ends)."""
        out = np.empty((len(kernels), hi - lo))
        for k, kernel in enumerate(kernels):
            h = len(kernel) // 2
            a, b = lo - h - self.offset, hi + h - self.offset
            segment = self.profile[max(a, 0):min(b, len(self.profile))]
            segment = np.concatenate([np.zeros(max(0, -a)), segment,
                                      np.zeros(max(0, b - len(self.profile)))])
            out[k] = np.correlate(segment, kernel, mode='valid')[:hi - lo]
        return out

    def _make(self, i: int, kind: str, amplitude: float, length: float, z: float,
              threshold: float) -> Defect:
        return Defect(chainage_m=float(self.x0 + i * self.bin_m), rail=self.rail, kind=kind,
                      depth_m=abs(amplitude), length_m=float(length),
                      score=float(min(1.0, 0.5 * z / threshold)),
                      peak=amplitude < 0, severe=abs(amplitude) >= self.params.severe_depth_m,
                      significance=float(z), threshold=float(threshold),
                      background_m=abs(amplitude) / z if z > 0 else float('nan'))


def detect(chainage_m: np.ndarray, roughness_m: np.ndarray, rail: str, taps: np.ndarray,
           params: Optional[DetectorParams] = None) -> List[Defect]:
    """Offline detection on a whole profile: the streaming detector fed in one piece."""
    bin_m = float(np.median(np.diff(chainage_m)))
    detector = DefectDetector(rail, bin_m, taps, params)
    return detector.push(chainage_m, roughness_m) + detector.flush()


def defect_zones(chainage_m: np.ndarray, defects: Sequence[Defect],
                 half_width_m: float = BRIDGE_HALF_WIDTH_M) -> np.ndarray:
    """Mark bins within ``max(half_width_m, length)`` of a defect (to bridge them).

    ``defects``: anything with ``chainage_m`` and ``length_m`` (detections or true defects).
    """
    x = np.asarray(chainage_m, dtype=float)
    mask = np.zeros(len(x), dtype=bool)
    ordered = len(x) < 2 or bool(np.all(np.diff(x) > 0))
    for d in defects:
        reach = max(half_width_m, d.length_m)
        # On a sorted grid only the bins near the defect are tested (an hour is 7.2 M
        # bins), with a margin so that the exact test below decides at the edges.
        lo, hi = ((np.searchsorted(x, d.chainage_m - reach - 1e-6),
                   np.searchsorted(x, d.chainage_m + reach + 1e-6, side='right'))
                  if ordered else (0, len(x)))
        mask[lo:hi] |= np.abs(x[lo:hi] - d.chainage_m) <= reach
    return mask


def bridge_reach_m(params: Optional[DetectorParams] = None) -> float:
    """How far a detection's zone can reach from its chainage (m): its length is a template's."""
    params = params or DetectorParams()
    return max(BRIDGE_HALF_WIDTH_M, max(params.template_lengths_m))


DEFECT_COLUMNS = ('chainage_m', 'rail', 'kind', 'depth_m', 'length_m', 'score')
VOID_COLUMNS = ('sleepers',)       # after DEFECT_COLUMNS: empty but for voids
BACKGROUND_COLUMNS = ('significance', 'threshold', 'background_m')   # empty for voids


def write_defects_csv(path, defects: Sequence[Defect]) -> None:
    """Write one row per detection: :data:`DEFECT_COLUMNS`, ``sleepers``, the background.

    ``sleepers``: a void's voided sleepers, empty for the other kinds; the last three: how
    far above its background the alert stood (:class:`Defect`), empty where unknown.
    """
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(','.join(DEFECT_COLUMNS + VOID_COLUMNS + BACKGROUND_COLUMNS) + '\n')
        for d in defects:
            sleepers = d.sleepers if d.kind == 'void' else ''
            background = ','.join('' if not np.isfinite(v) else f'{v:{form}}' for v, form in (
                (d.significance, '.2f'), (d.threshold, '.2f'), (d.background_m, '.3e')))
            stream.write(f'{d.chainage_m:.3f},{d.rail},{d.kind},{d.depth_m:.4e},'
                         f'{d.length_m:.3f},{d.score:.3f},{sleepers},{background}\n')


def read_defects_csv(path, severe_depth_m: float = DetectorParams.severe_depth_m) -> List[Defect]:
    """Read a ``defects.csv`` written by :func:`write_defects_csv` back into detections.

    ``peak`` is not in the file (False); ``severe`` is ``depth_m >= severe_depth_m``;
    ``sleepers`` 0 where empty or absent (a file written before voids were found).
    """
    numbers = ('chainage_m', 'depth_m', 'length_m', 'score')
    return [Defect(chainage_m=row['chainage_m'], rail=row['rail'], kind=row['kind'],
                   depth_m=row['depth_m'], length_m=row['length_m'], score=row['score'],
                   severe=row['depth_m'] >= severe_depth_m, sleepers=_sleepers(row, path),
                   **_background(row, path))
            for row in read_rows(path, required=DEFECT_COLUMNS, numeric=numbers)]


def _background(row, path) -> Dict[str, float]:
    """Return a row's background columns (NaN where empty or absent: older files, voids)."""
    out = {}
    for name in BACKGROUND_COLUMNS:
        text = (row.get(name) or '').strip()
        try:
            out[name] = float(text) if text else float('nan')
        except ValueError:
            fail(str(path), name, f'expected a number, got {text!r}')
    return out


def _sleepers(row, path) -> int:
    """Return a row's ``sleepers`` (0 where empty or absent); a bad cell is a ``UserError``."""
    text = row.get('sleepers') or ''
    if text.isdigit() or not text:
        return int(text or 0)
    fail(str(path), 'sleepers', f'expected a whole number of sleepers, got {text!r}')


def _check_lengths(value, source: str, key: str) -> Tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        fail(source, key, f'must be a list of lengths (m), got {value!r}')
    return tuple(check_number(v, key=f'{key}[{i}]', source=source, low=0.0, high=10.0,
                              low_open=True) for i, v in enumerate(value))


# name -> (low, high, low_open) of each number of DetectorParams (units in the names).
_RANGES = {
    'weld_threshold_sigma': (0.0, 1000.0, True), 'squat_threshold_sigma': (0.0, 1000.0, True),
    'weld_profile_threshold_sigma': (0.0, 1000.0, True),
    'min_depth_m': (0.0, 0.01, False), 'background_m': (0.0, 10000.0, True),
    'min_background_m': (0.0, 10000.0, True), 'exclusion_m': (0.0, 1000.0, False),
    'squat_max_length_m': (0.0, 10.0, True), 'weld_min_length_m': (0.0, 10.0, True),
    'severe_depth_m': (0.0, 0.01, True), 'block_m': (0.0, 1000.0, True),
    'weld_over_squat_depth_m': (0.0, 0.01, True), 'lead_m': (0.0, 10000.0, False),
    'change_ratio': (1.0, 100.0, True), 'weld_min_rise_length_m': (0.0, 10.0, False),
}


def detector_params_from_dict(data, source: str = '<memory>', section: str = 'detector',
                              base: Optional[DetectorParams] = None) -> DetectorParams:
    """Validate ``data`` (some of the detector's settings) on top of ``base`` (the defaults).

    Unknown keys, numbers out of range (depths in m: 0.05 is 5 cm, not 0.05 mm) and settings
    that leave a path without templates give a one-line ``UserError`` naming ``source`` and
    ``section.key``.
    """
    prefix = f'{section}.' if section else ''
    data = check_keys(data if data is not None else {}, allowed=[f.name for f in
                                                                 fields(DetectorParams)],
                      source=source, section=section, noun='setting')
    values = {}
    for name, value in data.items():
        if name == 'template_lengths_m':
            values[name] = _check_lengths(value, source, prefix + name)
        else:
            low, high, low_open = _RANGES[name]
            values[name] = check_number(value, key=prefix + name, source=source, low=low,
                                        high=high, low_open=low_open)
    params = replace(base or DetectorParams(), **values)
    lengths = params.template_lengths_m
    if not any(L >= params.weld_min_length_m for L in lengths):
        fail(source, prefix + 'template_lengths_m', 'none is >= weld_min_length_m '
             f'({params.weld_min_length_m:g} m): the weld path has no template')
    if not any(L <= params.squat_max_length_m for L in lengths):
        fail(source, prefix + 'template_lengths_m', 'none is <= squat_max_length_m '
             f'({params.squat_max_length_m:g} m): the squat path has no template')
    for short, long in (('min_background_m', 'background_m'), ('block_m', 'background_m')):
        if getattr(params, short) > getattr(params, long):
            fail(source, prefix + short, f'must be <= {long} ({getattr(params, long):g} m), '
                 f'got {getattr(params, short):g}')
    return params
