"""The condition store: every processed run's tables in one Parquet dataset (issue #14, item 2).

Layout (hive partitioning, one zstd Parquet file per table and run)::

    STORE/<table>/line=<line>/run_id=<run_id>/part-0.parquet

Tables: ``bins`` (roughness.csv in long format: chainage_m, rail, roughness_m, valid, std_m),
``sections``, ``defects``, ``quality`` (their CSVs, all columns), ``runs`` (one row per run,
:data:`RUNS_SCHEMA`) and any CSV of :data:`RUN_CSVS` a run has (``wheels``,
``wheel_flats``). The partition columns ``line`` and ``run_id`` are in the folder names only,
as hive partitioning has them; DuckDB, pyarrow.dataset, pandas, Dask and Spark all read them
back as columns.

A run is written to ``STORE/.staging/<run_id>/`` and each of its partitions renamed into place,
its ``runs`` row last: a run is in the store when its ``runs`` row is. A crash between two
renames leaves partitions without a ``runs`` row; :meth:`Store.clean_orphans` (run at every
batch start) removes them, so a crash never leaves a half run behind a ``runs`` row.

Numbers are float64 in every table (an integer column or one empty in a run would otherwise
change type between runs); :data:`TEXT_COLUMNS` are strings, ``valid`` is boolean.

Every table holds **line chainage and line rails**: a run recorded in the ``decreasing``
direction (its chainage counts up from ``start_chainage_m`` as the train runs down the line,
its left rail is the line's right) is reflected about its start and its rails swapped when it
is stored (:func:`to_line_frame`), so runs of both directions compare bin for bin.
"""
from dataclasses import dataclass, field
import hashlib
import json
from pathlib import Path
import re
import shutil
from typing import Dict, List, Optional, Set

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..errors import UserError
from ..io.mcap_stream import find_mcap_files

# Table name -> the run's CSV file; the ones a run lacks are left out of the store for it.
RUN_CSVS = {'sections': 'sections.csv', 'defects': 'defects.csv', 'quality': 'quality.csv',
            'wheels': 'wheels.csv', 'wheel_flats': 'wheel_flats.csv'}
DATA_TABLES = ('bins',) + tuple(RUN_CSVS)
TABLES = DATA_TABLES + ('runs',)
TEXT_COLUMNS = ('rail', 'kind', 'reason', 'track_flag', 'name')
PART_FILE = 'part-0.parquet'
STAGING = '.staging'
HASH_EDGE_BYTES = 1 << 20           # the content hash reads the first and last MB of a file
_NAME = re.compile(r'^[A-Za-z0-9_.-]+$')

RUNS_SCHEMA = pa.schema([
    ('bag', pa.string()), ('content_hash', pa.string()), ('vehicle', pa.string()),
    ('vehicle_file', pa.string()), ('date', pa.timestamp('us', tz='UTC')),
    ('direction', pa.string()), ('start_chainage_m', pa.float64()),
    ('mean_speed_mps', pa.float64()), ('max_speed_mps', pa.float64()),
    ('duration_s', pa.float64()), ('odometry_scale_error', pa.float64()),
    ('odometry_scale_status', pa.string()), ('params_json', pa.string()),
    ('project_version', pa.string()), ('status', pa.string()), ('error', pa.string()),
    ('processed_at', pa.timestamp('us', tz='UTC')), ('processing_s', pa.float64()),
    # Filled by fleet.align (null until the line is aligned).
    ('aligned_to', pa.string()), ('align_offset_m', pa.float64()),
    ('align_drift', pa.float64()), ('align_residual_m', pa.float64()),
    ('align_windows', pa.int64()),
])


@dataclass
class RunRecord:
    """One ``runs`` row (:data:`RUNS_SCHEMA`) and the partition it goes in."""

    run_id: str
    line: str
    values: Dict = field(default_factory=dict)

    def table(self) -> pa.Table:
        """Return the row as a one-row table of :data:`RUNS_SCHEMA` (absent values null)."""
        return pa.Table.from_pylist([{k: self.values.get(k) for k in RUNS_SCHEMA.names}],
                                    schema=RUNS_SCHEMA)


def content_hash(bag) -> str:
    """SHA-1 of a recording's ``.mcap`` files: each one's name, size, first and last MB.

    Not the whole content: hashing a GB file would take seconds per bag at every batch start,
    and a recording that differs anywhere but its middle differs in its size or its ends
    (a file cut short, re-recorded or re-written changes both).
    """
    digest = hashlib.sha1()
    for path in find_mcap_files(bag):
        size = path.stat().st_size
        digest.update(f'{path.name}\0{size}\0'.encode())
        with open(path, 'rb') as stream:
            digest.update(stream.read(HASH_EDGE_BYTES))
            if size > 2 * HASH_EDGE_BYTES:
                stream.seek(size - HASH_EDGE_BYTES)
                digest.update(stream.read(HASH_EDGE_BYTES))
            elif size > HASH_EDGE_BYTES:
                digest.update(stream.read())
    return digest.hexdigest()


