"""Section spectra as the bins arrive: 1/3-octave levels per track section of one rail.

The streaming counterpart of :func:`~train_rough_ros.analysis.spectra.section_levels_db`
(same sections, same bridging of the defect zones, same numbers). A section is analysed once
its bins are all in *and* every detection that can bridge some of its bins is known: the
detector reports a defect up to :attr:`~train_rough_ros.analysis.defects.DefectDetector.
delay_m` behind the newest bin, so the caller tells :meth:`SectionLevels.advance` how far its
detector has reported (:attr:`~train_rough_ros.analysis.defects.DefectDetector.final_m`).
Memory: the bins of the section being filled and of the detector's delay.
"""
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

from .defects import bridge_reach_m, defect_zones
from .plausibility import worst_band_excess_db
from .spectra import bridged, format_wavelength, one_section_levels_db


@dataclass(frozen=True)
class Section:
    """The levels of one completed section: rail, start (m), ``L_r`` per band (dB re 1 um)."""

    rail: str
    start_m: float
    levels_db: np.ndarray
    valid_fraction: float = 1.0      # of the section's bins, those where the estimate holds


class SectionLevels:
    """Per-section 1/3-octave levels of one rail's bins, emitted as sections complete.

    ``push_bins`` the rail's finished bins (increasing chainage), ``push_defects`` the
    detections (other rails' are ignored) and ``advance(final_m)`` once every detection
    below ``final_m`` has been pushed; each returns the sections now complete. ``finish``
    ends the run. Sections start at multiples of ``section_m``; the results so far are in
    :meth:`table` (``keep=False``, for a node that runs for days: not kept).
    ``reach_m``: how far a detection's zone reaches (default: the default detector's,
    :func:`~train_rough_ros.analysis.defects.bridge_reach_m`).
    """

    def __init__(self, bands_m: Sequence[float], bin_m: float, section_m: float = 100.0,
                 rail: str = 'left', reach_m: Optional[float] = None, keep: bool = True):
        self.bands_m = np.asarray(bands_m, dtype=float)
        self.bin_m, self.section_m, self.rail = float(bin_m), float(section_m), rail
        self.reach_m = bridge_reach_m() if reach_m is None else float(reach_m)
        self.keep = keep
        self._x: List[np.ndarray] = []          # bins not yet in an emitted section
        self._r: List[np.ndarray] = []
        self._valid: List[np.ndarray] = []
        self._defects: list = []                # detections that can reach pending sections
        self._first_m: Optional[float] = None   # start of the first section
        self._next = 0                          # index of the next section to emit
        self._newest_m = -np.inf
        self._final_m = -np.inf                 # every detection below is known
        self.starts_m: List[float] = []
        self.levels_db: List[np.ndarray] = []
        self.valid_fractions: List[float] = []

    def push_bins(self, chainage_m: np.ndarray, roughness_m: np.ndarray,
                  valid: Optional[np.ndarray] = None) -> List[Section]:
        """Add finished bins; returns the sections they (and the detections known) complete.

        ``valid`` (bool per bin; None: all): a section's levels are those of its valid bins
        (:func:`valid_levels_db`).
        """
        if not len(chainage_m):
            return []
        x = np.asarray(chainage_m, dtype=float)
        if self._first_m is None:
            self._first_m = float(np.floor(x[0] / self.section_m) * self.section_m)
            # Section k starts at first + k * step, as np.arange(first, ..., section_m) does.
            self._step_m = (self._first_m + self.section_m) - self._first_m
        self._x.append(x)
        self._r.append(np.asarray(roughness_m, dtype=float))
        self._valid.append(np.ones(len(x), bool) if valid is None else np.asarray(valid, bool))
        self._newest_m = float(x[-1])
        return self._emit(final=False)

    def push_defects(self, defects: Sequence) -> None:
        """Add detections (anything with ``rail``, ``chainage_m``, ``length_m``)."""
        self._defects += [d for d in defects if d.rail == self.rail]

    def advance(self, final_m: float) -> List[Section]:
        """Every detection below ``final_m`` has been pushed; returns the sections complete."""
        self._final_m = max(self._final_m, float(final_m))
        return self._emit(final=False)

    def finish(self) -> List[Section]:
        """End of the run (all bins and detections pushed): the remaining sections."""
        self._final_m = np.inf
        return self._emit(final=True)

    @property
    def held_bins(self) -> int:
        """How many bins wait for their section to complete."""
        return sum(len(x) for x in self._x)

    def table(self):
        """Section starts (k,) and levels (k, n_bands) so far, as ``section_levels_db``."""
        return (np.array(self.starts_m, dtype=float),
                np.array(self.levels_db, dtype=float).reshape(-1, len(self.bands_m)))

    def _start(self, k: int) -> float:
        return self._first_m + k * self._step_m

    def _emit(self, final: bool) -> List[Section]:
        if self._first_m is None:
            return []
        if final:
            # The whole-profile function's sections: those starting before the last bin.
            count = len(np.arange(self._first_m, self._newest_m, self.section_m))
        else:
            # Complete: a bin at or past its end has come, no detection can still reach it.
            complete = min(self._newest_m, self._final_m - self.reach_m)
            if not np.isfinite(complete):
                return []
            count = max(0, int(np.floor((complete - self._first_m) / self.section_m)) + 1)
            while count > self._next and self._start(count - 1) + self.section_m > complete:
                count -= 1
        out = []
        if count <= self._next:
            return out
        x, r = np.concatenate(self._x), np.concatenate(self._r)
        valid = np.concatenate(self._valid)
        for k in range(self._next, count):
            x0 = self._start(k)
            inside = (x >= x0) & (x < x0 + self.section_m)
            values = bridged(r[inside], defect_zones(x[inside], self._defects))
            levels, fraction = valid_levels_db(values, valid[inside], self.bin_m,
                                               self.section_m, self.bands_m)
            if self.keep:
                self.starts_m.append(x0)
                self.levels_db.append(levels)
                self.valid_fractions.append(fraction)
            out.append(Section(self.rail, x0, levels, fraction))
        self._next = count
        end = self._start(count)
        keep = x >= end
        self._x, self._r, self._valid = [x[keep]], [r[keep]], [valid[keep]]
        self._defects = [d for d in self._defects
                         if d.chainage_m + max(self.reach_m, d.length_m) >= end]
        return out


