"""Where the estimate holds: the reasons a bin is not valid, as bits of one flag per bin.

Each instant's per-wheel roughness carries a flag (``uint8``, 0: valid), each set bit a
reason the linear inversion does not hold there; the binning carries it onto the chainage
grid with the roughness (a bin takes the flags of the samples it is interpolated from and of
any left out between them) and fuses it per rail (the flags of the wheels that gave the bin
its value; where none did, theirs and :data:`NO_DATA`). A bin is valid when its flag is 0
and its value finite. ``roughness.csv`` has ``left_valid``/``right_valid``, ``quality.csv``
the stretches of each reason (:class:`StretchRecorder`).

The reasons, and how each is decided (lengths measured in ``docs/quality_results.md``):

- ``startup``: the filter's first ``STARTUP_S`` after it starts or restarts after a gap (its
  transient, and the bias removal's and the drift high-pass's settling), and the bins within
  ``EDGE_FRACTION_OF_HALF`` of the band-pass's half length of a stretch without data (at
  the start, at the end, around a gap: the band-pass reads zeros across the edge). Measured
  (``scripts/bench_quality.py``): bins of a run started later differ from those of a run
  already under way by 8-40 % of the signal 2.5 m in, 2-4 % from 4 m on, at 20 m/s.
- ``wheel_flight``: the filter's own contact force ``P0 + k_H (r - G u)`` (static load plus
  the linear contact spring over the estimated deflection) below ``FLIGHT_LOAD_FRACTION P0``:
  the wheel leaves or nearly leaves the rail and the linear contact no longer holds. The
  stretch is widened by ``FLIGHT_LEAD_M`` before it (the estimated force dips some 5 ms after
  the wheel leaves: 8-10 cm at 20 m/s behind the truth's flights at the squats) and
  ``FLIGHT_MARGIN_M`` after.
- ``speed_below_minimum``: below ``min_speed_mps`` nothing is binned.
- ``blanked``: a wheel left out after missing samples (and its wheelset partner).
- ``calibration``: live, before the odometry scale or the model has been calibrated.
- ``no_data``: no wheel gave the bin a value (a gap, or before and after the run).
"""
from typing import Dict, List, Tuple

import numpy as np

STARTUP = 1
WHEEL_FLIGHT = 2
SPEED_BELOW_MINIMUM = 4
BLANKED = 8
CALIBRATION = 16
NO_DATA = 32

# What withholds alerts: the estimate is not yet (or no longer) there. Not a wheel flight: a
# squat throws the wheel, the flight is its impact; not the calibration: the alert is there,
# only placed with the odometry as it is.
DETECTION_BLOCKING = STARTUP | SPEED_BELOW_MINIMUM | BLANKED | NO_DATA

REASONS: Dict[int, str] = {STARTUP: 'startup', WHEEL_FLIGHT: 'wheel_flight',
                           SPEED_BELOW_MINIMUM: 'speed_below_minimum', BLANKED: 'blanked',
                           CALIBRATION: 'calibration', NO_DATA: 'no_data'}

STARTUP_S = 0.25              # the filter's start-up transient (measured, module doc)
# Of the band-pass's half length (1.5 longest wavelengths): 1.3 longest wavelengths, 3.9 m.
EDGE_FRACTION_OF_HALF = 0.87
FLIGHT_LOAD_FRACTION = 0.0    # contact force below zero (measured: docs/quality_results.md)
FLIGHT_MARGIN_M = 0.05        # a flight's stretch widened this much after it ...
FLIGHT_LEAD_M = 0.15          # ... and this much before: the estimate dips ~5 ms late
MERGE_M = 0.1                 # stretches of one reason closer than this are one


def flags_of_gaps(values: np.ndarray, flags: np.ndarray, carry: int = 0):
    """Split the flags of the kept samples from those of the left-out ones between them.

    ``values`` (n,) with NaN where a sample is left out, ``flags`` (n,) uint8, ``carry`` the
    flags of left-out samples at the end of the previous call. Returns, for the kept samples
    (k,), their own flags and those of the left-out samples just before each (since the
    kept one before it), and the new carry. The bins between two kept samples take both
    samples' own flags and the second's left-out ones.
    """
    flags = np.asarray(flags, dtype=np.uint8)
    kept = np.flatnonzero(np.isfinite(values))
    if not len(kept):
        rest = int(np.bitwise_or.reduce(flags)) if len(flags) else 0
        return flags[kept], flags[kept], carry | rest
    dropped = np.where(np.isfinite(values), 0, flags).astype(np.uint8)
    # reduceat over [previous kept + 1 .. this kept]: each group ends at a kept sample.
    starts = np.concatenate([[0], kept[:-1] + 1])
    before = np.bitwise_or.reduceat(dropped[:kept[-1] + 1], starts)
    before[0] |= carry
    tail = flags[kept[-1] + 1:]
    return flags[kept], before, int(np.bitwise_or.reduce(tail)) if len(tail) else 0


