"""Where the track under the wheels is not the calibrated one: a bridge, slab, soft ballast.

The self-calibration (:mod:`.model_calibration`) fits one track to the first kilometre; the
line then changes. Every ``WINDOW_S`` (~10 m at 20 m/s, half overlapping) each wheelset's
spectra are inverted through candidate models: the calibrated one and its track's support
(pad and ballast stiffness together) scaled by each factor of ``SUPPORT_FACTORS``; on a
rigid line the candidates are the default ballasted track so scaled. Each inversion's
1/6-octave levels are compared with the rail's smooth spectrum found by the calibration
(its cubic in log wavenumber, :meth:`~.model_calibration.SpectralCriterion.
reference_cubics`), the local level taken out:

    J_w(s) = mean_b (e_b(s) - mean_b e(s))^2,   e_b(s) = L_b(s) - P(log10 k_b)

A window is placed at its wheelset's chainage; :func:`support_profile` sums the ``J`` of
the windows in each ``CELL_M`` of track, and a cell whose best candidate is not the
calibrated model by a clear margin (``EVIDENCE``) and a factor beyond ``FLAG_FACTOR`` is
flagged; flagged cells closer than ``MERGE_M`` form one zone (:func:`flagged_zones`),
which reaches ``EXIT_MARGIN_M`` past its last cell (the filter's settling after it).
Narrow lines (sleeper passing) are left out as in the calibration.
"""
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..model import linear as mdl
from ..model.adjustable import adjusted
from ..model.response import acceleration_frf, inversion, wheelset_inputs
from ..model.vehicle import Vehicle
from .spectral import groups_by_wheelset, line_bins

WINDOW_S = 0.5                 # window length (s); 512 samples at 1 kHz
SUPPORT_FACTORS = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6, 8.0)
BANDS_PER_OCTAVE = 6
CELL_M = 5.0                   # the grid the windows are summed on
EVIDENCE = 2.0                 # J(calibrated) over J(best) above this: the track differs
FLAG_FACTOR = 1.6              # ... and the best support this far from the calibrated
MERGE_M = 15.0                 # flagged cells closer than this: one zone
MIN_ZONE_M = 10.0              # shorter flagged stretches are not reported
EXIT_MARGIN_M = 5.0            # a zone reaches this far past its last flagged cell


@dataclass
class WindowFit:
    """One wheelset's window: mid time (s), wheelset, J per candidate (len SUPPORT_FACTORS)."""

    t_mid_s: float
    wheelset: int
    misfit: np.ndarray


class TrackChangeMonitor:
    """Streaming: instants in, one :class:`WindowFit` per window and wheelset (module doc).

    ``reference_cubics``: per rail the coefficients of the calibration's smooth spectrum
    (``np.polyval(coef, log10 k)`` in dB). Fed like :class:`~.spectral.SegmentCollector`
    (``push(t, accel, odometry)``).
    """

    def __init__(self, vehicle: Vehicle, track: Optional[mdl.Track], fs_hz: float,
                 reference_cubics: Dict[str, Sequence[float]],
                 f_band_hz: Tuple[float, float], segment_samples: Optional[int] = None):
        from .spectral import SegmentCollector
        n = segment_samples or int(2 ** round(np.log2(WINDOW_S * fs_hz)))
        self.collector = SegmentCollector(len(vehicle.sensors), fs_hz, f_band_hz,
                                          segment_samples=n, keep=64)
        self.reference = {rail: np.asarray(c, dtype=float)
                          for rail, c in reference_cubics.items()}
        self.sides = [s.side for s in vehicle.sensors]
        self.groups = groups_by_wheelset([s.wheelset for s in vehicle.sensors])
        self.f_hz = self.collector.f_hz
        self._bands(f_band_hz)
        base = track if track is not None else mdl.Track()
        candidates = [adjusted(vehicle, base, {'track.pad_stiffness_n_per_m': s,
                                               'track.ballast_stiffness_n_per_m': s})
                      for s in SUPPORT_FACTORS]
        if track is None:                # a rigid line: the calibrated model is rigid
            candidates[SUPPORT_FACTORS.index(1.0)] = (vehicle, None)
        H = np.stack([acceleration_frf(mdl.reduced_model(mdl.full_model(v, t)), self.f_hz)
                      for v, t in candidates])
        # Per wheelset, what turns its spectra into the rails' (fixed: computed once).
        self._inverse = {wheelset: inversion(H[:, :, sensors][:, :, :, wheelset_inputs(wheelset)])
                         for wheelset, sensors in self.groups.items()}
        self.fits: List[WindowFit] = []
        self._done = 0

    def _bands(self, f_band_hz) -> None:
        edges = f_band_hz[0] * 2.0 ** (np.arange(0, 100) / BANDS_PER_OCTAVE)
        band = np.digitize(self.f_hz, edges[edges <= f_band_hz[1] * 1.0001]) - 1
        present = np.unique(band)               # bands with bins: contiguous runs of bins
        self._starts = np.searchsorted(band, present)
        self._centre_hz = np.array([np.exp(np.mean(np.log(self.f_hz[band == b])))
                                    for b in present])

    def push(self, t_s: np.ndarray, accel_mps2: np.ndarray, odometry: np.ndarray) -> None:
        """Add instants and odometry; fits the windows that completed."""
        self.collector.push(t_s, accel_mps2, odometry)
        self._fit_new()

    def finish(self) -> None:
        """End of the data."""
        self.collector.finish()
        self._fit_new()

    def _fit_new(self) -> None:
        segments = self.collector.segments
        # The collector keeps its last 64 segments; the new ones are those after the count.
        added = self.collector.count - self._done
        for segment in segments[len(segments) - added:] if added else []:
            self.fits += self.window_fits(segment)
        self._done = self.collector.count

    def window_fits(self, segment) -> List[WindowFit]:
        """One :class:`WindowFit` per wheelset of a segment of this monitor's length."""
        power = np.abs(segment.spectrum) ** 2
        keep = ~line_bins(power.sum(axis=1))
        out = []
        for wheelset, sensors in self.groups.items():
            X = segment.spectrum[:, sensors].astype(np.complex128)
            misfit = np.zeros(len(SUPPORT_FACTORS))
            powers = self._rail_power(self._inverse[wheelset], X,
                                      [self.sides[i] for i in sensors])
            for rail, psd in powers.items():
                if rail in self.reference:
                    misfit += self._misfit(psd, keep, segment.speed_mps, rail)
            out.append(WindowFit(segment.t_mid_s, wheelset, misfit))
        return out

    @staticmethod
    def _rail_power(inverse: np.ndarray, X: np.ndarray, sides: Sequence[str]) -> Dict:
        """|inverted roughness|^2 per rail and candidate: (nS, nf)."""
        if len(sides) == 2:
            R = np.einsum('sfij,fj->sfi', inverse, X)
            return {'left': np.abs(R[:, :, 0]) ** 2, 'right': np.abs(R[:, :, 1]) ** 2}
        return {sides[0]: np.abs(X[None, :, 0]) ** 2 * inverse}

    def _misfit(self, psd: np.ndarray, keep: np.ndarray, speed_mps: float, rail: str):
        """``J_w(s)`` of one rail (module docstring) for every candidate."""
        counts = np.add.reduceat(keep.astype(float), self._starts)
        sums = np.add.reduceat(psd * keep, self._starts, axis=1)
        known = counts > 0
        level = 10.0 * np.log10(np.maximum(sums[:, known] / counts[known], 1e-300) * speed_mps)
        log_k = np.log10(self._centre_hz[known] / speed_mps)
        e = level - np.polyval(self.reference[rail], log_k)[None, :]
        return np.mean((e - e.mean(axis=1, keepdims=True)) ** 2, axis=1)


