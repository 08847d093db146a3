"""The uncertainty stage of the bin stream: each bin's standard deviation, and each section's.

After the support stage (the sleeper line out), offline and live alike: one
:class:`~train_rough_ros.estimation.uncertainty.BinUncertainty` per rail gives each
published bin its ``std_m`` (the filter's noise floor at the bin's speed plus the model error
the roughness itself implies, :mod:`~train_rough_ros.estimation.uncertainty`). It needs the
bins up to ``LOOKAHEAD_M`` ahead, so the stage holds that much of each rail's bins (50 ms at
20 m/s live). :meth:`UncertaintyStage.section_uncertainty_db` gives a section's band levels
their +-dB against the section's own roughness (:func:`~train_rough_ros.estimation.
uncertainty.section_level_error_db`).
"""
from dataclasses import replace
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..estimation.binning import Bins, concatenate_bins, merge_bins
from ..estimation.uncertainty import rail_uncertainties, section_level_error_db

LOOKAHEAD_M = 1.0        # the bins a bin's std waits for (its model error's window)


class UncertaintyStage:
    """Per-bin std for each rail's bins (module doc); ``speed_at(chainage_m)`` gives m/s."""

    def __init__(self, estimator, speed_at: Callable[[np.ndarray], np.ndarray],
                 shortest_m: Optional[float] = None, taps: Optional[np.ndarray] = None):
        self.rails = rail_uncertainties(estimator, lookahead_m=LOOKAHEAD_M,
                                        shortest_m=shortest_m, taps=taps)
        self.speed_at = speed_at
        self._held: Dict[str, List[Bins]] = {rail: [] for rail in self.rails}

    def push(self, bins: Dict[str, Bins]) -> Dict[str, Bins]:
        """Take each rail's new bins; return those whose std is now known, std attached."""
        out = {}
        for rail, b in bins.items():
            if rail not in self.rails or not len(b.chainage_m):
                continue
            self._held[rail].append(b)
            std = self.rails[rail].push(b.roughness_m, self.speed_at(b.chainage_m))
            ready = self._release(rail, len(std), std)
            if ready is not None:
                out[rail] = ready
        return out

    def flush(self) -> Dict[str, Bins]:
        """End of the bins: those still held, with their std."""
        out = {}
        for rail, estimator in self.rails.items():
            std = estimator.flush()
            ready = self._release(rail, len(std), std)
            if ready is not None:
                out[rail] = ready
        return out

    def push_all(self, bins: Dict[str, Bins], flush: bool = False) -> Dict[str, Bins]:
        """Push, and with ``flush`` end the data too; the bins ready after both."""
        out = self.push(bins)
        return merge_bins(out, self.flush()) if flush else out

    def _release(self, rail: str, count: int, std: np.ndarray):
        """Hand out the first ``count`` held bins of ``rail`` with ``std``."""
        if not count:
            return None
        held = concatenate_bins(self._held[rail]) if len(self._held[rail]) > 1 \
            else self._held[rail][0]
        ready = held.take(slice(0, count))
        rest = held.take(slice(count, None))
        self._held[rail] = [rest] if len(rest.chainage_m) else []
        return replace(ready, std_m=std)

    def section_uncertainty_db(self, rail: str, bands_m: Sequence[float], levels_db,
                               valid_length_m: float, speed_mps: float) -> np.ndarray:
        """+-dB (one standard deviation) of a section's band levels (``levels_db``, re 1 um)."""
        estimator = self.rails.get(rail)
        bands = np.asarray(bands_m, dtype=float)
        if estimator is None or valid_length_m <= 0:
            return np.full(len(bands), np.nan)
        variance = (1e-6 * 10.0 ** (np.asarray(levels_db, dtype=float) / 20.0)) ** 2
        share = estimator.noise_share(speed_mps, variance)
        out = section_level_error_db(bands, valid_length_m, share)
        return np.where(np.isfinite(levels_db), out, np.nan)
