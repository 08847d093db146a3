"""Is the estimated roughness one a rail can have? A guard against a wrong model.

ISO 3095's limit is a smooth rail; worn rail lies some 10 dB above it, corrugation, the
roughest rail in service, some 20-25 dB in its band. A median section (its worst band) more
than ``IMPLAUSIBLE_EXCESS_DB`` above the limit is no rail a line keeps in service: a wrong
vehicle file or track (measured: a rigid-track bag processed with ``--track ballasted``,
+43 dB). A wrong model can also stay below it (the +10 dB worn rail of ``flexible_track``
given to a filter on rigid track: +22 dB); its spectral shape gives it away
(:mod:`~train_rough_ros.pipeline.model_check`). Used offline on the section spectra
(:func:`plausibility_warnings`) and live on each section as it completes (:class:`LevelMonitor`).
"""
from typing import Dict, Iterable, List

import numpy as np

from .spectra import iso3095_level_db

IMPLAUSIBLE_EXCESS_DB = 25.0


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
    """Live: the same check on each completed section of one rail.

    Fed the sections of :class:`~train_rough_ros.analysis.sections.SectionLevels` (defect
    zones bridged, as offline); keeps the worst-band excess of the last ``keep`` sections
    with levels; :attr:`implausible` follows their median.
    """

    def __init__(self, bands_m: np.ndarray, *, keep: int = 5):
        self.bands, self.keep = np.asarray(bands_m, dtype=float), keep
        self.excess_db: List[float] = []

    def push(self, sections: Iterable) -> None:
        """Add completed sections (anything with ``levels_db``, one level per band)."""
        for section in sections:
            excess = worst_band_excess_db(section.levels_db, self.bands)[0]
            if np.isfinite(excess):
                self.excess_db = (self.excess_db + [float(excess)])[-self.keep:]

    @property
    def implausible(self) -> bool:
        """Whether the recent sections' median lies implausibly far above ISO 3095."""
        return implausible(np.array(self.excess_db))
