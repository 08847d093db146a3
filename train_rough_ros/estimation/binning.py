"""From per-wheel roughness time series to fused, band-limited roughness per rail.

1. Each wheel's samples ``(x_jk, r_jk)`` (chainage, roughness) are interpolated linearly onto
   a uniform chainage grid (``bin_m``, default 1 cm) by Lanczos-3 interpolation in the sample
   index (:func:`interpolate_samples`: linear interpolation read the band's top ~1 dB low); not
   across a gap longer than ``max_gap_m``.
2. The wheels on one rail run over the same profile: the fused raw value of a bin is the
   weighted mean of the wheels that have it, weights ``1 / var_j`` (the filter's input
   variance). A bin is final once every wheel on the rail is past it.
3. A linear-phase FIR band-pass (``longest_m`` .. ``shortest_m`` wavelength, Kaiser window)
   band-limits the fused profile to the identifiable band: it removes the random-walk drift at
   long wavelengths and what lies beyond ``2 v / fs`` at short ones. Its delay, half its
   length, is compensated exactly, and every output bin depends only on the raw bins within
   half a filter length, so chunked (live) and one-shot (offline) processing agree.

Between 1 and 2, with ``circumference_m`` given, each wheel's bins pass its
:class:`~.wheels.WheelProfileTracker`: what repeats every revolution of that wheel is its own
out-of-roundness, not the rail's, and is taken out before the wheels are fused (issue #16).
A tracker holds its first ``warmup_m``; a rail's bins are final only once every wheel's
tracker has released them. Once a wheel's tracker has found a flat, that wheel's bins at the
flat's strikes go to the fuser NaN (the rail there is its other wheels'), where the rail has
another instrumented wheel.
"""
from dataclasses import dataclass, replace
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .dsp import fft_convolve, firwin_bandpass
from ..jit import njit
from . import quality
from .wheels import WheelEstimate, WheelParams, WheelProfileTracker
from ..model.vehicle import rail_of_wheel


@dataclass
class Bins:
    """Finished bins of one rail: chainage (m), band-limited roughness (m), and per bin.

    ``flags`` (uint8, :mod:`.quality`: 0 where the estimate holds) and ``std_m`` (the
    roughness's standard deviation, m) where the producer gives them, else None.
    """

    chainage_m: np.ndarray
    roughness_m: np.ndarray
    flags: Optional[np.ndarray] = None
    std_m: Optional[np.ndarray] = None

    @property
    def valid(self) -> np.ndarray:
        """Whether each bin holds (its flags 0 and its value finite)."""
        finite = np.isfinite(self.roughness_m)
        return finite if self.flags is None else finite & (self.flags == 0)

    def take(self, index) -> 'Bins':
        """Return the bins at ``index`` (a slice, indices or a mask), every field alike."""
        return Bins(*[None if a is None else a[index] for a in
                      (self.chainage_m, self.roughness_m, self.flags, self.std_m)])


def bandpass_taps(bin_m: float, longest_m: float, shortest_m: float,
                  length_m: Optional[float] = None) -> np.ndarray:
    """Linear-phase FIR band-pass taps on a grid of ``bin_m`` (odd length, unit pass gain)."""
    if not 2 * bin_m < shortest_m < longest_m:
        raise ValueError('need 2 * bin_m < shortest_m < longest_m')
    length_m = length_m or 3.0 * longest_m
    n = int(round(length_m / bin_m)) | 1
    return firwin_bandpass(n, 1.0 / longest_m, 1.0 / shortest_m, 1.0 / bin_m, beta=6.0)


