"""Is the estimated roughness one a rail can have? A guard against a wrong model.

ISO 3095's limit is a smooth rail; worn rail lies some 10 dB above it, corrugation some
20-25 dB in its band. A median section (its worst band) ``IMPLAUSIBLE_EXCESS_DB`` above the
limit is what a wrong vehicle file or track gives (measured: a rigid-track bag processed with
``--track ballasted``, +43 dB; the +10 dB worn rail of ``flexible_track``, +11 dB, and with the
filter on rigid track instead of ballasted, +22 dB). Used offline on the section spectra
(:func:`plausibility_warnings`) and live on the bins as they come (:class:`LevelMonitor`).
"""
from typing import Dict, List

import numpy as np

from .spectra import iso3095_level_db, section_levels_db

IMPLAUSIBLE_EXCESS_DB = 35.0


def worst_band_excess_db(levels: np.ndarray, bands: np.ndarray) -> np.ndarray:
    """Per section: the largest level above the ISO 3095 limit over the bands (dB; NaN: none)."""
    rows = np.atleast_2d(levels) - iso3095_level_db(bands)
    out = np.full(len(rows), np.nan)
    known = np.any(np.isfinite(rows), axis=1)
    out[known] = np.nanmax(rows[known], axis=1)
    return out


def implausible(excess_db: np.ndarray) -> bool:
    """Whether the median section lies more than ``IMPLAUSIBLE_EXCESS_DB`` above the limit."""
    known = np.asarray(excess_db, dtype=float)
    known = known[np.isfinite(known)]
    return bool(len(known) and np.median(known) > IMPLAUSIBLE_EXCESS_DB)


def warning_text(rail: str, excess_db: np.ndarray, track: str) -> str:
    """Return the one-line warning for an implausible rail."""
    return (f'{rail} rail: the median section lies {np.nanmedian(excess_db):.0f} dB above '
            'ISO 3095, more than a rail plausibly does: check the vehicle file and the track '
            f'(the filter assumed {track} track; --track)')


def plausibility_warnings(levels: Dict[str, np.ndarray], bands: np.ndarray,
                          track: str) -> List[str]:
    """Warnings for the rails whose section spectra (``levels[rail]``, dB) are implausible."""
    found = []
    for rail in sorted(levels):
        excess = worst_band_excess_db(levels[rail], bands)
        if implausible(excess):
            found.append(warning_text(rail, excess, track))
    return found


class LevelMonitor:
    """Live: the same check on each completed ``section_m`` of one rail's bins.

    Keeps the worst-band excess of the last ``keep`` sections; :attr:`implausible` follows
    their median.
    """

    def __init__(self, bands: np.ndarray, bin_m: float, section_m: float = 100.0,
                 keep: int = 5):
        self.bands, self.bin_m, self.section_m, self.keep = bands, bin_m, section_m, keep
        self._x: List[np.ndarray] = []
        self._r: List[np.ndarray] = []
        self._start_m = None
        self.excess_db: List[float] = []

    def push(self, chainage_m: np.ndarray, roughness_m: np.ndarray) -> None:
        """Add finished bins (increasing chainage); analyse each section they complete."""
        if not len(chainage_m):
            return
        if self._start_m is None:
            self._start_m = float(np.floor(chainage_m[0] / self.section_m) * self.section_m)
        self._x.append(np.asarray(chainage_m, float))
        self._r.append(np.asarray(roughness_m, float))
        while self._x and self._x[-1][-1] >= self._start_m + self.section_m:
            x, r = np.concatenate(self._x), np.concatenate(self._r)
            end = self._start_m + self.section_m
            inside = (x >= self._start_m) & (x < end)
            if inside.any():
                _, levels = section_levels_db(x[inside], r[inside], self.section_m, self.bands)
                excess = worst_band_excess_db(levels, self.bands)
                self.excess_db = (self.excess_db
                                  + [float(e) for e in excess if np.isfinite(e)])[-self.keep:]
            self._x, self._r = [x[x >= end]], [r[x >= end]]
            self._start_m = end

    @property
    def implausible(self) -> bool:
        """Whether the recent sections' median lies implausibly far above ISO 3095."""
        return implausible(np.array(self.excess_db))
