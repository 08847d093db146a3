"""Chainage from odometry, and the odometry scale calibrated from the wheelsets' delays.

Chainage of wheel ``j`` at time ``t``: ``x_j(t) = x_0 + d(t) / (1 + s) + o_j``, with ``d`` the
odometry distance (``pose.position.x``, or the integral of ``twist.linear.x``), ``s`` the
odometry's scale error (it reads ``1 + s`` times the true distance) and ``o_j`` the wheelset's
offset from the reference point.

Calibration: in uncorrected chainage ``X_j = x_0 + d + o_j`` a rail point ``x`` appears at
``X_j = (1 + s)(x - x_0) + x_0 - s o_j``: the profile seen by wheel ``j`` is shifted against
that of wheel ``k`` by ``tau_jk = s (o_k - o_j)``, so the lag of the cross-correlation peak of
two wheels on the same rail, ``r_j(X) ~ r_k(X - tau)``, gives ``s = tau / (o_k - o_j)``. All
pairs are combined by least squares (weights ``(o_k - o_j)^2``) over correlations summed over
the whole run, so the estimate sharpens with distance.
"""
from typing import Dict, List, Optional, Tuple

import numpy as np

from .binning import apply_bandpass, runs_of, WheelGrid


class OdometryBuffer:
    """Odometry samples received so far; distance interpolated at sample stamps."""

    def __init__(self, source: str = 'distance'):
        if source not in ('distance', 'speed'):
            raise ValueError(f"chainage source must be 'distance' or 'speed', got {source!r}")
        self.source = source
        self.t_s = np.zeros(0)
        self.d_m = np.zeros(0)
        self.v_mps = np.zeros(0)
        self.invalid = 0            # samples dropped for a NaN/inf field

    def push(self, t_s: np.ndarray, distance_m: np.ndarray, speed_mps: np.ndarray) -> int:
        """Append samples newer than the last one; returns how many were dropped as late.

        Samples with a NaN/inf stamp or speed (or distance, when the chainage comes from
        it) are dropped and counted in :attr:`invalid`; they do not move the late threshold.
        """
        t_s = np.asarray(t_s, dtype=float)
        distance_m, speed_mps = np.asarray(distance_m, float), np.asarray(speed_mps, float)
        valid = np.isfinite(t_s) & np.isfinite(speed_mps)
        if self.source == 'distance':
            valid &= np.isfinite(distance_m)
        self.invalid += int((~valid).sum())
        t_s, distance_m, speed_mps = t_s[valid], distance_m[valid], speed_mps[valid]
        last = self.t_s[-1] if len(self.t_s) else -np.inf
        running = np.maximum.accumulate(np.concatenate([[last], t_s]))[:-1]
        keep = t_s > running
        t_s, distance_m, speed_mps = t_s[keep], distance_m[keep], speed_mps[keep]
        if self.source == 'speed' and len(t_s):
            t_prev = self.t_s[-1] if len(self.t_s) else t_s[0]
            v_prev = self.v_mps[-1] if len(self.v_mps) else speed_mps[0]
            d_prev = self.d_m[-1] if len(self.d_m) else 0.0
            t_all = np.concatenate([[t_prev], t_s])
            v_all = np.concatenate([[v_prev], speed_mps])
            distance_m = d_prev + np.cumsum(0.5 * (v_all[1:] + v_all[:-1]) * np.diff(t_all))
        self.t_s = np.concatenate([self.t_s, t_s])
        self.d_m = np.concatenate([self.d_m, distance_m])
        self.v_mps = np.concatenate([self.v_mps, speed_mps])
        return int((~keep).sum())

    @property
    def latest_s(self) -> float:
        """Stamp of the newest odometry sample (-inf if none)."""
        return float(self.t_s[-1]) if len(self.t_s) else -np.inf

    def at(self, t_s: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Distance (m) and speed (m/s) at ``t_s``, linear in time between samples."""
        return np.interp(t_s, self.t_s, self.d_m), np.interp(t_s, self.t_s, self.v_mps)

    def forget_before(self, t_s: float) -> None:
        """Drop samples older than ``t_s`` but keep one before it for interpolation."""
        cut = max(0, int(np.searchsorted(self.t_s, t_s)) - 2)
        self.t_s, self.d_m, self.v_mps = self.t_s[cut:], self.d_m[cut:], self.v_mps[cut:]


class ScaleCalibrator:
    """Estimate the odometry scale error ``s`` from the lags between wheels on one rail.

    ``profiles`` are per-wheel roughness estimates on a common uncorrected-chainage grid of
    spacing ``dx_m`` (band-passed, NaN where unknown); :meth:`update` adds the cross-correlation
    of each pair over a new window to the running sums, :attr:`scale_error` is the estimate.
    """

    def __init__(self, offsets_m: Dict[int, float], rails: Dict[int, str], dx_m: float,
                 max_scale_error: float = 0.02):
        self.offsets = offsets_m
        self.dx = dx_m
        self.pairs: List[Tuple[int, int]] = [
            (j, k) for j in offsets_m for k in offsets_m
            if j < k and rails[j] == rails[k] and abs(offsets_m[j] - offsets_m[k]) > 1.0]
        span = max((abs(offsets_m[j] - offsets_m[k]) for j, k in self.pairs), default=0.0)
        self.max_lag = int(np.ceil(max_scale_error * span / dx_m)) + 2
        self.sums = {pair: np.zeros(2 * self.max_lag + 1) for pair in self.pairs}
        self.scale_error: Optional[float] = None

    def update(self, profiles: Dict[int, np.ndarray]) -> Optional[float]:
        """Add one window (same grid for all wheels) and re-estimate ``s``."""
        for pair in self.pairs:
            a, b = profiles.get(pair[0]), profiles.get(pair[1])
            if a is None or b is None:
                continue
            # Only whole windows: a gap's edges (a wheel left out, a filter restart) would
            # bias the lag, and each window counts with its normalised correlation, so that
            # no single window can outweigh the others.
            if not (np.isfinite(a).all() and np.isfinite(b).all()) or len(a) < 8 * self.max_lag:
                continue
            norm = np.sqrt(np.dot(a, a) * np.dot(b, b))
            if not norm > 0:
                continue
            # Lags -max_lag..max_lag only, c[l] = sum_i a[i + l] b[i] (zeros beyond the
            # window): direct, 3x cheaper than a full FFT correlation of the window.
            pad = np.zeros(self.max_lag)
            self.sums[pair] += np.correlate(np.concatenate([pad, a, pad]), b, 'valid') / norm
        return self._estimate()

    def _estimate(self) -> Optional[float]:
        numerator = denominator = 0.0
        for (j, k), corr in self.sums.items():
            if not np.any(corr):
                continue
            peak = int(np.argmax(corr))
            if peak in (0, len(corr) - 1):
                continue
            y0, y1, y2 = corr[peak - 1:peak + 2]
            shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) if (y0 - 2 * y1 + y2) != 0 else 0.0
            tau_m = (peak - self.max_lag + shift) * self.dx
            spacing = self.offsets[k] - self.offsets[j]
            numerator += tau_m * spacing
            denominator += spacing ** 2
        if denominator > 0:
            self.scale_error = numerator / denominator
        return self.scale_error


class ScaleStage:
    """The calibration pass: per-wheel profiles at uncorrected chainage, windows, estimate.

    Windows are fixed in chainage: ``[x_k, x_k + window_m)`` with ``x_k = start_m + k
    window_m``, each used once the trailing wheel has passed its end, and only its own bins
    (the band-pass sees zeros beyond it), so the estimate after each window does not depend on
    how the samples were chunked. :meth:`crossing` tells the estimator at which sample the
    next window completes, so that the new scale applies from the same sample whatever the
    chunking.
    """

    def __init__(self, wheels, offsets_m: Dict[int, float], rails: Dict[int, str],
                 bin_m: float, origin_m: float, max_gap_m: float, taps: np.ndarray,
                 window_m: float, start_m: float):
        self.wheels, self.offsets_m = list(wheels), offsets_m
        self.bin_m, self.origin_m, self.taps, self.window_m = bin_m, origin_m, taps, window_m
        self.calibrator = ScaleCalibrator(offsets_m, rails, bin_m)
        # Linear interpolation here, which needs no sample beyond a bin: a window is cut when
        # the trailing wheel's sample reaches its end, and a grid that holds its last two
        # samples' bins back leaves the window's last bins unwritten then (measured on
        # flexible_track: the scale found went from 0.8e-5 to -2.0e-5, the truth 0, with the
        # hold-back alone). Lanczos profiles for the scale were not measured apart from it.
        self.grids = {w: WheelGrid(bin_m, origin_m, max_gap_m, lanczos=False)
                      for w in self.wheels}
        self.store = {w: GrowingGrid() for w in self.wheels}
        self.trailing_offset_m = min(offsets_m.values())
        self.window_start_m = start_m           # of the window calibrate() uses next
        self._next_end_m = start_m + window_m   # where crossing_at() looks next

    @property
    def active(self) -> bool:
        """Tell whether there is a pair of wheels on one rail to calibrate with."""
        return bool(self.calibrator.pairs)

    def crossing_at(self, x_raw_m: np.ndarray) -> Optional[int]:
        """Index of the first sample whose trailing wheel reaches the next window's end.

        Each call hands that window out once (the caller calibrates there): the next call
        looks for the window after it.
        """
        end = self._next_end_m
        hit = np.flatnonzero(x_raw_m + self.trailing_offset_m >= end)
        if not len(hit):
            return None
        self._next_end_m += self.window_m
        return int(hit[0])

    def add(self, x_raw_m: np.ndarray, r_m: np.ndarray, moving: np.ndarray) -> None:
        """Add samples at uncorrected reference chainage (n,), inputs (n, wheels)."""
        for i, w in enumerate(self.wheels):
            for a, b in runs_of(moving):
                first, values, _ = self.grids[w].add(x_raw_m[a:b] + self.offsets_m[w],
                                                     r_m[a:b, i])
                self.store[w].put(first, values)

    def calibrate(self) -> Optional[float]:
        """Use the window that just completed; returns the scale estimate (None: none yet)."""
        lo = int(np.floor((self.window_start_m - self.origin_m) / self.bin_m))
        hi = int(np.floor((self.window_start_m + self.window_m - self.origin_m) / self.bin_m))
        margin = len(self.taps) // 2
        segments = np.array([self.store[w].get(lo - margin, hi) for w in self.wheels])
        segments = np.concatenate([segments, np.zeros((len(self.wheels), margin))], axis=1)
        filtered = apply_bandpass(segments, self.taps)[:, margin:-margin]   # all in one go
        estimate = self.calibrator.update(dict(zip(self.wheels, filtered)))
        self.window_start_m += self.window_m
        for grid in self.store.values():
            grid.drop_before(hi - margin)
        return estimate

    def break_gap(self) -> None:
        """Do not interpolate across a filter restart (the grids' waiting bins are kept)."""
        for w, grid in self.grids.items():
            first, values, _ = grid.break_gap()
            self.store[w].put(first, values)


class GrowingGrid:
    """A NaN-initialised array over bin indices that grows forward and forgets the past."""

    def __init__(self):
        self.base: Optional[int] = None
        self.values = np.zeros(0)

    def put(self, first: int, values: np.ndarray) -> None:
        """Write ``values`` at bins ``first, first + 1, ...``."""
        if not len(values):
            return
        if self.base is None:
            self.base = first
        stop = first + len(values) - self.base
        if stop > len(self.values):
            self.values = np.concatenate([self.values, np.full(stop - len(self.values),
                                                               np.nan)])
        start = first - self.base
        if start < 0:
            values, start = values[-start:], 0
        self.values[start:start + len(values)] = values

    def get(self, lo: int, hi: int) -> np.ndarray:
        """Values of bins ``lo .. hi - 1`` (NaN where never written)."""
        out = np.full(hi - lo, np.nan)
        if self.base is None:
            return out
        a, b = max(lo, self.base), min(hi, self.base + len(self.values))
        if b > a:
            out[a - lo:b - lo] = self.values[a - self.base:b - self.base]
        return out

    def drop_before(self, index: int) -> None:
        """Forget bins below ``index``."""
        if self.base is not None and index > self.base:
            cut = min(index - self.base, len(self.values))
            self.values = self.values[cut:]
            self.base += cut
