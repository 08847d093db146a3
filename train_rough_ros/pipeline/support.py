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

Voided sleepers: one :class:`~train_rough_ros.estimation.voids.VoidDetector` per rail takes
the bins with the line removed and the spacing in use (it never fires where no line is in
use); each void found becomes a :class:`~train_rough_ros.analysis.defects.Defect` of kind
``void`` (its ``sleepers`` counted; ``severe`` from :data:`VOID_SEVERE_SLEEPERS` consecutive
sleepers on). The weld/squat detector, downstream on the same bins, fires on a void's dip
too: :meth:`SupportStage.screen` takes its detections, holds each until the void detector
has decided past it, drops those within a void's zone (its spans and ``ZONE_MARGIN_M``
either side: the wheel rings up to 1.3 m past them, measured at 30 m/s) and hands out the
rest with the voids. Offline (:class:`~train_rough_ros.app.outputs.RunOutputs`) and live
(:class:`~train_rough_ros.pipeline.live.LiveEstimator`) both pass every detection through
it, so both drop the same ones.
"""
import bisect
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..analysis.defects import Defect
from ..estimation.binning import BinCarrier, Bins, merge_bins
from ..estimation.sleepers import (DEFAULT_WINDOW_M, relative_stiffness_variation,
                                   SleeperLine, SPACING_RANGE_M, static_deflection_m,
                                   SupportSection)
from ..estimation.voids import VoidDetector, VoidFound, VoidParams
from ..model import linear as mdl

ZONE_MARGIN_M = 1.5          # a void's zone: its spans and this either side
VOID_SEVERE_SLEEPERS = 2     # consecutive voided sleepers from which a void is an error
ZONES_KEPT_M = 1000.0        # zones this far behind the voids decided are forgotten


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
    bins of a run's first section wait for its decision (offline); live they pass at once
    (``hold=False``: a line found in the first section is removed from its end on), as a
    burst of a section's bins would overflow the topics' queues.
    """

    def __init__(self, rails: Sequence[str], bin_m: float, shortest_m: float,
                 section_m: float = 100.0, deflection_m: Optional[float] = None,
                 keep: bool = True, window_m: float = DEFAULT_WINDOW_M,
                 void_params: Optional[VoidParams] = None, hold: bool = True):
        self.lines = {rail: SleeperLine(bin_m, shortest_m, window_m=window_m,
                                        section_m=section_m, hold=hold) for rail in rails}
        self.voids = {rail: VoidDetector(bin_m, void_params) for rail in rails}
        # The bins' flags and std wait beside the line's own buffer (it keeps the values).
        self.carried = {rail: BinCarrier(bin_m) for rail in rails}
        self.deflection_m, self.keep = deflection_m, keep
        self.rows: List[SupportRow] = []
        self.latest: Dict[str, SupportRow] = {}     # each rail's last completed section
        self.voids_found = 0
        self._new_voids: List[Defect] = []          # found, not handed out yet
        self._held: List[Defect] = []               # detections waiting for the voids' decision
        self._zones: Dict[str, List[Tuple[float, float]]] = {rail: [] for rail in rails}
        params = void_params or VoidParams()
        # How far before its centre a void's zone reaches (its spans at the longest spacing).
        self._zone_reach_m = 0.5 * params.max_sleepers * SPACING_RANGE_M[1] + ZONE_MARGIN_M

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
        out = {}
        for rail, b in bins.items():
            if rail in self.lines and len(b.chainage_m):
                self.carried[rail].put(b)
                line = self.lines[rail].push(b)
                self._found_voids(rail, self.voids[rail].push(
                    line.chainage_m, line.roughness_m, line.spacing_m))
                out[rail] = self.carried[rail].attach(line.bins())
        self._sections()
        return {rail: b for rail, b in out.items() if len(b.chainage_m)}

    def flush(self) -> Dict[str, Bins]:
        """End of the data: every bin still held."""
        out = {}
        for rail, line in self.lines.items():
            last = line.flush()
            detector = self.voids[rail]
            self._found_voids(rail, detector.push(last.chainage_m, last.roughness_m,
                                                  last.spacing_m) + detector.flush())
            out[rail] = self.carried[rail].attach(last.bins())
        self._sections()
        return {rail: b for rail, b in out.items() if len(b.chainage_m)}

    # -- voided sleepers -----------------------------------------------------------------------
    def _found_voids(self, rail: str, found: List[VoidFound]) -> None:
        """Keep the voids found as defects to hand out, and their zones."""
        threshold = self.voids[rail].params.threshold_sigma
        for v in found:
            self._new_voids.append(Defect(
                chainage_m=v.chainage_m, rail=rail, kind='void', depth_m=v.depth_m,
                length_m=v.length_m, score=float(min(1.0, 0.5 * v.z / threshold)),
                severe=v.sleepers >= VOID_SEVERE_SLEEPERS, sleepers=v.sleepers))
            half = 0.5 * v.length_m + ZONE_MARGIN_M
            self._zones[rail].append((v.chainage_m - half, v.chainage_m + half))
        self.voids_found += len(found)
        zones, final = self._zones[rail], self.voids[rail].final_m
        while zones and np.isfinite(final) and zones[0][1] < final - ZONES_KEPT_M:
            zones.pop(0)

    def screen(self, defects: Sequence[Defect]) -> List[Defect]:
        """Pass the weld/squat detections on the bins handed out; return what to report.

        Each is held until the void detector of its rail has decided past its reach, then
        dropped if it lies within a void's zone (module doc); returned with the voids found
        since the last call, by chainage.
        """
        self._held += defects
        out, self._new_voids = self._new_voids, []
        waiting = []
        for d in self._held:
            detector = self.voids.get(d.rail)
            if detector is not None and d.chainage_m >= detector.final_m - self._zone_reach_m:
                waiting.append(d)
            elif not self._in_zone(d):
                out.append(d)
        self._held = waiting
        return sorted(out, key=lambda d: d.chainage_m)

    def _in_zone(self, defect: Defect) -> bool:
        """Whether ``defect`` lies within a void's zone on its rail."""
        zones = self._zones.get(defect.rail, [])
        k = bisect.bisect_right(zones, (defect.chainage_m, np.inf))
        return any(lo <= defect.chainage_m <= hi for lo, hi in zones[max(0, k - 4):k])

    def push_all(self, bins: Dict[str, Bins], flush: bool = False) -> Dict[str, Bins]:
        """Push, and with ``flush`` end the data too; the bins final after both."""
        out = self.push(bins)
        return merge_bins(out, self.flush()) if flush else out

    def _sections(self) -> List[SupportRow]:
        rows = []
        for rail, line in self.lines.items():
            rows += [self._row(rail, s) for s in line.take_sections()]
        self.latest.update({row.rail: row for row in rows})
        if self.keep:
            self.rows += rows
        return rows

    def status_values(self) -> Dict[str, str]:
        """Each rail's last section's support condition, for ``/diagnostics``."""
        values = {'delay (m)': f'{next(iter(self.lines.values())).delay_m:.1f}'
                  if self.lines else '', 'voids found': str(self.voids_found)}
        for rail, line in self.lines.items():
            spacing = line.spacing_m
            values[f'{rail} rail: sleeper spacing (m)'] = f'{spacing:.4f}' if spacing else 'none'
            row = self.latest.get(rail)
            if row is not None and np.isfinite(row.line_um):
                values[f'{rail} rail: last section (m)'] = f'{row.start_m:.0f}'
                values[f'{rail} rail: sleeper line (um rms)'] = f'{row.line_um:.1f}'
                if np.isfinite(row.stiffness_variation):
                    values[f'{rail} rail: support variation'] = f'{row.stiffness_variation:.3f}'
        return values

    def _row(self, rail: str, section: SupportSection) -> SupportRow:
        eps = (float(relative_stiffness_variation(section.fundamental_m, self.deflection_m))
               if self.deflection_m and np.isfinite(section.fundamental_m) else np.nan)
        return SupportRow(rail, section.start_m, section.spacing_m,
                          section.fundamental_m * 1e6, section.harmonics_m * 1e6, eps)

    def spacings_m(self) -> Dict[str, Optional[float]]:
        """Return the spacing in use per rail (None: no line found)."""
        return {rail: line.spacing_m for rail, line in self.lines.items()}

    def summary(self) -> Dict:
        """Return the ``sleepers`` entry of ``summary.json``."""
        any_line = next(iter(self.lines.values()), None)
        any_voids = next(iter(self.voids.values()), None)
        return {'window_m': any_line.window_m if any_line else DEFAULT_WINDOW_M,
                'delay_m': round(any_line.delay_m, 3) if any_line else 0.0,
                'voids_found': self.voids_found,
                'void_delay_m': round(any_voids.delay_m, 3) if any_voids else 0.0,
                'spacing_m': {rail: (round(s, 5) if s else None)
                              for rail, s in self.spacings_m().items()},
                'sections_with_line': int(sum(np.isfinite(r.line_um) for r in self.rows))}
