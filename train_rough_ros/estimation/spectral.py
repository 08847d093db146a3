"""Spectra of the axle-box accelerations, segment by segment, for the self-calibration.

The stream of sample instants (:mod:`.frontend`) is cut into segments of ``segment_samples``
(a power of two, about 1 s), overlapping by half; each gets a Hann window, its mean taken out
(gravity and the sensor bias) and its FFT kept over the fitted band, with the mean speed of the
odometry over the segment. A segment with a missing sample, a gap, or a speed that changes by
more than ``MAX_SPEED_CHANGE`` across it is skipped: its spectrum would not be one speed's.

:func:`trimmed_cross_spectra` turns the kept segments into one cross-spectral matrix per
wheelset and speed class (Welch: ``S = 2 / (fs sum(w^2)) mean_k X_k X_k^H``), without the
segments whose energy is more than ``TRIM_FACTOR`` times the class median: an impact on a
squat, a weld or a loss of contact rings the wheelset for a metre and is not the linear
response to a random roughness the fit assumes (measured on the default scenario: the bearing
stiffness found moved from 0.64x to 0.97x of the truth with it).
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np

MAX_SPEED_CHANGE = 0.03        # relative speed change allowed across one segment
TRIM_FACTOR = 1.5              # segments above this x the median energy are left out
SPEED_CLASS_WIDTH = 0.05       # relative width of a speed class
LINE_WINDOW_BINS = 15          # running median of the line search (~15 Hz at 1 kHz)
LINE_DB = 6.0                  # a bin this far above it is a line


def segment_samples_for(fs_hz: float, segment_s: float = 1.0) -> int:
    """Return the power of two nearest ``segment_s * fs_hz`` (1024 at 1 kHz)."""
    return int(2 ** round(np.log2(max(segment_s * fs_hz, 64.0))))


@dataclass
class Segment:
    """One segment: its mid time (s), its speed (m/s) and the band's FFT (nf, n_sensors)."""

    t_mid_s: float
    speed_mps: float
    spectrum: np.ndarray


