"""What the figures of a run need, gathered as the bins arrive: an envelope and zooms.

Per rail, :class:`ProfileOverview` keeps the minimum and maximum of the bins in cells, one
bin each at first; past ``max_cells`` the cells are merged pairwise (the cell length doubles:
an hour at 20 m/s, 72 km, ends in cells of 0.64 m), so memory stays bounded whatever the
run's length. A figure reduces the cells further to its pixels
(:meth:`ProfileOverview.envelope`). Around the defects it keeps zooms of the raw bins: each
rail's newest block of bins and the ``history_m`` before it wait in a ring buffer, since the
detector reports a defect up to ``delay_m`` behind the newest bin (push a block's bins, then
the defects its detector push returned); a defect's window is cut once the bins after it
are in. At most ``max_zooms`` are kept, the highest-scored (then deepest).
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

MAX_CELLS = 1 << 17          # per rail: an hour at 20 m/s (72 km) in cells of 0.64 m
ZOOM_HALF_M = 5.0
HISTORY_M = 30.0             # >= ZOOM_HALF_M + the detector's delay (~12 m)
MAX_ZOOMS = 12


@dataclass
class Zoom:
    """The raw bins within ``half_m`` of one defect."""

    defect: object
    chainage_m: np.ndarray
    roughness_m: np.ndarray


class _Envelope:
    """Min/max per cell of one rail; cell ``c`` holds the bins ``b`` with ``b >> level == c``.

    ``b = round(chainage / bin_m)`` is the bin's index on the grid, so a cell is ``2**level``
    whole bins and merging cells pairwise (``level + 1``) keeps every bin in one cell.
    """

    def __init__(self, bin_m: float):
        self.bin_m = bin_m
        self.level = 0
        self.first: Optional[int] = None  # cell index of the arrays' element 0
        self.used = 0                     # cells in use (the arrays grow by doubling)
        self.lo = np.zeros(0)
        self.hi = np.zeros(0)

    @property
    def cell_m(self) -> float:
        """Length of a cell (m)."""
        return self.bin_m * 2 ** self.level

    def push(self, x: np.ndarray, r: np.ndarray) -> None:
        cells = np.round(x / self.bin_m).astype(np.int64) >> self.level
        if self.first is None:
            self.first = int(cells[0])
        starts = np.flatnonzero(np.concatenate([[True], np.diff(cells) != 0]))
        with np.errstate(invalid='ignore'):
            lo, hi = np.fmin.reduceat(r, starts), np.fmax.reduceat(r, starts)
        index = cells[starts] - self.first
        if index[-1] >= len(self.lo):
            grow = max(index[-1] + 1, 2 * len(self.lo)) - len(self.lo)
            self.lo = np.concatenate([self.lo, np.full(grow, np.nan)])
            self.hi = np.concatenate([self.hi, np.full(grow, np.nan)])
        self.lo[index] = np.fmin(self.lo[index], lo)
        self.hi[index] = np.fmax(self.hi[index], hi)
        self.used = max(self.used, int(index[-1]) + 1)

    def coarsen(self) -> None:
        """Merge cells pairwise (``level + 1``: the cell length doubles)."""
        lo, hi = self.lo[:self.used], self.hi[:self.used]
        if self.first % 2:                  # element 0 must be an even cell
            lo, hi = np.concatenate([[np.nan], lo]), np.concatenate([[np.nan], hi])
            self.first -= 1
        if len(lo) % 2:
            lo, hi = np.concatenate([lo, [np.nan]]), np.concatenate([hi, [np.nan]])
        with np.errstate(invalid='ignore'):
            self.lo, self.hi = np.fmin(lo[::2], lo[1::2]), np.fmax(hi[::2], hi[1::2])
        self.first //= 2
        self.used = len(self.lo)
        self.level += 1

    def edges_m(self, count: int, factor: int) -> np.ndarray:
        """Chainage of the edges of ``count`` groups of ``factor`` cells from element 0."""
        first_bin = self.first * 2 ** self.level
        return (first_bin + factor * 2 ** self.level * np.arange(count + 1) - 0.5) * self.bin_m


class ProfileOverview:
    """Envelope and defect zooms of every rail's bins, in bounded memory (see module doc)."""

    def __init__(self, bin_m: float, max_cells: int = MAX_CELLS,
                 zoom_half_m: float = ZOOM_HALF_M, history_m: float = HISTORY_M,
                 max_zooms: int = MAX_ZOOMS):
        if history_m < zoom_half_m or max_cells < 2:
            raise ValueError('need history_m >= zoom_half_m and max_cells >= 2')
        self.bin_m, self.max_cells = float(bin_m), int(max_cells)
        self.zoom_half_m, self.history_m, self.max_zooms = zoom_half_m, history_m, max_zooms
        self._envelopes: Dict[str, _Envelope] = {}
        self._recent: Dict[str, Tuple[np.ndarray, np.ndarray]] = {}   # the ring buffers
        self._waiting: Dict[str, List] = {}     # per rail, by chainage: windows not yet full
        self.zooms: List[Zoom] = []
        self.extent_m: Dict[str, List[float]] = {}    # per rail: first and last bin

    @property
    def rails(self) -> List[str]:
        """The rails that have had bins."""
        return sorted(self._envelopes)

    def push_bins(self, rail: str, chainage_m: np.ndarray, roughness_m: np.ndarray) -> None:
        """Add finished bins of ``rail`` (increasing chainage, NaN where unknown)."""
        x = np.asarray(chainage_m, dtype=float)
        if not len(x):
            return
        r = np.asarray(roughness_m, dtype=float)
        envelope = self._envelopes.setdefault(rail, _Envelope(self.bin_m))
        envelope.push(x, r)
        while envelope.used > self.max_cells:
            envelope.coarsen()
        extent = self.extent_m.setdefault(rail, [float(x[0]), float(x[-1])])
        extent[1] = float(x[-1])
        # The ring: this block and ``history_m`` before it (the detector reports a defect
        # with the push of the block that decided it, up to its delay before the block).
        old_x, old_r = self._recent.get(rail, (np.zeros(0), np.zeros(0)))
        keep = np.searchsorted(old_x, x[0] - self.history_m)
        self._recent[rail] = (np.concatenate([old_x[keep:], x]),
                              np.concatenate([old_r[keep:], r]))
        self._capture(rail, final=False)

    def push_defects(self, defects: Sequence) -> None:
        """Add detections (``rail``, ``chainage_m``, ``score``, ``depth_m``) to zoom on.

        A window is cut from the ring buffer once the bins ``zoom_half_m`` past the defect
        are in; defects may come before their bins, or after them if no more than
        ``history_m - zoom_half_m`` before the newest block's first bin.
        """
        for defect in defects:
            self._waiting.setdefault(defect.rail, []).append(defect)
        for rail, waiting in self._waiting.items():
            waiting.sort(key=lambda d: d.chainage_m)
            self._capture(rail, final=False)

    def finish(self) -> None:
        """End of the run: cut the windows still waiting with the bins there are."""
        for rail in self._waiting:
            self._capture(rail, final=True)

    def envelope(self, rail: str, pixels: Optional[int] = None):
        """Cell edges (k + 1,) and the min and max (k,) of ``rail``'s bins in each cell.

        With ``pixels``, neighbouring cells are merged so that at most ``pixels`` remain
        (each covering the same number of cells). Cells without a known bin are NaN.
        """
        e = self._envelopes[rail]
        lo, hi = e.lo[:e.used], e.hi[:e.used]
        factor = 1 if not pixels or len(lo) <= pixels else int(np.ceil(len(lo) / pixels))
        if factor > 1:
            pad = (-len(lo)) % factor
            lo = np.concatenate([lo, np.full(pad, np.nan)]).reshape(-1, factor)
            hi = np.concatenate([hi, np.full(pad, np.nan)]).reshape(-1, factor)
            with np.errstate(invalid='ignore'):
                lo, hi = np.fmin.reduce(lo, axis=1), np.fmax.reduce(hi, axis=1)
        return e.edges_m(len(lo), factor), lo, hi

    def cell_size_m(self, rail: str) -> float:
        """Return the current cell length of ``rail``'s envelope (m)."""
        return self._envelopes[rail].cell_m

    def _capture(self, rail: str, final: bool) -> None:
        waiting = self._waiting.get(rail, [])
        x, r = self._recent.get(rail, (np.zeros(0), np.zeros(0)))
        done = 0
        for defect in waiting:                  # by chainage: stop at the first not ready
            if not final and not (len(x) and x[-1] >= defect.chainage_m + self.zoom_half_m):
                break
            done += 1
            if self._ranks(defect):
                inside = np.abs(x - defect.chainage_m) <= self.zoom_half_m
                self.zooms.append(Zoom(defect, x[inside].copy(), r[inside].copy()))
                self.zooms.sort(key=lambda z: _rank(z.defect), reverse=True)
                del self.zooms[self.max_zooms:]
        del waiting[:done]

    def _ranks(self, defect) -> bool:
        """Whether ``defect`` would be among the ``max_zooms`` kept."""
        return len(self.zooms) < self.max_zooms or _rank(defect) > _rank(self.zooms[-1].defect)


def _rank(defect) -> Tuple[float, float]:
    return (float(defect.score), float(defect.depth_m))


def overview_of(chainage_m: np.ndarray, profiles: Dict[str, np.ndarray], defects: Sequence,
                bin_m: float, **options) -> ProfileOverview:
    """Build the overview of whole profiles in memory (``{rail: values}`` on ``chainage_m``).

    Fed as a stream would feed it, in blocks short enough for every defect's window to be
    cut before its bins leave the ring buffer.
    """
    overview = ProfileOverview(bin_m, **options)
    overview.push_defects(defects)
    block = max(1, int((overview.history_m - 2 * overview.zoom_half_m) / bin_m) - 1)
    for rail, values in sorted(profiles.items()):
        for start in range(0, len(chainage_m), block):
            overview.push_bins(rail, chainage_m[start:start + block],
                               values[start:start + block])
    overview.finish()
    return overview
