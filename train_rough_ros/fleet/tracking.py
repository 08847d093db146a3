"""Defect tracking across passes: one defect seen by many runs (issue #14, item 4).

Every ok run's detections (the store's ``defects`` table) are put at their aligned chainage
(:func:`~train_rough_ros.fleet.align.aligned_chainage`); on each rail, taken in chainage
order, a detection within ``tolerance_m`` (default :data:`TOLERANCE_M`) of a tracked
defect's mean chainage is that defect again, else a new one. A run with two detections on
one defect keeps its highest-scored one.

A pass *covers* a spot when the spot lies in one of the run's stretches of valid bins on that
rail (in aligned chainage, gaps over :data:`COVER_GAP_M` split them): only such a pass could
have seen it. Per tracked defect: the passes it was seen in, the passes that covered it (all
of them, and those from its first sighting on), its first and last sighting, its depth over
time and the depth's least-squares trend, whether it is new since the last pass, and a
status from repeat observation:

* ``confirmed``: seen in at least 2 passes;
* ``new``: seen once, in the latest pass over it, which earlier passes covered without
  seeing it;
* ``likely_false``: seen once, and at least :data:`FALSE_AFTER_MISSES` later passes over it
  did not see it (seen once in ten passes: an alarm of that pass, not a defect);
* ``unconfirmed``: seen once otherwise (too few passes since to tell).

``repeat_rate`` is the share of the passes since its first sighting that saw it.
"""
from dataclasses import dataclass, field
from datetime import datetime
from typing import Dict, List, Optional

import numpy as np

from .align import aligned_chainage
from .store import PART_FILE, Store
from .trends import fit_line, ok_runs, years_of

TOLERANCE_M = 0.5
COVER_GAP_M = 0.05                 # valid bins further apart than this: not one stretch
FALSE_AFTER_MISSES = 3


@dataclass
class Sighting:
    """One run's detection of a tracked defect."""

    run_index: int
    chainage_m: float                      # aligned
    kind: str
    depth_m: float
    score: float


@dataclass
class TrackedDefect:
    """A defect followed across the passes (see the module's text)."""

    rail: str
    sightings: List[Sighting] = field(default_factory=list)
    covered: List[int] = field(default_factory=list)     # run indices, oldest first
    runs: List[Dict] = field(default_factory=list)       # the line's ok runs, oldest first

    @property
    def chainage_m(self) -> float:
        """Return the mean aligned chainage of its sightings."""
        return float(np.mean([s.chainage_m for s in self.sightings]))

    @property
    def spread_m(self) -> float:
        """Return the standard deviation of its sightings' chainages (0 if seen once)."""
        return float(np.std([s.chainage_m for s in self.sightings]))

    @property
    def kind(self) -> str:
        """Return the kind most sightings gave (ties: the latest's)."""
        kinds = [s.kind for s in self.sightings]
        return max(reversed(kinds), key=kinds.count)

    @property
    def passes_seen(self) -> int:
        """Return the number of passes that saw it."""
        return len(self.sightings)

    @property
    def passes_total(self) -> int:
        """Return the number of passes that covered it."""
        return len(self.covered)

    @property
    def passes_since_first(self) -> int:
        """Return the passes that covered it from its first sighting on (that one included)."""
        first = self.sightings[0].run_index
        return sum(i >= first for i in self.covered)

    @property
    def repeat_rate(self) -> float:
        """Return the share of the passes since its first sighting that saw it."""
        return self.passes_seen / max(self.passes_since_first, 1)

    @property
    def first_seen(self) -> Optional[datetime]:
        """Return the date of its first sighting."""
        return self.runs[self.sightings[0].run_index]['date']

    @property
    def last_seen(self) -> Optional[datetime]:
        """Return the date of its latest sighting."""
        return self.runs[self.sightings[-1].run_index]['date']

    @property
    def last_depth_m(self) -> float:
        """Return the depth its latest sighting gave."""
        return self.sightings[-1].depth_m

    @property
    def new(self) -> bool:
        """Return whether the latest pass over it is the only one that saw it, after others."""
        return (self.passes_seen == 1 and self.covered[-1] == self.sightings[0].run_index
                and self.passes_total > 1)

    @property
    def misses_after(self) -> int:
        """Return the passes after its latest sighting that covered it and did not see it."""
        last = self.sightings[-1].run_index
        return sum(i > last for i in self.covered)

    @property
    def status(self) -> str:
        """Return ``confirmed``, ``new``, ``likely_false`` or ``unconfirmed``."""
        if self.passes_seen >= 2:
            return 'confirmed'
        if self.new:
            return 'new'
        return 'likely_false' if self.misses_after >= FALSE_AFTER_MISSES else 'unconfirmed'

    def depth_trend_m_per_year(self) -> float:
        """Return the least-squares slope of its depth over time (NaN: fewer than 2)."""
        dates = [self.runs[s.run_index]['date'] for s in self.sightings]
        if len(dates) < 2 or any(d is None for d in dates):
            return float('nan')
        return fit_line(years_of(dates), [s.depth_m for s in self.sightings]).slope