def differs(misfit: np.ndarray) -> bool:
    """Whether one window's (or cell's) misfits say its track is not the calibrated one."""
    best = int(np.argmin(misfit))
    evidence = misfit[SUPPORT_FACTORS.index(1.0)] / max(misfit[best], 1e-300)
    return bool(abs(np.log(SUPPORT_FACTORS[best])) > np.log(FLAG_FACTOR) and evidence > EVIDENCE)


@dataclass
class SupportProfile:
    """The windows summed on a chainage grid: cell starts (m), best factor, evidence."""

    cell_m: np.ndarray
    best_factor: np.ndarray     # support factor of the best candidate, per cell
    evidence: np.ndarray        # J(calibrated) / J(best), per cell (1: the calibrated fits)
    windows: np.ndarray         # windows summed per cell

    @property
    def flagged(self) -> np.ndarray:
        """Cells whose track differs from the calibrated one (module docstring)."""
        far = np.abs(np.log(self.best_factor)) > np.log(FLAG_FACTOR)
        return far & (self.evidence > EVIDENCE)

    def zones(self) -> List[Dict]:
        """Return the flagged stretches (:func:`flagged_zones`)."""
        return flagged_zones(self)


def support_profile(fits: Sequence[WindowFit], wheel_chainage_m: Callable[[float, int], float]
                    ) -> SupportProfile:
    """Sum each window's ``J`` into the ``CELL_M`` cell at its wheelset's chainage."""
    if not fits:
        empty = np.empty(0)
        return SupportProfile(empty, empty, empty, empty)
    x = np.array([wheel_chainage_m(f.t_mid_s, f.wheelset) for f in fits])
    cells = np.floor(x / CELL_M).astype(int)
    first = cells.min()
    total = np.zeros((cells.max() - first + 1, len(SUPPORT_FACTORS)))
    count = np.zeros(len(total))
    for cell, fit in zip(cells - first, fits):
        total[cell] += fit.misfit
        count[cell] += 1
    seen = count > 0
    best = np.argmin(total, axis=1)
    one = SUPPORT_FACTORS.index(1.0)
    with np.errstate(invalid='ignore', divide='ignore'):
        evidence = total[:, one] / total[np.arange(len(total)), best]
    factors = np.asarray(SUPPORT_FACTORS)[best]
    return SupportProfile((np.arange(len(total)) + first)[seen] * CELL_M, factors[seen],
                          evidence[seen], count[seen])


def flagged_zones(profile: SupportProfile) -> List[Dict]:
    """Merge flagged cells into zones: ``{from_m, to_m, support_factor}`` (median factor)."""
    flagged = np.flatnonzero(profile.flagged)
    zones: List[List[int]] = []
    for i in flagged:
        if zones and profile.cell_m[i] - profile.cell_m[zones[-1][-1]] <= MERGE_M:
            zones[-1].append(i)
        else:
            zones.append([i])
    out = []
    for members in zones:
        start, end = profile.cell_m[members[0]], profile.cell_m[members[-1]] + CELL_M
        if end - start >= MIN_ZONE_M:
            # The filter, wrong about the track there, settles over metres after it: the
            # zone reaches on past its last flagged cell (measured: at 30 m/s the residual
            # sleeper line stood 5 m past the last one, 24-31 um against 3-6 um of rail).
            end += EXIT_MARGIN_M
            out.append({'from_m': float(start), 'to_m': float(end),
                        'support_factor': float(np.median(profile.best_factor[members]))})
    return out