def apply_bandpass(profile_m: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """Zero-phase band-pass of a profile, or of each row of a 2-D array of profiles.

    NaNs count as zeros and stay NaN.
    """
    half = len(taps) // 2
    valid = np.isfinite(profile_m)
    pad = np.zeros(profile_m.shape[:-1] + (half,))
    padded = np.concatenate([pad, np.where(valid, profile_m, 0.0), pad], axis=-1)
    out = fft_convolve(padded, taps, mode='valid')
    return np.where(valid, out, np.nan)


# Samples each side of a bin's interval that its interpolation reads (Lanczos-3: 6 taps).
INTERP_HALF = 3
# A stencil whose sample spacings differ more than this from its own interval's (a left-out
# sample bridged inside it) falls back to linear interpolation.
REGULAR_SPACING = 0.25


def interpolation_power(cycles_per_sample: np.ndarray) -> np.ndarray:
    """Power response of the Lanczos-3 interpolation, averaged over the bins' phase.

    The kernel ``sinc(d) sinc(d / 3)`` has the transform ``K(nu)``, a trapezoid: 1 up to
    ``nu = 1/3`` cycle per sample, ``2 - 3 nu`` to 0 at ``2/3``; a bin at a random phase
    between samples takes ``sum_m |K(nu + m)|^2`` (the images included), which for
    ``0 <= nu <= 1/2`` is ``K(nu)^2 + K(1 - nu)^2``. (Linear interpolation's is
    ``(2 + cos 2 pi nu) / 3``.)
    """
    nu = np.abs(np.asarray(cycles_per_sample, dtype=float))
    main = np.clip(2.0 - 3.0 * nu, 0.0, 1.0)
    image = np.clip(2.0 - 3.0 * np.abs(1.0 - nu), 0.0, 1.0)
    return main ** 2 + image ** 2


def interpolate_samples(grid: np.ndarray, x_m: np.ndarray, r_m: np.ndarray,
                        lanczos: bool = True, flags: Optional[np.ndarray] = None,
                        gaps: Optional[np.ndarray] = None, max_gap_m: float = np.inf):
    """Values (and flags) at ``grid`` (increasing) of samples ``(x_m, r_m)`` (increasing).

    Lanczos-3 where a bin's six samples exist and are evenly spaced (within
    ``REGULAR_SPACING`` of its own interval): a point at ``x_{i-1} + t dx`` takes samples
    ``i-3 .. i+2`` with the weights ``L(d) = sinc(d) sinc(d / 3)``, ``d = t - k`` the distance
    in samples, normalised to sum 1 (a constant stays exact). The samples are uniform in time,
    so their fractional index is the interval fraction ``t`` (chainage is locally linear in
    time). Linear elsewhere (the ends, a bridged sample; everywhere without ``lanczos``); NaN
    strictly inside a sample interval longer than ``max_gap_m``. A bin's flags: its two
    samples' ``flags`` and the second's ``gaps`` (:class:`WheelGrid`). ``grid`` within
    ``x_m``'s range. Returns (values, flags).

    Linear interpolation, which this replaces, attenuates a band by ``(2 + cos wD) / 3`` in
    power averaged over the bins' phase (``D`` the sample spacing in chainage): -1.1 dB at
    10 cm and -1.8 dB at 7.9 cm at 20 m/s and 1 kHz, the band's top, and it showed as a
    -0.9..-1.4 dB bias there with the exact model on every scenario. Lanczos-3 stays within
    0.15 dB up to ``wD = 0.6 pi`` (the band edge is at ``0.64 pi``: :data:`~train_rough_ros.
    model.discretize.BAND_FRACTION_OF_FS`); its response: :func:`interpolation_power`.
    """
    n = len(x_m)
    flags = np.zeros(n, np.uint8) if flags is None else flags
    gaps = np.zeros(n, np.uint8) if gaps is None else gaps
    out = np.empty(len(grid))
    out_flags = np.empty(len(grid), np.uint8)
    _interpolate(np.ascontiguousarray(grid, dtype=np.float64),
                 np.ascontiguousarray(x_m, dtype=np.float64),
                 np.ascontiguousarray(r_m, dtype=np.float64),
                 np.ascontiguousarray(flags, dtype=np.uint8),
                 np.ascontiguousarray(gaps, dtype=np.uint8), lanczos, float(max_gap_m),
                 out, out_flags)
    return out, out_flags


@njit(cache=True, nogil=True)
def _interpolate(grid, x_m, r_m, flags, gaps, lanczos, max_gap_m, out, out_flags):
    """Run the loop of :func:`interpolate_samples` (one pass: both arrays increasing)."""
    n = len(x_m)
    half = INTERP_HALF
    i = 1
    for b in range(len(grid)):
        g = grid[b]
        while i < n - 1 and x_m[i] < g:
            i += 1
        out_flags[b] = flags[i - 1] | flags[i] | gaps[i]
        dx = x_m[i] - x_m[i - 1]
        if dx > max_gap_m and g < x_m[i]:
            out[b] = np.nan         # a wheel left out for a while (rare)
            continue
        t = (g - x_m[i - 1]) / dx
        regular = lanczos and i - half >= 0 and i + half - 1 <= n - 1
        if regular:
            for j in range(i - half, i + half - 1):
                if abs((x_m[j + 1] - x_m[j]) / dx - 1.0) > REGULAR_SPACING:
                    regular = False
                    break
        if not regular:
            out[b] = r_m[i - 1] + t * (r_m[i] - r_m[i - 1])
            continue
        total = 0.0
        norm = 0.0
        for k in range(-half + 1, half + 1):
            d = t - k
            w = 1.0 if d == 0.0 else (np.sin(np.pi * d) * np.sin(np.pi * d / half)
                                      / (np.pi * np.pi * d * d / half))
            total += w * r_m[i - 1 + k]
            norm += w
        out[b] = total / norm


class WheelGrid:
    """One wheel's samples interpolated onto the chainage grid, as they arrive.

    A bin reads the three samples each side of its interval (:func:`interpolate_samples`), so
    the bins of the last two intervals wait for the next samples (or :meth:`flush`); the
    last ``2 * INTERP_HALF - 1`` samples are kept for that, and the bins do not depend on
    how the samples were chunked. ``lanczos`` False: linear interpolation (the odometry
    scale's profiles, :mod:`.chainage`).
    """

    def __init__(self, bin_m: float, origin_m: float, max_gap_m: float, lanczos: bool = True):
        self.bin_m, self.origin_m, self.max_gap_m = bin_m, origin_m, max_gap_m
        self.lanczos = lanczos
        # Samples at the end whose intervals' bins wait: their stencil reaches past the data.
        self.hold = INTERP_HALF if lanczos else 1
        self.tail: Optional[Tuple[np.ndarray, ...]] = None   # (x, r, flags, gaps) kept
        self.next_bin: Optional[int] = None
        self.carry = 0              # flags of samples left out since the last one kept

    def add(self, x_m: np.ndarray, r_m: np.ndarray,
            flags: Optional[np.ndarray] = None) -> Tuple[int, np.ndarray, np.ndarray]:
        """Take samples (chainage increasing); return (first bin, values, flags) they complete.

        A sample with a NaN value is left out (the bins bridge it, or are NaN past
        ``max_gap_m``); its flags go to the bins between its kept neighbours
        (:func:`.quality.flags_of_gaps`). A bin's flags are those of the two samples it is
        interpolated from.
        """
        flags = np.zeros(len(x_m), np.uint8) if flags is None else flags
        finite_x = np.isfinite(x_m)
        x_m, r_m, flags = x_m[finite_x], r_m[finite_x], flags[finite_x]
        f, gaps, self.carry = quality.flags_of_gaps(r_m, flags, self.carry)
        keep = np.isfinite(r_m)
        x_m, r_m = x_m[keep], r_m[keep]
        if self.tail is not None:
            tx, tr, tf, tg = self.tail
            x_m, r_m = np.concatenate([tx, x_m]), np.concatenate([tr, r_m])
            f = np.concatenate([tf, f]).astype(np.uint8)
            gaps = np.concatenate([tg, gaps]).astype(np.uint8)
        if len(x_m) > 1 and not np.all(x_m[1:] > x_m[:-1]):
            forward = np.concatenate([[True], np.diff(x_m) > 0])
            x_m, r_m, f, gaps = x_m[forward], r_m[forward], f[forward], gaps[forward]
        return self._emit((x_m, r_m, f, gaps), len(x_m) - self.hold)

    def flush(self) -> Tuple[int, np.ndarray, np.ndarray]:
        """Return the bins still waiting for samples (the data end or break here)."""
        if self.tail is None:
            return 0, np.zeros(0), np.zeros(0, np.uint8)
        out = self._emit(self.tail, len(self.tail[0]) - 1)
        self.tail, self.next_bin = None, None
        return out

    def _emit(self, samples, last_sample: int) -> Tuple[int, np.ndarray, np.ndarray]:
        """Bins from :attr:`next_bin` up to sample ``last_sample``; keep the tail."""
        x_m, r_m, f, gaps = samples
        self.tail = tuple(a[-(2 * INTERP_HALF - 1):] for a in samples)
        empty = np.zeros(0), np.zeros(0, np.uint8)
        if len(x_m) < 2:
            return (self.next_bin or 0,) + empty
        if self.next_bin is None:
            self.next_bin = int(np.floor((x_m[0] - self.origin_m) / self.bin_m)) + 1
        first = self.next_bin
        last = int(np.floor((x_m[max(last_sample, 0)] - self.origin_m) / self.bin_m))
        if last_sample < 1 or last < first:
            return (first,) + empty
        self.next_bin = last + 1
        grid = self.origin_m + self.bin_m * np.arange(first, last + 1)
        values, bin_flags = interpolate_samples(grid, x_m, r_m, self.lanczos, f, gaps,
                                                self.max_gap_m)
        return first, values, bin_flags

    def break_gap(self) -> Tuple[int, np.ndarray, np.ndarray]:
        """Do not interpolate between what came before and what comes next.

        Returns the bins that were waiting (:meth:`flush`).
        """
        self.carry = 0
        return self.flush()


class RailFuser:
    """Fuses the wheels of one rail and band-passes the result, bin by bin as they finish."""

    def __init__(self, wheels: Sequence[int], weights: Dict[int, float], bin_m: float,
                 origin_m: float, taps: np.ndarray):
        self.wheels = list(wheels)
        self.weights = weights
        self.bin_m, self.origin_m = bin_m, origin_m
        self.taps = taps
        self.half = len(taps) // 2
        # A flight's and a gap's edge widen by these many bins (within the half length read).
        self.flight_bins = (min(self.half, int(round(quality.FLIGHT_LEAD_M / bin_m))),
                            min(self.half, int(round(quality.FLIGHT_MARGIN_M / bin_m))))
        self.edge_bins = int(round(quality.EDGE_FRACTION_OF_HALF * self.half))
        self.base = None            # bin index of the first element of the buffers
        self.sum = np.zeros(0)
        self.weight = np.zeros(0)
        self.flags_have = np.zeros(0, np.uint8)      # flags of the wheels giving a value
        self.flags_missing = np.zeros(0, np.uint8)   # flags of the wheels that did not
        self.raw_final = None       # bins below this index have all their wheels' data
        self.end = None             # one past the last bin any wheel has written
        self.out_next = None        # next bin index to output

    def _grow(self, first: int, stop: int) -> None:
        if self.base is None:
            self.base = first
            self.raw_final = first
            self.out_next = first
        if first < self.base:
            first = self.base
        self.end = stop if self.end is None else max(self.end, stop)
        need = stop - self.base
        if need > len(self.sum):
            # Grow by at least the current size: amortised O(1) per bin on long runs.
            extra = max(need - len(self.sum), len(self.sum), 1024)
            self.sum = np.concatenate([self.sum, np.zeros(extra)])
            self.weight = np.concatenate([self.weight, np.zeros(extra)])
            self.flags_have = np.concatenate([self.flags_have, np.zeros(extra, np.uint8)])
            self.flags_missing = np.concatenate([self.flags_missing,
                                                 np.zeros(extra, np.uint8)])

    def add(self, wheel: int, first: int, values: np.ndarray,
            flags: Optional[np.ndarray] = None) -> None:
        """Add one wheel's interpolated values (and flags) for bins ``first, first + 1, ...``."""
        if not len(values):
            return
        flags = np.zeros(len(values), np.uint8) if flags is None else flags
        self._grow(first, first + len(values))
        start = first - self.base
        if start < 0:
            values, flags, start = values[-start:], flags[-start:], 0
        valid = np.isfinite(values)
        w = self.weights[wheel]
        span = slice(start, start + len(values))
        self.sum[span] += np.where(valid, values, 0.0) * w
        self.weight[span] += valid * w
        self.flags_have[span] |= np.where(valid, flags, 0).astype(np.uint8)
        self.flags_missing[span] |= np.where(valid, 0, flags).astype(np.uint8)

    def advance(self, final_up_to: int, flush: bool = False) -> Bins:
        """Mark raw bins below ``final_up_to`` final; return the bins now ready.

        Output bin ``i`` needs raw bins ``i - half .. i + half``; with ``flush`` the profile
        ends at ``final_up_to`` (zeros beyond, as in :func:`apply_bandpass`). Its flags are
        its raw bin's, a flight's widened by ``flight_bins``, and :data:`quality.STARTUP`
        within ``edge_bins`` of a gap (:data:`quality.NO_DATA`: no wheel there, or beyond the
        ends), both within that read.
        """
        empty = Bins(np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))
        if self.base is None:
            return empty
        final_up_to = min(final_up_to, self.end)
        self.raw_final = max(self.raw_final, final_up_to)
        last_out = self.raw_final if flush else self.raw_final - self.half
        if last_out <= self.out_next:
            return empty
        lo = self.out_next - self.half
        hi = last_out + self.half
        raw, raw_flags = self._raw(lo, min(hi, self.raw_final))
        beyond = hi - lo - len(raw)
        raw = np.concatenate([raw, np.zeros(beyond)])
        raw_flags = np.concatenate([raw_flags, np.full(beyond, quality.NO_DATA, np.uint8)])
        valid = np.isfinite(raw)
        filtered = fft_convolve(np.where(valid, raw, 0.0), self.taps, mode='valid')
        filtered[~valid[self.half:len(raw) - self.half]] = np.nan
        index = np.arange(self.out_next, last_out)
        self.out_next = last_out
        self._trim(self.out_next - self.half)
        return Bins(self.origin_m + self.bin_m * index, filtered,
                    self._widened(raw_flags)[self.half:len(raw) - self.half])

    def _widened(self, raw_flags: np.ndarray) -> np.ndarray:
        """Raw flags with a flight's and a gap's stretch widened (see :meth:`advance`)."""
        out = raw_flags.copy()
        flight = (raw_flags & quality.WHEEL_FLIGHT) != 0
        if flight.any():
            out[quality.dilate(flight, *self.flight_bins)] |= quality.WHEEL_FLIGHT
        gap = (raw_flags & quality.NO_DATA) != 0
        if gap.any():
            # Near a gap the band-pass reads zeros: the edge settles like a start-up.
            out[quality.dilate(gap, self.edge_bins, self.edge_bins) & ~gap] |= quality.STARTUP
        return out

    def _raw(self, lo: int, hi: int) -> Tuple[np.ndarray, np.ndarray]:
        """Fused raw values and flags of bins ``lo .. hi-1`` (NaN where no wheel).

        A bin's flags are those of the wheels that gave it its value; where none did (or
        before the base), those of the wheels that had none, and :data:`quality.NO_DATA`.
        """
        out = np.full(hi - lo, np.nan)
        flags = np.full(hi - lo, quality.NO_DATA, np.uint8)
        a, b = max(lo, self.base), min(hi, self.base + len(self.sum))
        if b > a:
            span = slice(a - self.base, b - self.base)
            w = self.weight[span]
            with np.errstate(invalid='ignore', divide='ignore'):
                out[a - lo:b - lo] = np.where(w > 0, self.sum[span] / w, np.nan)
            flags[a - lo:b - lo] = np.where(w > 0, self.flags_have[span],
                                            self.flags_missing[span] | quality.NO_DATA)
        return out, flags

    def _trim(self, keep_from: int) -> None:
        cut = keep_from - self.base
        if cut > 100_000:        # trim in large steps: cheap, and bounded memory on long runs
            self.sum, self.weight = self.sum[cut:], self.weight[cut:]
            self.flags_have, self.flags_missing = self.flags_have[cut:], self.flags_missing[cut:]
            self.base += cut


