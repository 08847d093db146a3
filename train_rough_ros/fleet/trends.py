"""Multi-pass analysis: each section's band levels over time, trends, steps, grinding need.

Issue #14, item 4. The levels are the store's ``sections`` table (``section_start_m``,
``rail``, ``L_<band>_db``, ``valid_fraction``) of every ok run of a line, each section put
where its run's alignment says it is: its aligned start
(:func:`~train_rough_ros.fleet.align.aligned_chainage`) rounded to the reference's grid of
sections, ``floor(aligned / section_m + 0.5) * section_m`` (the reference's sections start at
multiples of ``section_m`` as every run's do). Sections less than :data:`MIN_VALID_FRACTION`
valid are left out, as the worst-sections query of ``docs/fleet.md`` leaves them.

Per section, rail and band (:func:`section_trends`):

* **trend**: the least-squares line of level against the run date in years; its slope in
  dB/year with a 95 % confidence interval from the t distribution with ``n - 2`` degrees of
  freedom (``slope +- t_0.975(n-2) * se``, ``se = sqrt(RSS / (n - 2) / sum((t - mean t)^2))``).
  When a step is found the trend is that of the passes since the step (the rail's current
  rate), the step reported beside it.
* **step** (:func:`find_step`): a grinding, a renewal, damage. Every split of the series into
  two stretches of at least :data:`MIN_STEP_POINTS` passes is fitted with a line on each
  side; the best split is a step when its Bayesian information criterion (``n ln(RSS/n) +
  k ln n``, ``k = 5``: two lines and the split, against ``k = 2`` for one line) is
  :data:`STEP_BIC` lower than the single line's and the two lines differ by at least
  :data:`MIN_STEP_DB` at the split. The step is dated by the first pass after it (the last
  one before it is given too): it happened between them. A drop is a grinding or renewal.
* **over the limit**: the latest pass's level against ISO 3095
  (:func:`~train_rough_ros.analysis.spectra.iso3095_level_db` at the band's centre) or one
  level for every band (``limit_db``).

:func:`grinding_need` sums the sections over the limit, per band and rail, as the trolley
software's grinding table does: km above the limit and its share of the km measured.
"""
from dataclasses import dataclass, field
from datetime import datetime
import json
import re
from typing import Dict, List, Optional, Sequence

import numpy as np

from .align import aligned_chainage
from .store import PART_FILE, Store
from ..errors import UserError

MIN_VALID_FRACTION = 0.9
MIN_STEP_POINTS = 3
STEP_BIC = 10.0
MIN_STEP_DB = 3.0
LEVEL_FLOOR_DB = 0.05              # the noise floor of a fit's RSS (levels printed to 0.01 dB)
SECONDS_PER_YEAR = 365.25 * 86400.0
_BAND = re.compile(r'^L_([0-9.]+)(cm|m)_db$')


def band_wavelength_m(column: str) -> Optional[float]:
    """``L_31.5cm_db`` -> 0.315, ``L_1.25m_db`` -> 1.25; None for a column not a band level."""
    match = _BAND.match(column)
    if not match:
        return None
    return float(match.group(1)) * (0.01 if match.group(2) == 'cm' else 1.0)


def years_of(dates: Sequence[datetime]) -> np.ndarray:
    """Return the dates as years since the Unix epoch (365.25-day years)."""
    return np.array([d.timestamp() / SECONDS_PER_YEAR for d in dates], float)


@dataclass
class LevelTable:
    """Every kept section level of a line: one entry per run, section, rail and band."""

    line: str
    section_m: float
    bands: List[str]                       # the L_<band>_db columns, longest band first
    runs: List[Dict]                       # ok runs of the line, oldest first
    run_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    section_start_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rail: np.ndarray = field(default_factory=lambda: np.zeros(0, object))
    band_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    level_db: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def sections(self) -> List[tuple]:
        """Return the (rail, section_start_m) pairs present, sorted."""
        return sorted(set(zip(self.rail.tolist(), self.section_start_m.tolist())))

    def matrix(self, rail: str, band: str):
        """Levels of one rail and band as (section starts (k,), levels (runs, k) NaN-filled)."""
        b = self.bands.index(band)
        keep = (self.rail == rail) & (self.band_index == b)
        starts = np.unique(self.section_start_m[keep])
        out = np.full((len(self.runs), len(starts)), np.nan)
        out[self.run_index[keep], np.searchsorted(starts, self.section_start_m[keep])] = \
            self.level_db[keep]
        return starts, out


