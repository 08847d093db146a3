"""From per-wheel roughness time series to fused, band-limited roughness per rail.

1. Each wheel's samples ``(x_jk, r_jk)`` (chainage, roughness) are interpolated linearly onto
   a uniform chainage grid (``bin_m``, default 1 cm); not across a gap longer than
   ``max_gap_m``.
2. The wheels on one rail run over the same profile: the fused raw value of a bin is the
   weighted mean of the wheels that have it, weights ``1 / var_j`` (the filter's input
   variance). A bin is final once every wheel on the rail is past it.
3. A linear-phase FIR band-pass (``longest_m`` .. ``shortest_m`` wavelength, Kaiser window)
   band-limits the fused profile to the identifiable band: it removes the random-walk drift at
   long wavelengths and what lies beyond ``2 v / fs`` at short ones. Its delay, half its
   length, is compensated exactly, and every output bin depends only on the raw bins within
   half a filter length, so chunked (live) and one-shot (offline) processing agree.
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .dsp import fft_convolve, firwin_bandpass
from ..model.vehicle import rail_of_wheel


@dataclass
class Bins:
    """Finished bins of one rail: chainage (m) and band-limited roughness (m)."""

    chainage_m: np.ndarray
    roughness_m: np.ndarray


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


class WheelGrid:
    """One wheel's samples interpolated onto the chainage grid, as they arrive."""

    def __init__(self, bin_m: float, origin_m: float, max_gap_m: float):
        self.bin_m, self.origin_m, self.max_gap_m = bin_m, origin_m, max_gap_m
        self.last_x: Optional[float] = None
        self.last_r = 0.0

    def add(self, x_m: np.ndarray, r_m: np.ndarray) -> Tuple[int, np.ndarray]:
        """Take samples (chainage increasing); return (first bin index, values) they complete."""
        keep = np.isfinite(x_m) & np.isfinite(r_m)
        x_m, r_m = x_m[keep], r_m[keep]
        if self.last_x is not None:
            x_m = np.concatenate([[self.last_x], x_m])
            r_m = np.concatenate([[self.last_r], r_m])
        if len(x_m) < 2:
            if len(x_m):
                self.last_x, self.last_r = float(x_m[-1]), float(r_m[-1])
            return 0, np.zeros(0)
        forward = np.concatenate([[True], np.diff(x_m) > 0])
        x_m, r_m = x_m[forward], r_m[forward]
        first = int(np.floor((x_m[0] - self.origin_m) / self.bin_m)) + 1
        last = int(np.floor((x_m[-1] - self.origin_m) / self.bin_m))
        self.last_x, self.last_r = float(x_m[-1]), float(r_m[-1])
        if last < first:
            return first, np.zeros(0)
        grid = self.origin_m + self.bin_m * np.arange(first, last + 1)
        values = np.interp(grid, x_m, r_m)
        # Bins strictly inside a sample interval longer than max_gap_m are not known (rare:
        # a wheel left out for a while); finding them this way costs nothing when there are none.
        wide = np.flatnonzero(np.diff(x_m) > self.max_gap_m)
        starts = np.searchsorted(grid, x_m[wide], side='right')
        stops = np.searchsorted(grid, x_m[wide + 1], side='left')
        for a, b in zip(starts, stops):
            values[a:b] = np.nan
        return first, values

    def break_gap(self) -> None:
        """Do not interpolate between what came before and what comes next."""
        self.last_x = None