def rails_of_wheels(wheels: Sequence[int]) -> Dict[str, List[int]]:
    """Group input wheel indices (0..7, w1 left, w1 right, ...) by rail."""
    rails = {'left': [], 'right': []}
    for w in wheels:
        rails[rail_of_wheel(w)].append(w)
    return {rail: ws for rail, ws in rails.items() if ws}


def runs_of(mask: np.ndarray):
    """(start, stop) of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))


class ChainageBinner:
    """Steps 1-3 above for all wheels: samples at chainage in, fused band-limited bins out.

    ``add`` takes the samples of all input wheels at the reference chainage ``x`` (each wheel
    sits at ``x + offsets_m[w]``); ``advance`` returns, per rail, the bins that every wheel of
    the rail has passed (the trailing wheel decides), band-passed as soon as the filter's
    half length behind; ``flush`` ends the profile. The same binner serves the live pass and
    the offline refinement, so both bin alike. ``circumference_m`` (the vehicle file's
    nominal; None: no separation) starts a wheel tracker per wheel (module docstring).
    """

    def __init__(self, wheels: Sequence[int], offsets_m: Dict[int, float],
                 weights: Dict[int, float], bin_m: float, origin_m: float, max_gap_m: float,
                 taps: np.ndarray, circumference_m: Optional[float] = None,
                 wheel_params: Optional[WheelParams] = None):
        self.wheels, self.offsets_m = list(wheels), offsets_m
        self.bin_m, self.origin_m = bin_m, origin_m
        self.rails = rails_of_wheels(self.wheels)
        self.grids = {w: WheelGrid(bin_m, origin_m, max_gap_m) for w in self.wheels}
        # The grids hold their last samples' bins back (WheelGrid): a bin is final only up to
        # the reference chainage of the last sample whose bins every grid has given.
        self._recent_x_m = np.zeros(0)
        self.emitted_x_m = -np.inf
        self.fusers = {rail: RailFuser(ws, weights, bin_m, origin_m, taps)
                       for rail, ws in self.rails.items()}
        # A wheel's bins at its flats' strikes are left out only where the rail has another
        # wheel to give the rail there (estimation/wheel_flats.py).
        self.trackers = {} if circumference_m is None else {
            w: WheelProfileTracker(circumference_m, bin_m, origin_m, wheel_params,
                                   mask_strikes=len(self.rails[rail_of_wheel(w)]) > 1)
            for w in self.wheels}

    def add(self, x_m: np.ndarray, r_m: np.ndarray, moving: np.ndarray,
            flags: Optional[np.ndarray] = None) -> None:
        """Add samples: reference chainage (n,), inputs (n, wheels), moving mask (n,).

        ``flags`` (n, wheels) uint8 (:mod:`.quality`; None: all valid). Samples not moving
        are left out, their bins flagged :data:`quality.SPEED_BELOW_MINIMUM`.
        """
        slow = np.where(moving, 0, quality.SPEED_BELOW_MINIMUM).astype(np.uint8)
        self._recent_x_m = np.concatenate([self._recent_x_m, x_m[np.isfinite(x_m)]])[
            -INTERP_HALF:]
        if len(self._recent_x_m) == INTERP_HALF:
            self.emitted_x_m = float(self._recent_x_m[0])
        for i, w in enumerate(self.wheels):
            fuser = self.fusers[rail_of_wheel(w)]
            wheel_flags = slow if flags is None else flags[:, i] | slow
            first, values, bin_flags = self.grids[w].add(
                x_m + self.offsets_m[w], np.where(moving, r_m[:, i], np.nan), wheel_flags)
            if w in self.trackers and len(values):
                first, values, bin_flags = self.trackers[w].add(first, values, bin_flags)
            fuser.add(w, first, values, bin_flags)

    def advance(self, latest_x_m: float) -> Dict[str, Bins]:
        """Return the bins final once the reference point has reached ``latest_x_m``."""
        out = {}
        latest_x_m = min(latest_x_m, self.emitted_x_m)
        if not np.isfinite(latest_x_m):         # too few samples yet for any bin
            return out
        for rail, fuser in self.fusers.items():
            trailing = latest_x_m + min(self.offsets_m[w] for w in self.rails[rail])
            final_bin = int(np.floor((trailing - self.origin_m) / self.bin_m)) - 1
            for w in self.rails[rail]:
                released = self.trackers[w].released_up_to if w in self.trackers else None
                if released is not None:        # a wheel's tracker holds what it has not released
                    final_bin = min(final_bin, released)
            bins = fuser.advance(final_bin)
            if len(bins.chainage_m):
                out[rail] = bins
        return out

    def _flush_grids(self) -> None:
        """Hand the bins the grids still wait with to the trackers and fusers.

        Each grid starts afresh (:meth:`WheelGrid.break_gap`): at the end of the data as at a
        filter restart, nothing is interpolated across.
        """
        if len(self._recent_x_m):
            self.emitted_x_m = float(self._recent_x_m[-1])
        self._recent_x_m = np.zeros(0)
        for w, grid in self.grids.items():
            first, values, bin_flags = grid.break_gap()
            if w in self.trackers and len(values):
                first, values, bin_flags = self.trackers[w].add(first, values, bin_flags)
            self.fusers[rail_of_wheel(w)].add(w, first, values, bin_flags)

    def flush(self) -> Dict[str, Bins]:
        """End of the data: every bin written is final; return what was still held."""
        self._flush_grids()
        out = {}
        for w, tracker in self.trackers.items():
            first, values, flags = tracker.flush()
            self.fusers[rail_of_wheel(w)].add(w, first, values, flags)
        for rail, fuser in self.fusers.items():
            final = fuser.end if fuser.end is not None else 0
            bins = fuser.advance(final, flush=True)
            if len(bins.chainage_m):
                out[rail] = bins
        return out

    def break_gap(self) -> None:
        """Do not interpolate any wheel across what comes next (a filter restart).

        The wheel trackers go on: a wheel's phase is its chainage, continuous across a gap.
        The bins the grids were waiting with are handed on first.
        """
        self._flush_grids()

    def wheel_estimates(self) -> Dict[int, WheelEstimate]:
        """Each wheel's periodic part as learned so far (empty without separation)."""
        return {w: tracker.estimate() for w, tracker in self.trackers.items()}