def valid_stretches(bins: Dict, run: Dict) -> Dict[str, np.ndarray]:
    """Per rail, the (from_m, to_m) stretches of the run's valid bins, in aligned chainage."""
    x = np.asarray(bins['chainage_m'], float)
    rail = np.asarray(bins['rail'], object)
    # A null flag (no estimate) is not valid.
    valid = (np.asarray(bins['valid'], object) == True) & np.isfinite(x)  # noqa: E712
    out = {}
    for name in sorted(set(rail.tolist())):
        keep = np.sort(aligned_chainage(x[valid & (rail == name)], run))
        if not len(keep):
            out[name] = np.zeros((0, 2))
            continue
        breaks = np.flatnonzero(np.diff(keep) > COVER_GAP_M)
        starts = np.concatenate([[keep[0]], keep[breaks + 1]])
        ends = np.concatenate([keep[breaks], [keep[-1]]])
        out[name] = np.stack([starts, ends], axis=1)
    return out


def _covers(stretches: np.ndarray, x: float) -> bool:
    k = np.searchsorted(stretches[:, 0], x, side='right') - 1
    return bool(k >= 0 and x <= stretches[k, 1])


def track_defects(store_path, line: str, tolerance_m: float = TOLERANCE_M
                  ) -> List[TrackedDefect]:
    """Track the line's defects across its ok runs; sorted by rail and chainage."""
    import pyarrow.parquet as pq
    store = Store(store_path)
    runs = ok_runs(store, line)
    found = []                                      # (rail, Sighting)
    coverage = []
    for index, run in enumerate(runs):
        bins = store.partition('bins', line, run['run_id']) / PART_FILE
        if bins.is_file():
            table = pq.read_table(bins, columns=['chainage_m', 'rail', 'valid'])
            coverage.append(valid_stretches({k: table[k].to_numpy(zero_copy_only=False)
                                             for k in table.column_names}, run))
        else:
            coverage.append({})
        path = store.partition('defects', line, run['run_id']) / PART_FILE
        if not path.is_file():
            continue
        table = pq.read_table(path).to_pydict()
        x = aligned_chainage(table.get('chainage_m', []), run)
        for k, rail in enumerate(table.get('rail', [])):
            found.append((rail, Sighting(index, float(x[k]), table['kind'][k],
                                         _number(table, 'depth_m', k),
                                         _number(table, 'score', k))))
    tracks: List[TrackedDefect] = []
    for rail in sorted({r for r, _ in found}):
        current: Optional[TrackedDefect] = None
        for _, sighting in sorted(((r, s) for r, s in found if r == rail),
                                  key=lambda item: item[1].chainage_m):
            if current is None or abs(sighting.chainage_m - current.chainage_m) > tolerance_m:
                current = TrackedDefect(rail, runs=runs)
                tracks.append(current)
            same = [s for s in current.sightings if s.run_index == sighting.run_index]
            if same:
                if sighting.score <= same[0].score:
                    continue
                current.sightings.remove(same[0])
            current.sightings.append(sighting)
    for track in tracks:
        track.sightings.sort(key=lambda s: s.run_index)
        seen = {s.run_index for s in track.sightings}
        x = track.chainage_m
        track.covered = [i for i, c in enumerate(coverage)
                         if i in seen or (track.rail in c and _covers(c[track.rail], x))]
    return sorted(tracks, key=lambda t: (t.rail, t.chainage_m))


def _number(table: Dict, column: str, k: int) -> float:
    values = table.get(column)
    return float('nan') if values is None or values[k] is None else float(values[k])


TRACK_COLUMNS = ('chainage_m', 'rail', 'kind', 'passes_seen', 'passes_total', 'first_seen',
                 'last_seen', 'last_depth_m', 'status', 'repeat_rate', 'passes_since_first',
                 'new', 'depth_trend_m_per_year', 'spread_m', 'line')


def track_row(track: TrackedDefect, line: str) -> Dict:
    """Return one ``track_defects.csv`` row (:data:`TRACK_COLUMNS`)."""
    trend = track.depth_trend_m_per_year()
    return {'chainage_m': round(track.chainage_m, 3), 'rail': track.rail, 'kind': track.kind,
            'passes_seen': track.passes_seen, 'passes_total': track.passes_total,
            'first_seen': _day(track.first_seen), 'last_seen': _day(track.last_seen),
            'last_depth_m': f'{track.last_depth_m:.4e}', 'status': track.status,
            'repeat_rate': round(track.repeat_rate, 3),
            'passes_since_first': track.passes_since_first, 'new': int(track.new),
            'depth_trend_m_per_year': '' if not np.isfinite(trend) else f'{trend:.4e}',
            'spread_m': round(track.spread_m, 3), 'line': line}


def _day(value) -> str:
    return value.isoformat() if value else ''
