"""What the finished bins feed, live and offline alike: detectors, section spectra, checks.

Per rail, one :class:`~train_rough_ros.analysis.defects.DefectDetector`, one
:class:`~train_rough_ros.analysis.sections.SectionLevels` (its defect zones bridged with the
detector's own detections, each section analysed once the detector has reported past it) and
one :class:`~train_rough_ros.analysis.plausibility.LevelMonitor` on those sections. The node
and ``process`` both push their bins through a :class:`BinConsumers`, so the defects and the
sections of a run are the same whichever way it was processed.
"""
from typing import Dict, List, Sequence, Tuple

import numpy as np

from ..analysis.defects import bridge_reach_m, Defect, DefectDetector, DetectorParams
from ..analysis.plausibility import LevelMonitor
from ..analysis.sections import Section, SectionLevels
from ..analysis.spectra import section_bands_m
from ..estimation.binning import Bins
from ..estimation.quality import DETECTION_BLOCKING, StretchRecorder


class BinConsumers:
    """Detectors, section levels and plausibility monitors of the rails (see module doc)."""

    def __init__(self, rails: Sequence[str], bin_m: float, taps: np.ndarray, shortest_m: float,
                 detector_params: DetectorParams, section_m: float = 100.0,
                 keep_sections: bool = True):
        self.detector_params, self.section_m = detector_params, section_m
        self.bands = section_bands_m(shortest_m)
        self.detectors = {rail: DefectDetector(rail, bin_m, taps, detector_params)
                          for rail in rails}
        # keep_sections False (live): each section's levels go to the monitor and are
        # forgotten, so a node running for days does not accumulate them.
        reach_m = bridge_reach_m(detector_params)
        self.sections = {rail: SectionLevels(self.bands, bin_m, section_m, rail, reach_m=reach_m,
                                             keep=keep_sections)
                         for rail in rails}
        self.levels = {rail: LevelMonitor(self.bands) for rail in rails}
        # Where the estimate does not hold, as stretches per reason (quality.csv, ~/quality).
        self.quality = {rail: StretchRecorder(bin_m) for rail in rails}

    def push(self, bins: Dict[str, Bins]) -> Tuple[List[Defect], List[Section]]:
        """Feed finished bins; returns the defects found and the sections completed."""
        results = [self.push_rail(rail, b) for rail, b in bins.items() if len(b.chainage_m)]
        return ([d for found, _ in results for d in found],
                [s for _, done in results for s in done])

    def push_rail(self, rail: str, bins: Bins) -> Tuple[List[Defect], List[Section]]:
        """Feed one rail's finished bins (callable from a thread: each rail is its own)."""
        valid = bins.valid
        if bins.flags is not None:
            self.quality[rail].push(bins.chainage_m, bins.flags, valid)
        # The detector waits where the estimate is not there yet (quality.DETECTION_BLOCKING).
        usable = None if bins.flags is None else \
            ((bins.flags & DETECTION_BLOCKING) == 0) & np.isfinite(bins.roughness_m)
        found = self.detectors[rail].push(bins.chainage_m, bins.roughness_m, usable)
        accumulator = self.sections[rail]
        accumulator.push_defects(found)
        done = accumulator.push_bins(bins.chainage_m, bins.roughness_m, valid)
        done += accumulator.advance(self.detectors[rail].final_m)
        self.levels[rail].push(done)
        return found, done

    def finish(self) -> Tuple[List[Defect], List[Section]]:
        """End of the run: the detectors' last decisions and the sections left."""
        defects, sections = [], []
        for rail, detector in self.detectors.items():
            found = detector.flush()
            self.sections[rail].push_defects(found)
            done = self.sections[rail].finish()
            self.levels[rail].push(done)
            defects += found
            sections += done
        return defects, sections

    def take_stretches(self, final: bool = False) -> List[Tuple[float, float, str, str]]:
        """Return the stretches where the estimate does not hold, completed since last asked.

        ``(from_m, to_m, rail, reason)`` by chainage; ``final`` (end of the run) closes all.
        """
        out = []
        for rail, recorder in self.quality.items():
            done = recorder.finish() if final else recorder.closed()
            out += [(lo, hi, rail, why) for lo, hi, why in done]
        return sorted(out)

    def valid_fractions(self) -> Dict[str, float]:
        """Per rail, the share of the bins so far where the estimate holds (NaN: none)."""
        return {rail: recorder.valid_fraction for rail, recorder in self.quality.items()}

    def implausible_rails(self) -> List[str]:
        """Rails whose recent sections lie implausibly far above ISO 3095."""
        return [rail for rail, monitor in sorted(self.levels.items()) if monitor.implausible]

    def level_table(self) -> Dict[str, np.ndarray]:
        """Return per rail the levels (sections, bands) of every section so far (dB re 1 um)."""
        return {rail: acc.table()[1] for rail, acc in self.sections.items()}