def merge_bins(a: Dict[str, Bins], b: Dict[str, Bins]) -> Dict[str, Bins]:
    """Concatenate two sets of bins per rail (``b`` after ``a``)."""
    out = dict(a)
    for rail, bins in b.items():
        out[rail] = concatenate_bins([out[rail], bins]) if rail in out else bins
    return out


def concatenate_bins(parts: Sequence[Bins]) -> Bins:
    """Join consecutive bins; a field kept only if every part has it."""
    fields = []
    for name in ('chainage_m', 'roughness_m', 'flags', 'std_m'):
        arrays = [getattr(p, name) for p in parts]
        fields.append(None if any(a is None for a in arrays) else np.concatenate(arrays))
    return Bins(*fields)


class BinCarrier:
    """Keeps the bins' flags while a stage holds their values.

    A stage that takes bins and hands out (some of) them later with other values (the
    sleeper-line removal) passes only chainage and roughness; ``put`` the bins going in,
    ``attach`` the ones coming out to get their flags back, matched by chainage (the std
    comes after that stage, :mod:`~train_rough_ros.pipeline.uncertainty_stage`).
    """

    def __init__(self, bin_m: float):
        self.bin_m = bin_m
        self.chainage_m = np.zeros(0)
        self.flags = np.zeros(0, np.uint8)

    def put(self, bins: Bins) -> None:
        """Keep the flags of ``bins`` (increasing chainage, after those kept; None: valid)."""
        flags = np.zeros(len(bins.chainage_m), np.uint8) if bins.flags is None else bins.flags
        self.chainage_m = np.concatenate([self.chainage_m, bins.chainage_m])
        self.flags = np.concatenate([self.flags, flags])

    def attach(self, bins: Bins) -> Bins:
        """Return ``bins`` with the flags kept for their chainages; forget those before."""
        if not len(bins.chainage_m) or not len(self.chainage_m):
            return bins
        at = np.clip(np.searchsorted(self.chainage_m, bins.chainage_m - 0.5 * self.bin_m),
                     0, len(self.chainage_m) - 1)
        found = np.abs(self.chainage_m[at] - bins.chainage_m) < 0.5 * self.bin_m
        keep = int(at[-1]) + 1
        flags = np.where(found, self.flags[at], quality.NO_DATA).astype(np.uint8)
        self.chainage_m, self.flags = self.chainage_m[keep:], self.flags[keep:]
        return replace(bins, flags=flags)