MIN_VALID_FRACTION = 0.5      # a section with fewer valid bins has no levels


def valid_levels_db(values_m: np.ndarray, valid: np.ndarray, bin_m: float, section_m: float,
                    bands_m: np.ndarray):
    """Levels of a section's valid bins, and the fraction of its length that was valid.

    The invalid bins count as zero (as bridged defects do) and the band powers are divided
    by the share of the section's bins that were valid (``L + 10 log10(n / n_valid)``): the
    levels of what was valid, not diluted by what was not. With less than
    :data:`MIN_VALID_FRACTION` of its length valid a section has no levels (NaN).
    """
    n_valid = int(valid.sum())
    fraction = min(n_valid * bin_m / section_m, 1.0) if len(valid) else 0.0
    if fraction < MIN_VALID_FRACTION:
        return np.full(len(bands_m), np.nan), fraction
    known = np.where(valid | np.isnan(values_m), values_m, 0.0)
    levels = one_section_levels_db(known, bin_m, section_m, bands_m)
    return levels + 10.0 * np.log10(len(values_m) / n_valid), fraction


def write_sections_csv(path, sections: Sequence[SectionLevels], support=None,
                       sleepers: Sequence = (), uncertainty=None) -> None:
    """``section_start_m,rail,L_<band>_db...,max_excess_db`` (dB re 1 um), rail by rail.

    Then ``valid_fraction``, the share of the section's length where the estimate holds (its
    levels are those of that share, :func:`valid_levels_db`), and, with ``uncertainty``
    (``(rail, start_m, levels_db, valid_m) -> +-dB per band``), ``U_<band>_db``: each band
    level's uncertainty (one standard deviation, dB).

    With ``support`` (the track-change monitor's profile: ``cell_m``, ``best_factor``,
    ``zones()``) two columns follow: ``track_flag`` (1: a flagged zone overlaps the section:
    its track differs from the calibrated model) and ``support_factor`` (the median best
    support factor of its cells, 1: the calibrated track).
    """
    sections = sorted(sections, key=lambda s: s.rail)
    bands = sections[0].bands_m if sections else np.zeros(0)
    names = [f"L_{format_wavelength(b).replace(' ', '')}_db" for b in bands]
    extra = ['track_flag', 'support_factor'] if support is not None else []
    extra += SLEEPER_COLUMNS + ['valid_fraction']
    if uncertainty is not None:
        extra += ['U' + name[1:] for name in names]
    by_section = {(row.rail, round(row.start_m, 3)): row for row in sleepers}
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(','.join(['section_start_m', 'rail'] + names + ['max_excess_db'] + extra)
                     + '\n')
        for accumulator in sections:
            starts, levels = accumulator.table()
            excesses = worst_band_excess_db(levels, bands) if len(starts) else []
            for x0, row, excess, fraction in zip(starts, levels, excesses,
                                                 accumulator.valid_fractions):
                cells = ['' if not np.isfinite(v) else f'{v:.2f}' for v in row]
                tail = ['' if not np.isfinite(excess) else f'{excess:.2f}']
                if support is not None:
                    tail += _support_cells(support, x0, accumulator.section_m)
                tail += _sleeper_cells(by_section.get((accumulator.rail, round(x0, 3))))
                tail += [f'{fraction:.3f}']
                if uncertainty is not None:
                    u_db = uncertainty(accumulator.rail, x0, row,
                                       fraction * accumulator.section_m)
                    tail += ['' if not np.isfinite(v) else f'{v:.2f}' for v in u_db]
                stream.write(','.join([f'{x0:.1f}', accumulator.rail] + cells + tail) + '\n')


SLEEPER_COLUMNS = ['sleeper_spacing_m', 'sleeper_line_um', 'sleeper_line_all_um',
                   'support_variation']


def _sleeper_cells(row) -> List[str]:
    """Return the sleeper columns of one section (empty cells where unknown or no line)."""
    if row is None:
        return [''] * len(SLEEPER_COLUMNS)
    values = (row.spacing_m, row.line_um, row.line_all_um, row.stiffness_variation)
    formats = ('{:.4f}', '{:.2f}', '{:.2f}', '{:.4f}')
    return ['' if not np.isfinite(v) else f.format(v) for v, f in zip(values, formats)]


def _support_cells(support, start_m: float, section_m: float) -> List[str]:
    """``track_flag`` and ``support_factor`` of the section at ``start_m``."""
    inside = (support.cell_m >= start_m) & (support.cell_m < start_m + section_m)
    if not inside.any():
        return ['', '']
    flagged = any(z['from_m'] < start_m + section_m and z['to_m'] > start_m
                  for z in support.zones())
    return [str(int(flagged)),
            f'{float(np.median(support.best_factor[inside])):.2f}']