def safe_name(text: str, what: str) -> str:
    """``text`` if it can be a partition folder's value (letters, digits, ``_.-``)."""
    if not _NAME.match(text or ''):
        raise UserError(f'{what} {text!r}: use letters, digits, "_", "." and "-" only '
                        '(it names a folder of the store)')
    return text


def run_id_for(bag, hash_text: Optional[str]) -> str:
    """Return the run's id: the bag's name (made folder-safe) and the first 12 hex of its hash."""
    name = re.sub(r'[^A-Za-z0-9_.-]+', '_', Path(bag).name.removesuffix('.mcap')) or 'bag'
    return f'{name}-{(hash_text or "unhashed")[:12]}'


def _normalized(table: pa.Table) -> pa.Table:
    """Numbers as float64 (whatever the run's CSV let pyarrow infer), text as strings."""
    columns = []
    for name, column in zip(table.column_names, table.columns):
        if name in TEXT_COLUMNS:
            column = column.cast(pa.string())
        elif pa.types.is_null(column.type) or pa.types.is_integer(column.type):
            column = column.cast(pa.float64())
        columns.append(column)
    return pa.table(columns, names=table.column_names)


def read_run_csv(path: Path) -> pa.Table:
    """Read a run's CSV as a table (:func:`_normalized`); one-line error for a file not CSV."""
    types = {name: pa.string() for name in TEXT_COLUMNS}
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(column_types=types))
    except (pa.ArrowInvalid, OSError) as exc:
        raise UserError(f'{path}: not a readable CSV ({str(exc).splitlines()[0]})') from None
    return _normalized(table)


def bins_table(path: Path) -> pa.Table:
    """``roughness.csv`` (one column per rail and quantity) in long format: a row per rail.

    Columns chainage_m, rail, roughness_m, valid, std_m; a rail's ``<rail>_valid`` or
    ``<rail>_std_m`` missing from the file (an older run) gives nulls.
    """
    wide = read_run_csv(path)
    names = set(wide.column_names)
    rails = [n[:-2] for n in wide.column_names if n.endswith('_m') and n != 'chainage_m'
             and not n.endswith('_std_m')]
    if 'chainage_m' not in names or not rails:
        raise UserError(f'{path}: no chainage_m and <rail>_m columns')
    parts = []
    rows = wide.num_rows
    for rail in rails:
        valid = wide[f'{rail}_valid'] if f'{rail}_valid' in names else pa.nulls(rows)
        std = wide[f'{rail}_std_m'] if f'{rail}_std_m' in names else pa.nulls(rows)
        parts.append(pa.table({
            'chainage_m': wide['chainage_m'].cast(pa.float64()),
            'rail': pa.array([rail] * rows, pa.string()),
            'roughness_m': wide[f'{rail}_m'].cast(pa.float64()),
            # A NaN flag (bin of no estimate) is not valid.
            'valid': pa.array(valid.to_numpy(zero_copy_only=False) == 1, pa.bool_()),
            'std_m': std.cast(pa.float64()),
        }))
    return pa.concat_tables(parts)


# Chainage columns of each table, and the (from, to) pairs that swap ends when reflected.
CHAINAGE_COLUMNS = {'bins': ('chainage_m',), 'defects': ('chainage_m',),
                    'wheel_flats': ('chainage_m',)}
INTERVAL_COLUMNS = {'quality': ('from_m', 'to_m')}
RAIL_SWAP = {'left': 'right', 'right': 'left'}


def to_line_frame(tables: Dict[str, pa.Table], start_m: float,
                  section_m: float) -> Dict[str, pa.Table]:
    """Return a ``decreasing`` run's tables in line chainage: ``2 start_m - x``, rails swapped.

    The run's chainage counts up from ``start_m`` while the line's counts down, and the
    train's left is the line's right. A section ``[s, s + section_m)`` becomes
    ``(2 start_m - s - section_m, 2 start_m - s]``, so ``section_start_m`` is its new low end;
    a quality stretch's ``from_m``/``to_m`` swap. Rows are sorted by rail and chainage again
    (the bins ascending, as an increasing run's). ``wheels`` keep their wheel names (the
    vehicle's); their ``rail`` becomes the line rail the wheel ran on.
    """
    out = {}
    for name, table in tables.items():
        columns = {c: table[c] for c in table.column_names}
        for column in CHAINAGE_COLUMNS.get(name, ()):
            if column in columns:
                columns[column] = _reflect(columns[column], start_m, 0.0)
        if name == 'sections' and 'section_start_m' in columns:
            columns['section_start_m'] = _reflect(columns['section_start_m'], start_m,
                                                  section_m)
        low, high = INTERVAL_COLUMNS.get(name, (None, None))
        if low in columns and high in columns:
            columns[low], columns[high] = (_reflect(columns[high], start_m, 0.0),
                                           _reflect(columns[low], start_m, 0.0))
        if 'rail' in columns:
            columns['rail'] = pa.array([RAIL_SWAP.get(v, v) for v in
                                        columns['rail'].to_pylist()], pa.string())
        reflected = pa.table(list(columns.values()), names=list(columns))
        keys = [k for k in ('rail', 'section_start_m', 'chainage_m', 'from_m')
                if k in columns]
        out[name] = reflected.sort_by([(k, 'ascending') for k in keys]) if keys else reflected
    return out