def ok_runs(store: Store, line: str) -> List[Dict]:
    """Return the line's runs stored ok, oldest first (no date last, then by run id)."""
    runs = [r for r in store.runs() if r['line'] == line and r['status'] == 'ok']
    return sorted(runs, key=lambda r: (r['date'] is None, r['date'] or 0, r['run_id']))


def lines_of(store_path, line: Optional[str] = None) -> List[str]:
    """Return ``[line]`` if the store has ok runs of it, else every line with ok runs."""
    store = Store(store_path)
    if not store.path.is_dir():
        raise UserError(f'{store.path}: no such store folder (train-rough batch writes one)')
    lines = sorted({r['line'] for r in store.runs() if r['status'] == 'ok'})
    if line is not None:
        if line not in lines:
            raise UserError(f'{store.path}: no run of line {line!r} stored with status ok '
                            f'(lines: {", ".join(lines) or "none"})')
        return [line]
    if not lines:
        raise UserError(f'{store.path}: no run stored with status ok')
    return lines


def _section_m(run: Dict, starts: np.ndarray) -> float:
    """Return the run's section length: its parameters', else its sections' spacing, or 100."""
    try:
        value = (json.loads(run.get('params_json') or '{}').get('estimator') or {}
                 ).get('section_m')
    except ValueError:
        value = None
    if value:
        return float(value)
    steps = np.diff(np.unique(starts))
    return float(np.median(steps)) if len(steps) else 100.0


def load_levels(store_path, line: str) -> LevelTable:
    """Read the line's section levels into a :class:`LevelTable` (see the module's text)."""
    import pyarrow.parquet as pq
    store = Store(store_path)
    runs = ok_runs(store, line)
    if not runs:
        raise UserError(f'{store.path}: no run of line {line!r} stored with status ok')
    tables, bands, section_m = [], {}, None
    for index, run in enumerate(runs):
        path = store.partition('sections', line, run['run_id']) / PART_FILE
        if not path.is_file():
            continue
        table = pq.read_table(path).to_pydict()
        starts = np.asarray(table.get('section_start_m', []), float)
        section_m = section_m or _section_m(run, starts)
        for name in table:
            if band_wavelength_m(name) is not None:
                bands.setdefault(name, band_wavelength_m(name))
        tables.append((index, run, table, starts))
    names = sorted(bands, key=lambda n: -bands[n])
    out = LevelTable(line, section_m or 100.0, names, runs)
    parts = {k: [] for k in ('run_index', 'section_start_m', 'rail', 'band_index', 'level_db')}
    for index, run, table, starts in tables:
        rows = len(starts)
        fraction = np.asarray(table.get('valid_fraction', [1.0] * rows), float)
        keep = np.nan_to_num(fraction, nan=1.0) >= MIN_VALID_FRACTION
        grid = np.floor(aligned_chainage(starts, run) / out.section_m + 0.5) * out.section_m
        rails = np.asarray(table['rail'], object)
        for b, name in enumerate(names):
            if name not in table:
                continue
            level = np.array([np.nan if v is None else v for v in table[name]], float)
            ok = keep & np.isfinite(level)
            parts['run_index'].append(np.full(ok.sum(), index))
            parts['section_start_m'].append(grid[ok])
            parts['rail'].append(rails[ok])
            parts['band_index'].append(np.full(ok.sum(), b))
            parts['level_db'].append(level[ok])
    for key, values in parts.items():
        if values:
            setattr(out, key, np.concatenate(values))
    return _one_per_cell(out)


def _one_per_cell(table: LevelTable) -> LevelTable:
    """Keep one level per run, rail, section and band (two of a run on one cell: the first).

    A run's drift may put two of its sections on one cell of the grid (0.5 % over 10 km is
    50 m); the first, in the run's order, is kept.
    """
    if not len(table.level_db):
        return table
    keys = np.array([f'{r}|{s:.3f}|{i}|{b}' for r, s, i, b in zip(
        table.rail, table.section_start_m, table.run_index, table.band_index)])
    _, first = np.unique(keys, return_index=True)
    first.sort()
    for name in ('run_index', 'section_start_m', 'rail', 'band_index', 'level_db'):
        setattr(table, name, getattr(table, name)[first])
    return table


@dataclass
class Fit:
    """A least-squares line ``y = intercept + slope * t`` (t in years) and its 95 % CI."""

    slope: float
    intercept: float
    ci95: float                            # half width of the slope's 95 % interval (NaN: n<3)
    n: int
    rss: float


