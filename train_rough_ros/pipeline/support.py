"""The support stage of the bin stream: sleeper passing out of the roughness, kept as a record.

Between the estimator's bins and everything downstream (``roughness.csv``, the detectors,
the section spectra, the node's topics), offline and live alike: one
:class:`~train_rough_ros.estimation.sleepers.SleeperLine` per rail removes the line the
sleepers' periodic support puts into the bins (where there is one: on rigid track and on
uniform support it never engages and the bins pass unchanged), and each section's support
condition is kept: the spacing found, the line's equivalent displacement, the support's
relative stiffness variation (quasi-static, eq. 4 of :mod:`~train_rough_ros.estimation.
sleepers`: at v / d_s the line is 3-6 % above the quasi-static one on the default track,
``pad_line_factor``, left uncorrected).
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..estimation.binning import Bins, merge_bins
from ..estimation.sleepers import (DEFAULT_WINDOW_M, relative_stiffness_variation,
                                   SleeperLine, static_deflection_m, SupportSection)
from ..model import linear as mdl


@dataclass(frozen=True)
class SupportRow:
    """One section of one rail for ``sections.csv``: spacing, line (um), stiffness variation."""

    rail: str
    start_m: float
    spacing_m: float
    line_um: float               # rms of the fundamental, equivalent rail displacement
    line_all_um: float           # rms of every harmonic removed
    stiffness_variation: float   # eps of the support (pad and ballast in series); NaN: rigid


class SupportStage:
    """Sleeper lines out of each rail's bins; the sections' support condition (module doc).

    ``deflection_m``: the wheel's static sinking on the filter's track, ``P0 (1/k_pad +
    1/k_ballast)`` (None on a rigid model: no stiffness variation is given); ``hold``: the
    bins of a run's first section wait for its decision (offline; live too, once).
    """

    def __init__(self, rails: Sequence[str], bin_m: float, shortest_m: float,
                 section_m: float = 100.0, deflection_m: Optional[float] = None,
                 keep: bool = True, window_m: float = DEFAULT_WINDOW_M):
        self.lines = {rail: SleeperLine(bin_m, shortest_m, window_m=window_m,
                                        section_m=section_m) for rail in rails}
        self.deflection_m, self.keep = deflection_m, keep
        self.rows: List[SupportRow] = []

    @classmethod
    def for_model(cls, rails: Sequence[str], bin_m: float, shortest_m: float,
                  model: mdl.SecondOrderModel, track: Optional[mdl.Track], **kwargs):
        """Make the stage for the filter's model (its static load and track)."""
        deflection = None
        if track is not None:
            deflection = float(static_deflection_m(
                float(np.mean(model.static_wheel_load_n)), track.pad_stiffness_n_per_m,
                track.ballast_stiffness_n_per_m))
        return cls(rails, bin_m, shortest_m, deflection_m=deflection, **kwargs)

    def push(self, bins: Dict[str, Bins]) -> Dict[str, Bins]:
        """Take each rail's new bins; return the bins now final, the lines removed."""
        out = {rail: self.lines[rail].push(b).bins() for rail, b in bins.items()
               if rail in self.lines and len(b.chainage_m)}
        self._sections()
        return {rail: b for rail, b in out.items() if len(b.chainage_m)}

    def flush(self) -> Dict[str, Bins]:
        """End of the data: every bin still held."""
        out = {rail: line.flush().bins() for rail, line in self.lines.items()}
        self._sections()
        return {rail: b for rail, b in out.items() if len(b.chainage_m)}

    def push_all(self, bins: Dict[str, Bins], flush: bool = False) -> Dict[str, Bins]:
        """Push, and with ``flush`` end the data too; the bins final after both."""
        out = self.push(bins)
        return merge_bins(out, self.flush()) if flush else out

    def _sections(self) -> List[SupportRow]:
        rows = []
        for rail, line in self.lines.items():
            rows += [self._row(rail, s) for s in line.take_sections()]
        if self.keep:
            self.rows += rows
        return rows

    def _row(self, rail: str, section: SupportSection) -> SupportRow:
        eps = (float(relative_stiffness_variation(section.fundamental_m, self.deflection_m))
               if self.deflection_m and np.isfinite(section.fundamental_m) else np.nan)
        return SupportRow(rail, section.start_m, section.spacing_m,
                          section.fundamental_m * 1e6, section.harmonics_m * 1e6, eps)

    def spacings_m(self) -> Dict[str, Optional[float]]:
        """The spacing in use per rail (None: no line found)."""
        return {rail: line.spacing_m for rail, line in self.lines.items()}

    def summary(self) -> Dict:
        """The ``sleepers`` entry of ``summary.json``."""
        any_line = next(iter(self.lines.values()), None)
        return {'window_m': any_line.window_m if any_line else DEFAULT_WINDOW_M,
                'delay_m': round(any_line.delay_m, 3) if any_line else 0.0,
                'spacing_m': {rail: (round(s, 5) if s else None)
                              for rail, s in self.spacings_m().items()},
                'sections_with_line': sum(np.isfinite(r.line_um) for r in self.rows)}