def dilate(mask: np.ndarray, before: int, after: int) -> np.ndarray:
    """Widen the runs of True in ``mask`` by ``before`` elements before, ``after`` after."""
    if not mask.any() or (before <= 0 and after <= 0):
        return mask.copy()
    counts = np.concatenate([[0], np.cumsum(mask, dtype=np.int64)])
    n = len(mask)
    index = np.arange(n)
    lo = np.clip(index - after, 0, n)
    hi = np.clip(index + before + 1, 0, n)
    return counts[hi] - counts[lo] > 0


class StretchRecorder:
    """The stretches of each reason of one rail, as its bins arrive (for ``quality.csv``).

    ``push(chainage_m, flags, valid)`` the rail's finished bins in order; :meth:`closed`
    hands out the stretches that can no longer grow (``(from_m, to_m, reason)``), and
    :meth:`finish` the rest. Stretches of one reason less than ``merge_m`` apart are one:
    a compact record. Also counts the bins and the valid ones.
    """

    def __init__(self, bin_m: float, merge_m: float = MERGE_M):
        self.bin_m, self.merge_m = bin_m, merge_m
        self.open: Dict[int, List[float]] = {}      # reason bit -> [from_m, last bin m]
        self.done: List[Tuple[float, float, str]] = []
        self.bins = 0
        self.valid_bins = 0
        self.last_m = -np.inf

    def push(self, chainage_m: np.ndarray, flags: np.ndarray, valid: np.ndarray) -> None:
        """Add finished bins: chainage (n,), flags (n,) uint8, valid (n,) bool."""
        if not len(chainage_m):
            return
        self._missing(chainage_m)
        self.bins += len(chainage_m)
        self.valid_bins += int(valid.sum())
        self.last_m = float(chainage_m[-1])
        for bit, name in REASONS.items():
            on = np.flatnonzero((flags & bit) != 0)
            if not len(on):
                continue
            x = chainage_m[on]
            # Runs of this reason: a new one where the next flagged bin is beyond merge_m.
            breaks = np.flatnonzero(np.diff(x) > self.merge_m + 1.5 * self.bin_m)
            firsts = np.concatenate([[0], breaks + 1])
            lasts = np.concatenate([breaks, [len(x) - 1]])
            for k, (i, j) in enumerate(zip(firsts, lasts)):
                current = self.open.get(bit)
                if current is not None and x[i] - current[1] <= self.merge_m + 1.5 * self.bin_m:
                    current[1] = float(x[j])
                else:
                    if current is not None:
                        self._close(bit)
                    self.open[bit] = [float(x[i]), float(x[j])]
        for bit in list(self.open):
            if self.last_m - self.open[bit][1] > self.merge_m + 1.5 * self.bin_m:
                self._close(bit)

    def _missing(self, chainage_m: np.ndarray) -> None:
        """Stretches with no bin at all (left out upstream, e.g. a gap): ``no_data``."""
        x = np.concatenate([[self.last_m], chainage_m]) if np.isfinite(self.last_m) \
            else chainage_m
        for k in np.flatnonzero(np.diff(x) > 1.5 * self.bin_m):
            self.done.append((float(x[k] + 0.5 * self.bin_m), float(x[k + 1] - 0.5 * self.bin_m),
                              REASONS[NO_DATA]))

    def _close(self, bit: int) -> None:
        lo, hi = self.open.pop(bit)
        self.done.append((lo - 0.5 * self.bin_m, hi + 0.5 * self.bin_m, REASONS[bit]))

    def closed(self) -> List[Tuple[float, float, str]]:
        """Return the stretches completed since the last call."""
        out, self.done = sorted(self.done), []
        return out

    def finish(self) -> List[Tuple[float, float, str]]:
        """End of the run: close every stretch; return those not yet handed out."""
        for bit in list(self.open):
            self._close(bit)
        return self.closed()

    @property
    def valid_fraction(self) -> float:
        """Share of the bins so far that are valid (NaN before any)."""
        return self.valid_bins / self.bins if self.bins else float('nan')