class RailFuser:
    """Fuses the wheels of one rail and band-passes the result, bin by bin as they finish."""

    def __init__(self, wheels: Sequence[int], weights: Dict[int, float], bin_m: float,
                 origin_m: float, taps: np.ndarray):
        self.wheels = list(wheels)
        self.weights = weights
        self.bin_m, self.origin_m = bin_m, origin_m
        self.taps = taps
        self.half = len(taps) // 2
        self.base = None            # bin index of the first element of the buffers
        self.sum = np.zeros(0)
        self.weight = np.zeros(0)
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

    def add(self, wheel: int, first: int, values: np.ndarray) -> None:
        """Add one wheel's interpolated values for bins ``first, first + 1, ...``."""
        if not len(values):
            return
        self._grow(first, first + len(values))
        start = first - self.base
        if start < 0:
            values, start = values[-start:], 0
        valid = np.isfinite(values)
        w = self.weights[wheel]
        self.sum[start:start + len(values)] += np.where(valid, values, 0.0) * w
        self.weight[start:start + len(values)] += valid * w

    def advance(self, final_up_to: int, flush: bool = False) -> Tuple[np.ndarray, np.ndarray]:
        """Mark raw bins below ``final_up_to`` final; return (chainage_m, roughness_m) ready.

        Output bin ``i`` needs raw bins ``i - half .. i + half``; with ``flush`` the profile
        ends at ``final_up_to`` (zeros beyond, as in :func:`apply_bandpass`).
        """
        if self.base is None:
            return np.zeros(0), np.zeros(0)
        final_up_to = min(final_up_to, self.end)
        self.raw_final = max(self.raw_final, final_up_to)
        last_out = self.raw_final if flush else self.raw_final - self.half
        if last_out <= self.out_next:
            return np.zeros(0), np.zeros(0)
        lo = self.out_next - self.half
        hi = last_out + self.half
        raw = self._raw(lo, min(hi, self.raw_final))
        raw = np.concatenate([raw, np.zeros(hi - lo - len(raw))])
        valid = np.isfinite(raw)
        filtered = fft_convolve(np.where(valid, raw, 0.0), self.taps, mode='valid')
        filtered[~valid[self.half:len(raw) - self.half]] = np.nan
        index = np.arange(self.out_next, last_out)
        self.out_next = last_out
        self._trim(self.out_next - self.half)
        return self.origin_m + self.bin_m * index, filtered

    def _raw(self, lo: int, hi: int) -> np.ndarray:
        """Fused raw values of bins ``lo .. hi-1`` (NaN where no wheel, or before the base)."""
        out = np.full(hi - lo, np.nan)
        a, b = max(lo, self.base), min(hi, self.base + len(self.sum))
        if b > a:
            w = self.weight[a - self.base:b - self.base]
            with np.errstate(invalid='ignore', divide='ignore'):
                out[a - lo:b - lo] = np.where(w > 0, self.sum[a - self.base:b - self.base] / w,
                                              np.nan)
        return out

    def _trim(self, keep_from: int) -> None:
        cut = keep_from - self.base
        if cut > 100_000:        # trim in large steps: cheap, and bounded memory on long runs
            self.sum, self.weight = self.sum[cut:], self.weight[cut:]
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
    the offline refinement, so both bin alike.
    """

    def __init__(self, wheels: Sequence[int], offsets_m: Dict[int, float],
                 weights: Dict[int, float], bin_m: float, origin_m: float, max_gap_m: float,
                 taps: np.ndarray):
        self.wheels, self.offsets_m = list(wheels), offsets_m
        self.bin_m, self.origin_m = bin_m, origin_m
        self.rails = rails_of_wheels(self.wheels)
        self.grids = {w: WheelGrid(bin_m, origin_m, max_gap_m) for w in self.wheels}
        self.fusers = {rail: RailFuser(ws, weights, bin_m, origin_m, taps)
                       for rail, ws in self.rails.items()}

    def add(self, x_m: np.ndarray, r_m: np.ndarray, moving: np.ndarray) -> None:
        """Add samples: reference chainage (n,), inputs (n, wheels), moving mask (n,)."""
        for i, w in enumerate(self.wheels):
            fuser = self.fusers[rail_of_wheel(w)]
            for a, b in runs_of(moving):
                first, values = self.grids[w].add(x_m[a:b] + self.offsets_m[w], r_m[a:b, i])
                fuser.add(w, first, values)

    def advance(self, latest_x_m: float) -> Dict[str, Bins]:
        """Return the bins final once the reference point has reached ``latest_x_m``."""
        out = {}
        for rail, fuser in self.fusers.items():
            trailing = latest_x_m + min(self.offsets_m[w] for w in self.rails[rail])
            final_bin = int(np.floor((trailing - self.origin_m) / self.bin_m)) - 1
            x, values = fuser.advance(final_bin)
            if len(x):
                out[rail] = Bins(x, values)
        return out

    def flush(self) -> Dict[str, Bins]:
        """End of the data: every bin written is final; return what was still held."""
        out = {}
        for rail, fuser in self.fusers.items():
            final = fuser.end if fuser.end is not None else 0
            x, values = fuser.advance(final, flush=True)
            if len(x):
                out[rail] = Bins(x, values)
        return out

    def break_gap(self) -> None:
        """Do not interpolate any wheel across what comes next (a filter restart)."""
        for grid in self.grids.values():
            grid.break_gap()


def merge_bins(a: Dict[str, Bins], b: Dict[str, Bins]) -> Dict[str, Bins]:
    """Concatenate two sets of bins per rail (``b`` after ``a``)."""
    out = dict(a)
    for rail, bins in b.items():
        if rail in out:
            out[rail] = Bins(np.concatenate([out[rail].chainage_m, bins.chainage_m]),
                             np.concatenate([out[rail].roughness_m, bins.roughness_m]))
        else:
            out[rail] = bins
    return out
