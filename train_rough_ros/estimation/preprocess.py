"""Pre-processing of axle-box samples: grouping by stamp, gravity and bias removal.

Everything here is causal so that the same code runs live: a sample is never changed by the
samples after it.
"""
from typing import Sequence, Tuple

import numpy as np

from .dsp import first_order_lowpass


def group_samples(stamps_ns: Sequence[np.ndarray], values: Sequence[np.ndarray],
                  tolerance_ns: int, *more: Sequence[np.ndarray]) -> Tuple[np.ndarray, ...]:
    """Align per-sensor series on common sample instants.

    ``stamps_ns[i]`` (n_i,) and ``values[i]`` (n_i,) belong to sensor ``i``. Stamps closer than
    ``tolerance_ns`` to the previous instant join it. Returns the instants (n,) in ns (the
    earliest stamp of each group) and a (n, n_sensors) array with NaN where a sensor has no
    sample; a second sample of one sensor in the same instant (a duplicate) is dropped.
    Each further per-sensor series in ``more`` (shaped like ``values``) is tabulated on the
    same instants, its table returned after the first.
    """
    series = (values,) + more
    all_stamps = np.concatenate([np.asarray(s, dtype=np.int64) for s in stamps_ns])
    if len(all_stamps) == 0:
        empty = np.zeros((0, len(stamps_ns)))
        return (np.zeros(0, dtype=np.int64),) + tuple(empty.copy() for _ in series)
    ordered = np.sort(all_stamps)
    starts = np.concatenate([[True], np.diff(ordered) > tolerance_ns])
    instants = ordered[starts]
    tables = tuple(np.full((len(instants), len(stamps_ns)), np.nan) for _ in series)
    for i, stamp in enumerate(stamps_ns):
        row = np.searchsorted(instants, np.asarray(stamp, dtype=np.int64), side='right') - 1
        keep = np.concatenate([[True], np.diff(row) != 0]) if len(row) else row.astype(bool)
        for table, columns in zip(tables, series):
            table[row[keep], i] = np.asarray(columns[i], dtype=float)[keep]
    return (instants,) + tables


class BiasRemover:
    """Causal removal of gravity and static bias, per sensor.

    ``b_k = b_{k-1} + alpha_k (y_k - b_{k-1})`` with ``alpha_k = max(1/k, 1/(tau fs))``: the
    running mean of the first ``tau fs`` samples, then an exponential mean of time constant
    ``tau`` (a first-order high-pass at ``1/(2 pi tau)``, far below the roughness band). The
    model has no response at 0 Hz, so any offset left in would drive the random-walk input.
    """

    def __init__(self, n_sensors: int, time_constant_s: float, fs_hz: float):
        self.n_long = max(1, int(round(time_constant_s * fs_hz)))
        self.mean = np.zeros(n_sensors)
        self.count = np.zeros(n_sensors, dtype=np.int64)
        # The warm-up's running sum, kept as such: recomputing it as mean * count at each
        # call would make the result depend (in the last bits) on how the data was chunked.
        self.total = np.zeros(n_sensors)

    def apply(self, accel: np.ndarray) -> np.ndarray:
        """Return ``accel`` (n, n_sensors) minus each sensor's running bias; NaN stays NaN."""
        out = np.empty_like(accel, dtype=float)
        for i in range(accel.shape[1]):
            out[:, i] = self._one(accel[:, i], i)
        return out

    def _one(self, y: np.ndarray, i: int) -> np.ndarray:
        out = np.full(len(y), np.nan)
        valid = np.flatnonzero(np.isfinite(y))
        values = y[valid]
        if len(values) == 0:
            return out
        bias = np.empty(len(values))
        count = int(self.count[i])
        n_warm = int(np.clip(self.n_long - count, 0, len(values)))
        if n_warm:
            k = count + 1 + np.arange(n_warm)
            sums = np.cumsum(np.concatenate([[self.total[i]], values[:n_warm]]))[1:]
            bias[:n_warm] = sums / k
            self.total[i] = sums[-1]
        if n_warm < len(values):
            a = 1.0 / self.n_long
            start = bias[n_warm - 1] if n_warm else self.mean[i]
            bias[n_warm:] = first_order_lowpass(a, values[n_warm:], start)
        out[valid] = values - bias
        self.mean[i] = bias[-1]
        self.count[i] = count + len(values)
        return out