class SegmentCollector:
    """Cut a stream of instants into windowed, transformed segments (module docstring).

    ``f_band_hz`` (lo, hi) is the band kept; ``keep`` bounds how many segments are held (the
    oldest go), so memory stays bounded on any recording.
    """

    def __init__(self, n_sensors: int, fs_hz: float, f_band_hz: Tuple[float, float],
                 segment_samples: Optional[int] = None, min_speed_mps: float = 3.0,
                 keep: Optional[int] = None):
        self.n_sensors, self.fs_hz, self.f_band_hz = n_sensors, fs_hz, tuple(f_band_hz)
        self.n = segment_samples or segment_samples_for(fs_hz)
        f = np.fft.rfftfreq(self.n, 1.0 / fs_hz)
        self.band = (f >= f_band_hz[0]) & (f <= f_band_hz[1])
        self.f_hz = f[self.band]
        self.window = np.hanning(self.n)
        self.min_speed_mps, self.keep = min_speed_mps, keep
        self.segments: List[Segment] = []
        self.count = 0                 # segments added so far (kept or not)
        self.noise_variance_mps2_sq = 0.0   # the sensors' noise, where the caller knows it
        self.skipped = {'gap': 0, 'slow': 0, 'speed_change': 0}
        self._t = np.empty(0)
        self._y = np.empty((0, n_sensors))
        self._odometry = np.empty((0, 3))
        self._pending: List[Tuple[np.ndarray, np.ndarray]] = []

    @property
    def window_power(self) -> float:
        """``sum(w^2)`` of the window (for the Welch scale)."""
        return float(np.sum(self.window ** 2))

    def push(self, t_s: np.ndarray, accel_mps2: np.ndarray, odometry: np.ndarray) -> None:
        """Add instants (times s, readings (n, n_sensors)) and odometry rows (t, d, v)."""
        if len(odometry):
            self._odometry = np.vstack([self._odometry, odometry[np.argsort(odometry[:, 0])]])
        self._t = np.concatenate([self._t, t_s])
        self._y = np.vstack([self._y, accel_mps2])
        hop = self.n // 2
        while len(self._t) >= self.n:
            self._pending.append((self._t[:self.n].copy(), self._y[:self.n].copy()))
            self._t, self._y = self._t[hop:], self._y[hop:]
        self._resolve(final=False)

    def finish(self) -> None:
        """End of the data: resolve the segments still waiting for their odometry."""
        self._resolve(final=True)

    def _resolve(self, final: bool) -> None:
        """Give each waiting segment its speed once the odometry covers it."""
        last_odom = self._odometry[-1, 0] if len(self._odometry) else -np.inf
        waiting = []
        for t, y in self._pending:
            if t[-1] <= last_odom or final:
                self._add(t, y)
            else:
                waiting.append((t, y))
        self._pending = waiting
        if len(self._odometry) > 4 and self._pending:
            # Keep only the odometry the waiting segments may still need.
            first = self._pending[0][0][0]
            self._odometry = self._odometry[max(0, np.searchsorted(
                self._odometry[:, 0], first) - 2):]

    def _add(self, t: np.ndarray, y: np.ndarray) -> None:
        dt = np.diff(t)
        if not np.all(np.isfinite(y)) or dt.max() > 1.5 * np.median(dt) or len(
                self._odometry) < 2:
            self.skipped['gap'] += 1
            return
        speed = np.interp(t[[0, self.n // 2, -1]], self._odometry[:, 0], self._odometry[:, 2])
        if speed.min() < self.min_speed_mps:
            self.skipped['slow'] += 1
            return
        if speed.max() - speed.min() > MAX_SPEED_CHANGE * speed[1]:
            self.skipped['speed_change'] += 1
            return
        centred = (y - y.mean(axis=0)) * self.window[:, None]
        spectrum = np.fft.rfft(centred, axis=0)[self.band].astype(np.complex64)
        self.segments.append(Segment(float(t[self.n // 2]), float(speed[1]), spectrum))
        self.count += 1
        if self.keep is not None and len(self.segments) > self.keep:
            del self.segments[0]

    def distance_m(self) -> float:
        """Distance covered by the kept segments (m; overlap counted once)."""
        hop_s = 0.5 * self.n / self.fs_hz
        return float(sum(s.speed_mps for s in self.segments) * hop_s)


@dataclass
class CrossSpectra:
    """Welch cross-spectral matrices of one sensor group at one speed.

    ``S`` (nf, n_g, n_g) in (m/s^2)^2/Hz at ``f_hz``; ``sensors`` the indices of the group's
    sensors; ``speed_mps`` the class's mean speed; ``used``/``trimmed`` segment counts;
    ``lines`` (nf,) marks the bins of narrow spectral lines (:func:`line_bins`).
    """

    sensors: Tuple[int, ...]
    speed_mps: float
    S: np.ndarray
    used: int
    trimmed: int
    lines: Optional[np.ndarray] = None


def line_bins(psd: np.ndarray) -> np.ndarray:
    """Mark the bins of narrow lines: ``LINE_DB`` above the running median of the spectrum.

    A line is what a random roughness seen through a damped vehicle cannot make: sleeper
    passing (exactly periodic in chainage, v/d_s and its harmonics), a wheel's polygon, an
    electrical hum. Even the lightest vehicle resonance (the wheelset on rigid contact,
    zeta ~ 0.02, 6 Hz wide at 160 Hz) stays within 3 dB of a ``LINE_WINDOW_BINS`` median.
    The marked bins, one to either side as well, are left out of the fit.
    """
    level = 10.0 * np.log10(np.maximum(psd, 1e-300))
    half = LINE_WINDOW_BINS // 2
    padded = np.pad(level, half, mode='edge')
    windows = np.lib.stride_tricks.sliding_window_view(padded, LINE_WINDOW_BINS)
    peak = level - np.median(windows, axis=1) > LINE_DB
    return peak | np.roll(peak, 1) | np.roll(peak, -1)


def speed_classes(speeds_mps: np.ndarray) -> np.ndarray:
    """Class index of each speed: log-spaced classes ``SPEED_CLASS_WIDTH`` wide."""
    return np.floor(np.log(speeds_mps) / np.log1p(SPEED_CLASS_WIDTH)).astype(int)


def trimmed_cross_spectra(segments: Sequence[Segment], groups: Sequence[Sequence[int]],
                          fs_hz: float, window_power: float,
                          exclude: Optional[Set[Tuple[int, int]]] = None) -> List[CrossSpectra]:
    """Cross-spectra per sensor group and speed class, impacts trimmed (module docstring).

    ``exclude``: ``(segment index, group index)`` pairs left out (a stretch of other track).
    """
    if exclude:
        return _excluded(segments, groups, fs_hz, window_power, exclude)
    if not segments:
        return []
    speeds = np.array([s.speed_mps for s in segments])
    classes = speed_classes(speeds)
    scale = 2.0 / (fs_hz * window_power)
    out = []
    for c in np.unique(classes):
        members = [s for s, k in zip(segments, classes) if k == c]
        found = []
        for group in groups:
            X = np.stack([s.spectrum[:, list(group)] for s in members]).astype(np.complex128)
            energy = np.sum(np.abs(X) ** 2, axis=(1, 2))
            kept = energy <= TRIM_FACTOR * np.median(energy)
            S = scale * np.einsum('kfi,kfj->fij', X[kept], X[kept].conj()) / kept.sum()
            found.append(CrossSpectra(tuple(group), float(speeds[classes == c].mean()), S,
                                      int(kept.sum()), int((~kept).sum())))
        # Every wheelset passes the same sleepers: a line in one is left out of all.
        lines = np.any([line_bins(np.trace(cs.S, axis1=1, axis2=2).real) for cs in found],
                       axis=0)
        for cs in found:
            cs.lines = lines
        out += found
    return out


def _excluded(segments, groups, fs_hz, window_power, exclude) -> List[CrossSpectra]:
    """Each group's cross-spectra without its excluded segments."""
    out = []
    for g, group in enumerate(groups):
        kept = [s for i, s in enumerate(segments) if (i, g) not in exclude]
        out += trimmed_cross_spectra(kept, [group], fs_hz, window_power)
    return out


def groups_by_wheelset(wheelsets: Sequence[int]) -> Dict[int, List[int]]:
    """Sensor indices by wheelset (the reduced model's independent substructures)."""
    groups: Dict[int, List[int]] = {}
    for i, j in enumerate(wheelsets):
        groups.setdefault(j, []).append(i)
    return groups