def _reflect(column, start_m: float, length_m: float):
    """``2 start_m - x - length_m`` of a float column (nulls stay null)."""
    import pyarrow.compute as pc
    return pc.subtract(2.0 * start_m - length_m, column.cast(pa.float64()))


def run_tables(out_dir: Path) -> Dict[str, pa.Table]:
    """Read the store's tables of one processed run's output folder (those it has files for)."""
    tables = {'bins': bins_table(out_dir / 'roughness.csv')}
    for table, name in RUN_CSVS.items():
        if (out_dir / name).is_file():
            tables[table] = read_run_csv(out_dir / name)
    return tables


class Store:
    """A condition store folder: write runs atomically, list them, clean up after a crash."""

    def __init__(self, path):
        self.path = Path(path)

    def partition(self, table: str, line: str, run_id: str) -> Path:
        """Return the folder of one run's part of ``table``."""
        return self.path / table / f'line={line}' / f'run_id={run_id}'

    def write_run(self, record: RunRecord, tables: Dict[str, pa.Table]) -> None:
        """Store one run: ``tables`` (none for a failed run) and its ``runs`` row, last.

        Whatever the store held for this run id before (a failed attempt, an older
        processing) is replaced.
        """
        stage = self.path / STAGING / record.run_id
        shutil.rmtree(stage, ignore_errors=True)
        tables = dict(tables, runs=record.table())
        for name, table in tables.items():
            folder = stage / name
            folder.mkdir(parents=True)
            pq.write_table(table, folder / PART_FILE, compression='zstd')
        self.remove_run(record.run_id)
        for name in list(tables):           # dicts keep order: runs is the last
            target = self.partition(name, record.line, record.run_id)
            target.parent.mkdir(parents=True, exist_ok=True)
            (stage / name).rename(target)
        shutil.rmtree(stage, ignore_errors=True)
        try:
            stage.parent.rmdir()            # the last run of the batch: no empty .staging
        except OSError:
            pass                            # others still writing

    def remove_run(self, run_id: str) -> None:
        """Remove a run from every table (its ``runs`` row first: then it is not stored)."""
        for table in ('runs',) + DATA_TABLES:
            for folder in self.path.glob(f'{table}/line=*/run_id={run_id}'):
                shutil.rmtree(folder)

    def runs(self) -> List[Dict]:
        """Every ``runs`` row, with its ``run_id`` and ``line``."""
        rows = []
        for path in sorted(self.path.glob(f'runs/line=*/run_id=*/{PART_FILE}')):
            for row in pq.read_table(path).to_pylist():
                rows.append(dict(row, line=path.parent.parent.name[len('line='):],
                                 run_id=path.parent.name[len('run_id='):]))
        return rows

    def ok_hashes(self) -> Dict[str, str]:
        """Content hash -> run id of the runs stored with status ok."""
        return {r['content_hash']: r['run_id'] for r in self.runs()
                if r['status'] == 'ok' and r['content_hash']}

    def clean_orphans(self) -> List[str]:
        """Remove the partitions of runs with no ``runs`` row and the staging folder.

        Returns the removed run ids. Only safe while no batch writes into the store.
        """
        shutil.rmtree(self.path / STAGING, ignore_errors=True)
        stored: Set[str] = {r['run_id'] for r in self.runs()}
        removed = set()
        for table in DATA_TABLES:
            for folder in self.path.glob(f'{table}/line=*/run_id=*'):
                run_id = folder.name[len('run_id='):]
                if run_id not in stored:
                    shutil.rmtree(folder)
                    removed.add(run_id)
        return sorted(removed)

    def size_bytes(self) -> int:
        """Bytes of the store's Parquet files."""
        return sum(p.stat().st_size for p in self.path.rglob('*.parquet'))


def params_json(summary: Dict) -> str:
    """Return the run's estimator and detector parameters as JSON (``runs.params_json``)."""
    return json.dumps({'estimator': summary.get('params'), 'detector': summary.get('detector')},
                      sort_keys=True, default=str)
