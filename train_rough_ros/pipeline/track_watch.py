"""Live: where the track differs from the calibrated model, over the last kilometre.

The node's counterpart of the offline track-change check (:mod:`~train_rough_ros.estimation.
track_change`): the same monitor on the same instants, each window placed at its wheelset's
chainage with the odometry known then, the flagged zones of the last ``KEEP_M`` of track
given to ``/diagnostics`` (``roughness_node: calibration``). It runs once a calibration is in
use (a calibration file's, or ``auto``'s first fit): the monitor's reference is the rails'
smooth spectrum that calibration found.
"""
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..estimation.model_calibration import fit_band_hz
from ..estimation.track_change import support_profile, TrackChangeMonitor
from ..model.linear import Track
from ..model.vehicle import Vehicle

KEEP_M = 1000.0                # track over which the zones are reported


class TrackWatch:
    """Feed instants; :meth:`zones` are the recent stretches of other track (module doc)."""

    def __init__(self, vehicle: Vehicle, track: Optional[Track], fs_hz: float,
                 reference_cubics: Dict[str, Sequence[float]], cutoff_hz: Optional[float] = None):
        self.monitor = TrackChangeMonitor(vehicle, track, fs_hz, reference_cubics,
                                          fit_band_hz(fs_hz, cutoff_hz))
        self.offsets = vehicle.wheelset_offsets_m
        self.placed: List[tuple] = []            # (wheel chainage m, WindowFit)

    def push(self, t_s: np.ndarray, accel_mps2: np.ndarray, odometry: np.ndarray,
             chainage_m: Callable[[float], float]) -> None:
        """Add instants; place the new windows with ``chainage_m(t)`` (the reference point)."""
        before = len(self.monitor.fits)
        self.monitor.push(t_s, accel_mps2, odometry)
        for fit in self.monitor.fits[before:]:
            self.placed.append((chainage_m(fit.t_mid_s) + self.offsets[fit.wheelset - 1], fit))
        del self.monitor.fits[:]                 # placed: the monitor need not keep them
        if self.placed:
            newest = max(x for x, _ in self.placed)
            self.placed = [(x, f) for x, f in self.placed if x >= newest - KEEP_M]

    def zones(self) -> List[Dict]:
        """Return the flagged stretches of the last ``KEEP_M`` (as the offline zones)."""
        if not self.placed:
            return []
        where = {(f.t_mid_s, f.wheelset): x for x, f in self.placed}
        return support_profile([f for _, f in self.placed],
                               lambda t_s, wheelset: where[(t_s, wheelset)]).zones()