def fit_line(t: np.ndarray, y: np.ndarray) -> Fit:
    """Fit a line by least squares; the slope's 95 % interval from Student's t (n - 2 dof)."""
    from scipy.stats import t as student
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = len(t)
    if n == 0:
        return Fit(np.nan, np.nan, np.nan, 0, np.nan)
    if n == 1 or np.ptp(t) == 0:
        return Fit(np.nan, float(np.mean(y)), np.nan, n, float(np.sum((y - y.mean()) ** 2)))
    centre = t.mean()
    sxx = float(np.sum((t - centre) ** 2))
    slope = float(np.sum((t - centre) * (y - y.mean())) / sxx)
    intercept = float(y.mean() - slope * centre)
    rss = float(np.sum((y - intercept - slope * t) ** 2))
    ci = np.nan
    if n >= 3:
        ci = float(student.ppf(0.975, n - 2) * np.sqrt(rss / (n - 2) / sxx))
    return Fit(slope, intercept, ci, n, rss)


@dataclass
class Step:
    """A step change between two passes: ``size_db`` after minus before, at the split."""

    index: int                             # the first pass after the step, in the series
    size_db: float
    bic_gain: float                        # the single line's BIC minus the two lines'


def _bic(rss: float, n: int, k: int) -> float:
    floor = n * LEVEL_FLOOR_DB ** 2         # noise-free data: no log of zero
    return n * np.log(max(rss, floor) / n) + k * np.log(n)


def find_step(t: np.ndarray, y: np.ndarray, min_points: int = MIN_STEP_POINTS,
              min_step_db: float = MIN_STEP_DB, bic: float = STEP_BIC) -> Optional[Step]:
    """Return the best two-line split of ``y(t)`` if it beats one line (the module's text).

    ``t`` sorted. Returns None when no split qualifies.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = len(t)
    if n < 2 * min_points:
        return None
    single = _bic(fit_line(t, y).rss, n, 2)
    best = None
    for k in range(min_points, n - min_points + 1):
        if t[k] == t[k - 1]:
            continue                        # two passes at one instant: no step between
        before, after = fit_line(t[:k], y[:k]), fit_line(t[k:], y[k:])
        if not (np.isfinite(before.slope) and np.isfinite(after.slope)):
            continue
        gain = single - _bic(before.rss + after.rss, n, 5)
        if best is None or gain > best[0]:
            split = 0.5 * (t[k - 1] + t[k])
            size = (after.intercept + after.slope * split) - \
                (before.intercept + before.slope * split)
            best = (gain, k, size)
    if best is None or best[0] < bic or abs(best[2]) < min_step_db:
        return None
    return Step(best[1], float(best[2]), float(best[0]))


@dataclass
class SectionTrend:
    """One section, rail and band over the passes: levels, trend, step, limit."""

    line: str
    rail: str
    section_start_m: float
    band: str
    band_m: float
    dates: List[datetime]
    levels_db: np.ndarray
    run_ids: List[str]
    fit: Fit                                # since the step, if there is one
    step: Optional[Step]
    limit_db: float
    section_m: float

    @property
    def passes(self) -> int:
        """Return the number of passes with a level."""
        return len(self.levels_db)

    @property
    def latest_db(self) -> float:
        """Return the latest pass's level."""
        return float(self.levels_db[-1])

    @property
    def over_limit(self) -> bool:
        """Return whether the latest level is above the limit."""
        return bool(np.isfinite(self.limit_db) and self.latest_db > self.limit_db)

    @property
    def step_date(self) -> Optional[datetime]:
        """Return the date of the first pass after the step (None: no step)."""
        return self.dates[self.step.index] if self.step else None

    @property
    def step_after_date(self) -> Optional[datetime]:
        """Return the date of the last pass before the step (None: no step)."""
        return self.dates[self.step.index - 1] if self.step else None


def limit_levels_db(bands: Sequence[str], limit_db: Optional[float] = None) -> np.ndarray:
    """Return each band's limit: ISO 3095 at its centre, or ``limit_db`` for all bands."""
    from ..analysis.spectra import iso3095_level_db
    if limit_db is not None:
        return np.full(len(bands), float(limit_db))
    return iso3095_level_db([band_wavelength_m(b) for b in bands])


