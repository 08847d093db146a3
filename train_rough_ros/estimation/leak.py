"""The other rail's leak into a one-sided layout's estimate, equalised per wheel.

With the sensors on one side only, the filter's inputs are that side's wheels and the other
rail is an unknown disturbance: each wheel's estimate is ``r_s + M r_u``, the other rail's
roughness ``r_u`` reaching it through the wheelset's roll (``M = H_s^+ H_u``,
:func:`~train_rough_ros.model.discretize.uninstrumented_leak`). Near the frequency where a
one-sided axle box's responses to the wheelset's roll and bounce cancel (~161 Hz on the
default coach) ``|M|^2`` peaks at ~3, and the estimate's power there is ``1 + leak`` times
the rail's (+2.6 dB in that 1/3 octave: 12.5 cm at 20 m/s, 16 cm at 27.5 m/s; measured
against a simulation with the other rail smooth, ``docs/layout_results.md``).

:class:`LeakEqualizer` filters each wheel's roughness in time by the linear-phase FIR of gain
``(1 + leak(f))^-1/2`` (:func:`~train_rough_ros.model.discretize.leak_equalizer_taps`):
a level correction assuming both rails alike in spectrum, not a separation (a smooth other
rail comes out up to 2.6 dB low in that band). Its delay, ``(taps - 1) / 2`` samples
(0.256 s at 1 kHz), is handled like the smoother's lag: each row comes out with the stamp,
flight flag and sample index of the row ``delay`` earlier (those before the start dropped),
and :meth:`LeakEqualizer.flush` hands out the last ``delay`` rows at a gap or the end.
"""
from typing import Optional, Tuple

import numpy as np


class LeakEqualizer:
    """Per-wheel FIR ``taps`` (n_in, L), L odd, in a streaming, chunk-invariant form."""

    def __init__(self, taps: np.ndarray):
        self.taps = np.asarray(taps, dtype=float)
        self.length = self.taps.shape[1]
        self.delay = (self.length - 1) // 2
        self.reset()

    def reset(self) -> None:
        """Start again (a filter restart): nothing held."""
        m, held = self.taps.shape[0], self.length - 1
        self._x = np.zeros((held, m))
        self._unknown = np.zeros((held, m), dtype=bool)
        self._t = np.full(self.delay, np.nan)              # the rows' stamps, ``delay`` late
        self._flight = np.zeros((self.delay, m), dtype=bool)
        self._index = np.full(self.delay, -1, dtype=np.int64)

    def run(self, t_s: np.ndarray, r: np.ndarray, unknown: np.ndarray,
            flight: Optional[np.ndarray], index: np.ndarray) -> Tuple:
        """Filter rows ``r`` (n, n_in); return ``(t_s, r, unknown, flight, index)`` delayed.

        A row is unknown where any input row within the filter's span was; rows whose
        stamp lies before the start (the padding) are left out.
        """
        n = len(t_s)
        if not n:
            return t_s, r, unknown, flight, index
        x = np.vstack([self._x, np.where(unknown | ~np.isfinite(r), 0.0, r)])
        out = np.empty((n, x.shape[1]))
        for i in range(x.shape[1]):
            out[:, i] = np.convolve(x[:, i], self.taps[i], mode='valid')
        marks = np.vstack([self._unknown, unknown])
        spread = np.lib.stride_tricks.sliding_window_view(marks, self.length, axis=0).any(-1)
        self._x, self._unknown = x[-(self.length - 1):], marks[-(self.length - 1):]
        flight = np.zeros_like(unknown) if flight is None else flight
        t = np.concatenate([self._t, t_s])
        f = np.vstack([self._flight, flight])
        k = np.concatenate([self._index, index])
        self._t, self._flight, self._index = t[n:], f[n:], k[n:]
        real = np.isfinite(t[:n])
        return t[:n][real], out[real], spread[real], f[:n][real], k[:n][real]

    def flush(self) -> Tuple:
        """Hand out the last ``delay`` rows (zeros taken beyond the data), then restart."""
        m = self.taps.shape[0]
        rows = self.run(np.full(self.delay, np.nan), np.zeros((self.delay, m)),
                        np.zeros((self.delay, m), dtype=bool), None,
                        np.full(self.delay, -1, dtype=np.int64))
        self.reset()
        return rows
