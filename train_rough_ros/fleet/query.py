"""``train-rough query STORE "SQL"``: DuckDB, embedded, over the condition store (issue #14).

Each table of the store (:mod:`~train_rough_ros.fleet.store`) is a view of the same name over
``read_parquet('STORE/<table>/*/*/*.parquet', hive_partitioning = true,
union_by_name = true)``: ``line`` and ``run_id`` come from the folder names (as text), and
runs whose files have different columns (sections with other bands, an older run without
``std_m``) read as one table, the missing columns null. No server, no import step: the views
read the files at each query.
"""
import csv
import io
import json
from pathlib import Path
from typing import List, Sequence, Tuple

from .store import PART_FILE, TABLES
from ..errors import UserError


def _sql_text(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def connect(store):
    """Open an in-memory DuckDB connection with a view per table the store has files of."""
    import duckdb
    store = Path(store)
    if not store.is_dir():
        raise UserError(f'{store}: no such store folder (train-rough batch writes one)')
    connection = duckdb.connect()
    for table in TABLES:
        if not any(store.glob(f'{table}/line=*/run_id=*/{PART_FILE}')):
            continue
        pattern = _sql_text(str(store.resolve() / table / '*' / '*' / '*.parquet'))
        connection.execute(
            f'CREATE VIEW {table} AS SELECT * FROM read_parquet({pattern}, '
            "hive_partitioning = true, union_by_name = true, "
            "hive_types = {'line': VARCHAR, 'run_id': VARCHAR})")
    return connection


def run_query(store, sql: str) -> Tuple[List[str], List[tuple]]:
    """Run ``sql`` on the store; returns the column names and the rows.

    A bad query (syntax, a table or column that is not there) is a one-line UserError.
    """
    import duckdb
    connection = connect(store)
    try:
        result = connection.execute(sql)
        columns = [d[0] for d in result.description or ()]
        rows = result.fetchall() if columns else []
    except duckdb.Error as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f'query: {first}') from None
    finally:
        connection.close()
    return columns, rows


def _cell(value) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def format_table(columns: Sequence[str], rows: Sequence[tuple]) -> str:
    """Format the rows as an aligned text table (numbers to 6 digits), then the count."""
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ['  '.join(c.ljust(w) for c, w in zip(columns, widths)),
             '  '.join('-' * w for w in widths)]
    lines += ['  '.join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    lines.append(f'({len(rows)} row{"" if len(rows) == 1 else "s"})')
    return '\n'.join(lines)


def format_csv(columns: Sequence[str], rows: Sequence[tuple]) -> str:
    """Format the rows as CSV with a header (full precision)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator='\n')
    writer.writerow(columns)
    writer.writerows([['' if v is None else v for v in row] for row in rows])
    return out.getvalue().rstrip('\n')


def format_json(columns: Sequence[str], rows: Sequence[tuple]) -> str:
    """Format the rows as a JSON list of objects (dates and other values as text)."""
    return json.dumps([dict(zip(columns, row)) for row in rows], indent=1, default=str)