def section_trends(table: LevelTable, limit_db: Optional[float] = None,
                   min_passes: int = 1) -> List[SectionTrend]:
    """Fit every (rail, section, band) of ``table`` with at least ``min_passes`` passes.

    A section seen once has no trend (NaN) but a latest level: it counts in the grinding
    need.
    """
    limits = limit_levels_db(table.bands, limit_db)
    dates = [r['date'] for r in table.runs]
    if any(d is None for d in dates):
        raise UserError(f'line {table.line}: a run has no date (trends need every run dated)')
    years = years_of(dates)
    order = np.lexsort((table.run_index, table.band_index, table.section_start_m,
                        table.rail.astype(str)))
    keys = np.stack([table.rail.astype(str), table.section_start_m.astype(str),
                     table.band_index.astype(str)], axis=1)[order]
    out = []
    bounds = np.flatnonzero(np.any(keys[1:] != keys[:-1], axis=1)) + 1
    for group in np.split(order, bounds):
        if len(group) < min_passes:
            continue
        runs = table.run_index[group]
        t, y = years[runs], table.level_db[group]
        step = find_step(t, y)
        fit = fit_line(t[step.index:], y[step.index:]) if step else fit_line(t, y)
        b = int(table.band_index[group[0]])
        out.append(SectionTrend(
            table.line, str(table.rail[group[0]]), float(table.section_start_m[group[0]]),
            table.bands[b], band_wavelength_m(table.bands[b]), [dates[i] for i in runs], y,
            [table.runs[i]['run_id'] for i in runs], fit, step, float(limits[b]),
            table.section_m))
    return out


@dataclass
class GrindingNeed:
    """One band and rail: sections measured and above the limit, in km and %."""

    band: str
    rail: str
    limit_db: float
    km_measured: float
    km_over: float

    @property
    def percent_over(self) -> float:
        """Return the share of the km measured above the limit (%)."""
        return 100.0 * self.km_over / self.km_measured if self.km_measured else float('nan')


ANY_BAND = 'any band'


def grinding_need(trends: Sequence[SectionTrend]) -> List[GrindingNeed]:
    """Per band and rail (then per rail over any band): km and % above the limit.

    A section counts with its latest pass's level; bands with no limit (beyond ISO 3095's
    curve) are left out.
    """
    rows: Dict[tuple, List[float]] = {}
    anywhere: Dict[str, Dict[float, bool]] = {}
    for trend in trends:
        if not np.isfinite(trend.limit_db):
            continue
        key = (trend.band_m, trend.band, trend.rail, trend.limit_db)
        entry = rows.setdefault(key, [0.0, 0.0])
        entry[0] += trend.section_m / 1e3
        entry[1] += trend.section_m / 1e3 * trend.over_limit
        cells = anywhere.setdefault(trend.rail, {})
        cells[trend.section_start_m] = cells.get(trend.section_start_m, False) or \
            trend.over_limit
    section_m = trends[0].section_m if trends else 0.0
    out = [GrindingNeed(band, rail, limit, km, over) for (_, band, rail, limit), (km, over)
           in sorted(rows.items(), key=lambda kv: (-kv[0][0], kv[0][2]))]
    out += [GrindingNeed(ANY_BAND, rail, float('nan'), len(cells) * section_m / 1e3,
                         sum(cells.values()) * section_m / 1e3)
            for rail, cells in sorted(anywhere.items())]
    return out


TREND_COLUMNS = ('line', 'section_start_m', 'rail', 'band', 'passes', 'first_date',
                 'last_date', 'latest_db', 'limit_db', 'over_limit', 'trend_db_per_year',
                 'trend_ci95_db_per_year', 'trend_passes', 'step_date', 'step_last_before',
                 'step_db')


def trend_row(trend: SectionTrend) -> Dict:
    """Return one ``section_trends.csv`` row (:data:`TREND_COLUMNS`)."""
    def day(value):
        return value.isoformat() if value else ''
    return {'line': trend.line, 'section_start_m': trend.section_start_m, 'rail': trend.rail,
            'band': trend.band, 'passes': trend.passes, 'first_date': day(trend.dates[0]),
            'last_date': day(trend.dates[-1]), 'latest_db': round(trend.latest_db, 2),
            'limit_db': round(trend.limit_db, 2) if np.isfinite(trend.limit_db) else '',
            'over_limit': int(trend.over_limit),
            'trend_db_per_year': _round(trend.fit.slope, 3),
            'trend_ci95_db_per_year': _round(trend.fit.ci95, 3),
            'trend_passes': trend.fit.n, 'step_date': day(trend.step_date),
            'step_last_before': day(trend.step_after_date),
            'step_db': _round(trend.step.size_db, 2) if trend.step else ''}


def _round(value: float, digits: int):
    return round(float(value), digits) if np.isfinite(value) else ''
