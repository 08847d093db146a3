"""A run's filtered inputs and odometry kept on disk, for binning them again at the end.

Offline, the odometry scale is known best once the whole run is seen, and the identifiable
band once its top speed is; the first pass bins with what it knows at each moment (as the node
does). :class:`History` keeps what the binning needs -- each instant's time and per-wheel
roughness, the odometry, where the filter restarted -- in files under a scratch folder, so
that memory stays bounded whatever the run's length (an hour at 1 kHz with 8 wheels is
~260 MB on disk, never in memory at once), and :meth:`History.blocks` reads it back in blocks
for the refinement.
"""
from pathlib import Path
from typing import Iterator, List, Optional, Tuple

import numpy as np

BLOCK_ROWS = 100_000        # rows read back at a time: ~7 MB with 8 wheels


class History:
    """Append-only store of ``(t_s, r_m[wheels])`` rows and odometry rows (see module)."""

    def __init__(self, folder: Path, n_wheels: int):
        folder.mkdir(parents=True, exist_ok=True)
        self.n_wheels = n_wheels
        self._samples_path = folder / 'samples.f64'
        self._flags_path = folder / 'flags.u8'
        self._odometry_path = folder / 'odometry.f64'
        self._samples = open(self._samples_path, 'wb')
        self._flags = open(self._flags_path, 'wb')
        self._odometry = open(self._odometry_path, 'wb')
        self.rows = 0
        self.restarts: List[int] = []          # row index where the filter restarted

    def add_samples(self, t_s: np.ndarray, r_m: np.ndarray,
                    flags: Optional[np.ndarray] = None) -> None:
        """Append instants: times (n,) in s, per-wheel roughness (n, wheels) in m, and flags.

        ``flags`` (n, wheels) uint8, the quality flags (:mod:`.quality`); None: all 0.
        """
        if len(t_s):
            block = np.column_stack([t_s, r_m]).astype(np.float64)
            self._samples.write(block.tobytes())
            if flags is None:
                flags = np.zeros((len(t_s), self.n_wheels), np.uint8)
            self._flags.write(np.ascontiguousarray(flags, dtype=np.uint8).tobytes())
            self.rows += len(t_s)

    def add_odometry(self, t_s: np.ndarray, distance_m: np.ndarray,
                     speed_mps: np.ndarray) -> None:
        """Append odometry rows as the estimator accepted them (time, distance, speed)."""
        if len(t_s):
            self._odometry.write(np.column_stack([t_s, distance_m, speed_mps]).tobytes())

    def mark_restart(self) -> None:
        """Mark that the filter restarts before the next row: bins must not bridge it."""
        self.restarts.append(self.rows)

    def odometry(self) -> np.ndarray:
        """All odometry rows (k, 3): ~9 MB per hour at 100 Hz, read once at the end."""
        self._odometry.flush()
        return np.fromfile(self._odometry_path, dtype=np.float64).reshape(-1, 3)

    def blocks(self) -> Iterator[Tuple[np.ndarray, np.ndarray, np.ndarray, bool]]:
        """Yield ``(t_s, r_m, flags, restart_before)`` blocks in order, never across a restart."""
        self._samples.flush()
        self._flags.flush()
        if not self.rows:
            return
        width = 1 + self.n_wheels
        edges = sorted(set([0, self.rows] + [r for r in self.restarts if 0 < r < self.rows]))
        # Plain reads, not a memory map: the pages of a map stay resident once touched, and
        # an hour's history would then count in full in the process's memory.
        with open(self._samples_path, 'rb') as stream, open(self._flags_path, 'rb') as marks:
            for a, b in zip(edges[:-1], edges[1:]):
                for start in range(a, b, BLOCK_ROWS):
                    stop = min(start + BLOCK_ROWS, b)
                    stream.seek(start * width * 8)
                    block = np.fromfile(stream, dtype=np.float64,
                                        count=(stop - start) * width).reshape(-1, width)
                    marks.seek(start * self.n_wheels)
                    flags = np.fromfile(marks, dtype=np.uint8,
                                        count=(stop - start) * self.n_wheels)
                    yield (block[:, 0], block[:, 1:], flags.reshape(-1, self.n_wheels),
                           start == a and a in self.restarts)

    def close(self) -> None:
        """Close the files (they are deleted with the scratch folder)."""
        self._samples.close()
        self._flags.close()
        self._odometry.close()
