"""The outputs of an offline run, each fed the refined bins as they come (bounded memory).

``roughness.csv`` is written as the bins arrive (:class:`~train_rough_ros.io.csvio.
RoughnessCsvWriter`); the detectors, section spectra and plausibility monitors are the node's
(:class:`~train_rough_ros.pipeline.consumers.BinConsumers`); the figures draw from a
:class:`~train_rough_ros.analysis.overview.ProfileOverview` (a min/max envelope and zooms
at the defects), never from the whole profile.
"""
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..analysis.defects import DetectorParams, write_defects_csv
from ..analysis.overview import ProfileOverview
from ..analysis.plausibility import worst_band_excess_db
from ..analysis.sections import write_sections_csv
from ..analysis.wheels_csv import (wheel_name, worst_excess_db, write_wheel_flats_csv,
                                   write_wheels_csv)
from ..estimation.binning import bandpass_taps, Bins
from ..estimation.params import EstimatorParams
from ..io.csvio import ROUGHNESS_FIELDS, RoughnessCsvWriter, write_quality_csv
from ..pipeline.consumers import BinConsumers
from ..pipeline.support import SupportStage


class RunOutputs:
    """Streaming sinks of one run's bins: CSV, defects, sections, overview (see module doc)."""

    def __init__(self, csv_path: Path, rails: List[str], params: EstimatorParams,
                 shortest_m: float, detector_params: DetectorParams, section_m: float,
                 support: Optional[SupportStage] = None, uncertainty=None):
        self.shortest_m, self.detector_params = shortest_m, detector_params
        self.top_speed_mps: Optional[float] = None
        taps = bandpass_taps(params.bin_m, params.longest_wavelength_m, shortest_m)
        # Each bin's std after the sleeper line is out (pipeline/uncertainty_stage.py).
        self.uncertainty = uncertainty
        fields = ROUGHNESS_FIELDS + (('valid', '%.0f'),)
        if uncertainty is not None:
            fields += (('std_m', '%.3e'),)
        self.csv = RoughnessCsvWriter(csv_path, params.bin_m, rails, fields)
        self.stretches: List = []          # (from_m, to_m, rail, reason) for quality.csv
        self.consumers = BinConsumers(rails, params.bin_m, taps, shortest_m, detector_params,
                                      section_m)
        self.overview = ProfileOverview(params.bin_m)
        self.std_overview = ProfileOverview(params.bin_m, max_zooms=0)
        self.defects: List = []
        self.bins_written = 0
        self.support = None           # the track-change monitor's profile, if it ran
        # Sleeper passing out of the bins before every output (pipeline/support.py).
        self.sleepers = support or SupportStage(rails, params.bin_m, shortest_m, section_m)
        # The two rails' detectors run side by side (most of the refinement's time), and the
        # CSV is formatted and written beside them, in order, by a thread of its own.
        self._pool = ThreadPoolExecutor(max_workers=2)
        self._writer = ThreadPoolExecutor(max_workers=1)
        self._writes: List = []
        self._detecting: List = []
        # (wheel, WheelEstimate, WheelCondition) per instrumented wheel (pipeline/wheel_watch).
        self.wheels: List = []
        self.nominal_circumference_m = float('nan')
        self.withheld_at_flats = 0          # rail alerts that were a wheel flat's strikes

    @property
    def bands(self) -> np.ndarray:
        """The 1/3-octave bands of the section spectra (m)."""
        return self.consumers.bands

    @property
    def levels(self) -> Dict[str, np.ndarray]:
        """Section levels per rail: (sections, bands) arrays, dB re 1 um."""
        return self.consumers.level_table()

    def push(self, bins: Dict[str, Bins]) -> None:
        """Feed one block of refined bins to every output.

        The rails' detectors work on this block while the caller bins the next: their
        detections reach the overview at the next call, before the next block's bins (its
        zooms take defects up to 25 m after their bins).
        """
        self._collect()
        self._push_clean(self._with_std(self.sleepers.push(bins)))

    def _with_std(self, bins: Dict[str, Bins], flush: bool = False) -> Dict[str, Bins]:
        if self.uncertainty is None:
            return bins
        return self.uncertainty.push_all(bins, flush)

    def _push_clean(self, bins: Dict[str, Bins]) -> None:
        for rail, b in bins.items():
            if len(b.chainage_m):
                more = {} if self.uncertainty is None else {'std_m': b.std_m}
                self._writes.append(self._writer.submit(self.csv.push, rail, b.chainage_m,
                                                        b.roughness_m, valid=b.valid, **more))
                self.overview.push_bins(rail, b.chainage_m, b.roughness_m)
                if b.std_m is not None:
                    self.std_overview.push_bins(rail, b.chainage_m, b.std_m)
                self.bins_written += len(b.chainage_m)
        while self._writes and self._writes[0].done():
            self._writes.pop(0).result()            # raise what went wrong, if anything
        self._detecting = [self._pool.submit(self.consumers.push_rail, rail, b)
                           for rail, b in bins.items() if len(b.chainage_m)]

    def _collect(self) -> None:
        """Wait for the detectors' work on the previous block; hand on what they found."""
        for job in self._detecting:
            found, _ = job.result()
            self._found(found)
        self._detecting = []
        self.stretches += self.consumers.take_stretches()

    def _found(self, defects) -> None:
        # The voids found, and the welds/squats not within one (pipeline/support.py).
        defects = self.sleepers.screen(defects)
        self.defects += defects
        self.overview.push_defects(defects)

    def close(self) -> None:
        """End of the run: last detections and sections, the CSV's last rows."""
        self._collect()
        self._push_clean(self._with_std(self.sleepers.flush(), flush=True))
        self._collect()
        self._pool.shutdown()
        for job in self._writes:
            job.result()
        self._writer.shutdown()
        found, _ = self.consumers.finish()
        self._found(found)
        self.defects.sort(key=lambda d: d.chainage_m)
        self.stretches = sorted(self.stretches + self.consumers.take_stretches(final=True))
        self.overview.finish()
        self.std_overview.finish()
        self.csv.close()
        if not self.bins_written:
            from ..errors import UserError
            raise UserError('no roughness could be estimated (is the train moving?)')

    def write_tables(self, out_dir: Path, summary: Dict) -> None:
        """Write ``defects.csv``, ``sections.csv``, ``quality.csv`` (and the wheels' files)."""
        write_defects_csv(out_dir / 'defects.csv', self.defects)
        if self.wheels:
            write_wheels_csv(out_dir / 'wheels.csv', self.wheels, self.nominal_circumference_m)
            write_wheel_flats_csv(out_dir / 'wheel_flats.csv', self.wheels)
        write_quality_csv(out_dir / 'quality.csv', self.stretches)
        write_sections_csv(out_dir / 'sections.csv', list(self.consumers.sections.values()),
                           self.support, self.sleepers.rows, self._section_uncertainty())

    def _section_uncertainty(self):
        """Return the +-dB of a section's levels at the speed in its middle (None: no std)."""
        stage = self.uncertainty
        if stage is None:
            return None

        def u_db(rail, start_m, levels_db, valid_m):
            speed = float(stage.speed_at(np.array([start_m + 0.5 * self.consumers.section_m]))[0])
            return stage.section_uncertainty_db(rail, self.bands, levels_db, valid_m, speed)
        return u_db

    def quality_summary(self) -> Dict:
        """Return the ``quality`` entry of ``summary.json``: how much held, and why not."""
        per_rail = {}
        for rail, fraction in self.consumers.valid_fractions().items():
            lengths: Dict[str, float] = {}
            for lo, hi, r, why in self.stretches:
                if r == rail:
                    lengths[why] = lengths.get(why, 0.0) + (hi - lo)
            per_rail[rail] = {'valid_fraction': round(fraction, 4) if fraction == fraction
                              else None,
                              'invalid_m_by_reason': {k: round(v, 2) for k, v in
                                                      sorted(lengths.items())}}
        return {'quality': per_rail}

    def screen_wheel_flats(self) -> None:
        """Take out of the rail defects what lies at a found wheel flat's strikes."""
        from ..pipeline.wheel_watch import at_flat_strike
        kept = [d for d in self.defects if d.kind == 'void' or
                not at_flat_strike(d.chainage_m, d.rail, self.wheels)]
        self.withheld_at_flats = len(self.defects) - len(kept)
        self.defects = kept

    def wheel_summary(self) -> Dict:
        """Return the ``wheels`` entry of ``summary.json``: each wheel in a few numbers."""
        out = {}
        for wheel, estimate, condition in self.wheels:
            out[wheel_name(wheel)] = {
                'detected': bool(estimate.detected),
                'circumference_m': round(condition.circumference_m, 5),
                'polygon_order': condition.polygon_order if condition.polygon_found else None,
                'polygon_amplitude_m': condition.polygon_amplitude_m
                if condition.polygon_found else None,
                'flats': len(condition.flats),
                'bins_left_out_at_flat_strikes': int(estimate.masked_bins),
                'worst_band_above_limit_db': _rounded(worst_excess_db(condition))}
        if self.wheels:
            out['rail_alerts_at_flat_strikes'] = self.withheld_at_flats
        return out

    def wheel_warnings(self) -> List[str]:
        """One line per wheel flat found (``summary.json: warnings``)."""
        return [f'wheel flat on {wheel_name(wheel)}: {flat.depth_m * 1e3:.2f} mm deep, '
                f'{flat.length_m * 1e3:.0f} mm long (wheel_flats.csv)'
                for wheel, _, condition in self.wheels for flat in condition.flats]

    def section_summary(self) -> Dict:
        """Return the ``sections`` entry of ``summary.json``."""
        with np.errstate(invalid='ignore'):
            exceeding = {rail: int(np.sum(worst_band_excess_db(levels, self.bands) > 0))
                         for rail, levels in self.levels.items()}
        return {'sections': {'section_m': self.consumers.section_m,
                             'bands_m': [float(b) for b in self.bands],
                             'sections_exceeding_iso3095': exceeding}}

    def draw(self, out_dir: Path, summary: Dict, roughness: bool = True) -> None:
        """Draw ``roughness.png`` (overview, zooms, spectrum; unless told not) and sections."""
        from .figures import roughness_figure, sections_figure, support_figure
        sections = list(self.consumers.sections.values())
        if roughness:
            roughness_figure(self.overview, self.defects, summary, out_dir / 'roughness.png',
                             sections=sections, stretches=self.stretches,
                             std=self.std_overview)
        sections_figure(sections, out_dir / 'sections.png')
        if any(np.isfinite(row.line_um) for row in self.sleepers.rows):
            support_figure(self.sleepers.rows, out_dir / 'support.png')


def _rounded(value: float, digits: int = 2):
    """Round for the summary; None where not a number."""
    return round(value, digits) if np.isfinite(value) else None
