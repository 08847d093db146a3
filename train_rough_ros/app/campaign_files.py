"""Measurement-campaign files read as blocks of numeric columns: CSV, MATLAB, HDF5, Parquet.

``train-rough import`` reads the columns its mapping names, a block of rows at a time, so
that a file of any length passes through bounded memory:

- CSV (``.csv``, ``.txt``, ``.tsv``): a header row naming the columns (after ``skip_rows``
  lines), any one-character delimiter, ``.`` or ``,`` as decimal point; streamed by
  ``pyarrow.csv.open_csv`` in blocks of ~16 MB of text. Empty cells and the usual spellings of
  a missing value (``NaN``, ``NA``, ``null``, ...) are NaN; any other text in a mapped column
  is an error naming its row. Blank lines are not rows.
- MATLAB ``.mat`` v4/v5/v7 (``scipy.io.loadmat``): one variable per column (vectors, either
  orientation), or the fields of one struct (``group``). This format cannot be read in parts:
  the mapped variables are loaded whole (8 bytes per value), so save large files with
  ``-v7.3``.
- MATLAB ``.mat`` v7.3: an HDF5 file (``h5py``), streamed; MATLAB stores arrays transposed
  (a column vector ``(n, 1)`` is the HDF5 dataset ``(1, n)``): vectors of either shape are read.
- HDF5 (``.h5``, ``.hdf5``, ``.hdf``; ``h5py``): the 1-D datasets of a group (``group``,
  default the root), or the fields of one compound dataset (a table) named by ``group``.
- Parquet (``.parquet``, ``.pq``; ``pyarrow.parquet.ParquetFile.iter_batches``).

Rows are counted from 1, the header not counted. pyarrow and h5py are imported only when a
file needs them.
"""
import csv
from dataclasses import dataclass
from pathlib import Path
import re
from typing import Dict, Iterator, List, Optional, Sequence

import numpy as np

from ..errors import UserError

FORMATS = ('csv', 'mat', 'hdf5', 'parquet')
SUFFIXES = {'.csv': 'csv', '.txt': 'csv', '.tsv': 'csv', '.mat': 'mat', '.h5': 'hdf5',
            '.hdf5': 'hdf5', '.hdf': 'hdf5', '.parquet': 'parquet', '.pq': 'parquet'}
BLOCK_ROWS = 100_000
CSV_BLOCK_BYTES = 16 << 20          # ~100k rows of ten numbers: a few MB of columns
_MATLAB_INTERNAL = ('#refs#', '#subsystem#')
_NUMERIC_KINDS = 'iufb'


@dataclass(frozen=True)
class ReadOptions:
    """How to read the files (the mapping's ``csv:`` section and ``group``).

    ``delimiter``, ``skip_rows`` (lines before the header) and ``decimal`` (point) for CSV;
    ``group``: the struct of a ``.mat`` file, or the group or compound dataset of an HDF5 file.
    """

    delimiter: str = ','
    skip_rows: int = 0
    decimal: str = '.'
    group: Optional[str] = None


@dataclass
class Block:
    """Rows ``first_row ..`` (counted from 1) of a file: the columns asked for, by name.

    Values are float64 (NaN where a cell is empty), or int64 for an integer column without
    missing cells; ``fraction`` is how much of the file has been read.
    """

    first_row: int
    columns: Dict[str, np.ndarray]
    fraction: float

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def _as_numbers(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values)
    if values.dtype.kind in 'iu':
        return values.astype(np.int64, copy=False)
    return values.astype(np.float64, copy=False)


class CampaignFile:
    """One open measurement file: its column names (``columns``) and its blocks of rows."""

    format = ''

    def __init__(self, path: Path, options: ReadOptions):
        self.path = path
        self.options = options
        self.columns: List[str] = []
        self.warnings: List[str] = []        # what was read around (a cut last row)

    def actual(self, name: str) -> str:
        """Return the file's spelling of column ``name`` (CSV headers may pad names)."""
        if name in self.columns:
            return name
        padded = [c for c in self.columns if c.strip() == name]
        return padded[0] if len(padded) == 1 else name

    def require(self, names: Dict[str, str]) -> None:
        """Check that every column exists; ``names`` maps column -> the mapping key naming it."""
        for name, key in names.items():
            if self.actual(name) not in self.columns:
                shown = ', '.join(self.columns[:40]) + (', ...' if len(self.columns) > 40 else '')
                raise UserError(f'{self.path}: column {name!r} ({key}) does not exist; the '
                                f'{self._noun()} has: {shown or "no columns"}')
            if self.columns.count(self.actual(name)) > 1:
                raise UserError(f'{self.path}: column {name!r} ({key}) appears more than once')

    def _noun(self) -> str:
        return 'file'

    def blocks(self, names: Sequence[str], block_rows: int = BLOCK_ROWS,
               integer: Sequence[str] = ()) -> Iterator[Block]:
        """Yield the columns ``names`` block by block.

        ``integer``: columns to read as int64 where the reader chooses the type (CSV).
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release the file."""


def _fail_not_numeric(path: Path, name: str, what: str):
    raise UserError(f'{path}: column {name!r}: not numeric ({what})')


def _check_equal_lengths(path: Path, lengths: Dict[str, int]) -> int:
    """Return the common length of the columns; a column of another length is an error."""
    if not lengths:
        return 0
    first = next(iter(lengths))
    for name, n in lengths.items():
        if n != lengths[first]:
            raise UserError(f'{path}: column {name!r} has {n} rows, column {first!r} has '
                            f'{lengths[first]}')
    return lengths[first]


# --------------------------------------------------------------------------- CSV


class CsvFile(CampaignFile):
    """A CSV file with a header row, streamed by ``pyarrow.csv``."""

    format = 'csv'

    def __init__(self, path: Path, options: ReadOptions):
        super().__init__(path, options)
        self.columns = self._header()

    def _header(self) -> List[str]:
        try:
            with open(self.path, encoding='utf-8-sig', newline='') as stream:
                for _ in range(self.options.skip_rows):
                    stream.readline()
                line = stream.readline()
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f'{self.path}: not readable as text: {exc}') from None
        if not line.strip():
            raise UserError(f'{self.path}: no header row (line {self.options.skip_rows + 1} '
                            'is empty); give csv.skip_rows for lines before it')
        return next(csv.reader([line], delimiter=self.options.delimiter))

    def _noun(self) -> str:
        return 'header'

    def blocks(self, names, block_rows=BLOCK_ROWS, integer=()) -> Iterator[Block]:
        """Stream the columns with pyarrow (the text block size bounds the rows per block)."""
        import pyarrow as pa
        import pyarrow.csv as pcsv
        actual = [self.actual(n) for n in names]
        types = {a: pa.int64() if n in integer else pa.float64() for n, a in zip(names, actual)}
        source = pa.OSFile(str(self.path))
        size = max(self.path.stat().st_size, 1)
        row = 1
        last_line = self._last_line()

        def cut_last_row(invalid) -> str:
            # A logger cut by a power failure leaves its last row short: that row is lost,
            # the rows before it are not. A short row anywhere else is an error.
            if invalid.text.rstrip('\r\n') != last_line:
                return 'error'
            self.warnings.append(f'{self.path}: the last row is cut short '
                                 f'({invalid.actual_columns} of {invalid.expected_columns} '
                                 'fields): left out')
            return 'skip'
        try:
            reader = pcsv.open_csv(
                source, pcsv.ReadOptions(skip_rows=self.options.skip_rows,
                                         block_size=CSV_BLOCK_BYTES),
                pcsv.ParseOptions(delimiter=self.options.delimiter,
                                  invalid_row_handler=cut_last_row),
                pcsv.ConvertOptions(column_types=types, include_columns=actual,
                                    decimal_point=self.options.decimal))
            for batch in reader:
                columns = {n: _arrow_numbers(batch.column(a)) for n, a in zip(names, actual)}
                yield Block(row, columns, min(source.tell() / size, 1.0))
                row += batch.num_rows
        except pa.ArrowInvalid as exc:
            raise self._located(str(exc), types) from None
        finally:
            source.close()

    def _last_line(self) -> str:
        """Return the file's last non-empty line (read from its end: the file may be large)."""
        with open(self.path, 'rb') as stream:
            stream.seek(max(0, self.path.stat().st_size - 65536))
            lines = stream.read().decode('utf-8', 'replace').rstrip('\r\n').splitlines()
        return lines[-1] if lines else ''

    def _located(self, message: str, types) -> UserError:
        """Turn pyarrow's message (no row number) into one naming the row and column."""
        cell = re.search(r'In CSV column #(\d+): .*conversion error to (\w+): invalid value '
                         r"'(.*)'", message)
        if cell and int(cell.group(1)) < len(self.columns):
            name = self.columns[int(cell.group(1))]
            row, value = self._bad_cell(name, types[name])
            wanted = 'an integer' if cell.group(2).startswith('int') else 'a number'
            return UserError(f'{self.path}: row {row}, column {name.strip()!r}: not {wanted}: '
                             f'{value!r}')
        fields = re.search(r'Expected (\d+) columns, got (\d+)', message)
        if fields:
            return UserError(f'{self.path}: row {self._short_row(int(fields.group(1)))}: '
                             f'{fields.group(2)} fields, the header has {fields.group(1)} '
                             f'(delimiter {self.options.delimiter!r})')
        return UserError(f'{self.path}: not readable as CSV: {message.splitlines()[0]}')

    def _bad_cell(self, name: str, kind):
        """Row and text of the first cell of column ``name`` that pyarrow cannot convert."""
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.csv as pcsv
        reader = pcsv.open_csv(
            str(self.path), pcsv.ReadOptions(skip_rows=self.options.skip_rows,
                                             block_size=CSV_BLOCK_BYTES),
            pcsv.ParseOptions(delimiter=self.options.delimiter),
            pcsv.ConvertOptions(column_types={name: pa.string()}, include_columns=[name],
                                strings_can_be_null=True))
        row = 1

        def converts(texts) -> bool:
            texts = pc.utf8_trim_whitespace(texts)
            if self.options.decimal != '.':
                texts = pc.replace_substring(texts, self.options.decimal, '.')
            try:
                pc.cast(texts, kind)
                return True
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                return False
        for batch in reader:
            texts = batch.column(0)
            if not converts(texts):
                lo, hi = 0, len(texts)          # the first bad cell lies in [lo, hi)
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    lo, hi = (mid, hi) if converts(texts.slice(lo, mid - lo)) else (lo, mid)
                return row + lo, texts[lo].as_py()
            row += batch.num_rows
        return row, ''

    def _short_row(self, expected: int) -> int:
        """Return the row number of the first row without ``expected`` fields."""
        with open(self.path, encoding='utf-8-sig', newline='') as stream:
            for _ in range(self.options.skip_rows + 1):
                stream.readline()
            rows = (r for r in csv.reader(stream, delimiter=self.options.delimiter) if r)
            for row, fields in enumerate(rows, 1):
                if len(fields) != expected:
                    return row
        return 0


def _arrow_numbers(array) -> np.ndarray:
    """Return a pyarrow array as float64 (nulls NaN) or int64 (integers without nulls)."""
    import pyarrow as pa
    if array.null_count:
        array = array.cast(pa.float64()).fill_null(np.nan)
    return _as_numbers(array.to_numpy(zero_copy_only=False))


# --------------------------------------------------------------------------- MATLAB v5


class Mat5File(CampaignFile):
    """A MATLAB v4-v7 ``.mat`` file (``scipy.io``): loaded whole, then handed out in blocks."""

    format = 'mat'

    def __init__(self, path: Path, options: ReadOptions):
        from scipy.io import whosmat
        super().__init__(path, options)
        try:
            self._info = {name: (shape, kind) for name, shape, kind in whosmat(str(path))}
        except Exception as exc:  # noqa: BLE001 - scipy raises several kinds for a bad file
            raise UserError(f'{path}: not a MATLAB .mat file ({exc})') from None
        self._struct = None
        group = options.group
        if group:
            if group not in self._info:
                raise UserError(f'{path}: group {group!r} (the mapping\'s group) is not a '
                                f"variable of the file; it has: {', '.join(self._info)}")
            self._struct = self._load([group])[group]
            if not isinstance(self._struct, dict):
                raise UserError(f'{path}: variable {group!r} is a {self._info[group][1]}, not '
                                'a struct (give no group to read variables as columns)')
            self.columns = list(self._struct)
        else:
            self.columns = list(self._info)

    def _noun(self) -> str:
        return f'struct {self.options.group!r}' if self.options.group else 'file'

    def _load(self, names):
        from scipy.io import loadmat
        try:
            return loadmat(str(self.path), variable_names=names, simplify_cells=True)
        except Exception as exc:  # noqa: BLE001 - as above
            raise UserError(f'{self.path}: not readable as a MATLAB .mat file ({exc})') from None

    def _vector(self, name: str, value) -> np.ndarray:
        value = np.asarray(value)
        if value.dtype.kind not in _NUMERIC_KINDS:
            kind = self._info.get(name, (None, value.dtype))[1] if not self._struct else \
                value.dtype
            _fail_not_numeric(self.path, name, f'MATLAB class {kind}')
        if value.ndim > 1 and sorted(value.shape)[-2] > 1:
            raise UserError(f'{self.path}: column {name!r} is a '
                            f"{'x'.join(map(str, value.shape))} array, not a vector")
        return _as_numbers(value.reshape(-1))

    def blocks(self, names, block_rows=BLOCK_ROWS, integer=()) -> Iterator[Block]:
        """Load the variables (or the struct), check them, hand them out in blocks."""
        data = self._struct if self._struct is not None else self._load(list(names))
        columns = {n: self._vector(n, data[n]) for n in names}
        rows = _check_equal_lengths(self.path, {n: len(v) for n, v in columns.items()})
        for start in range(0, rows, block_rows):
            stop = min(start + block_rows, rows)
            yield Block(start + 1, {n: v[start:stop] for n, v in columns.items()},
                        stop / rows)


# --------------------------------------------------------------------------- HDF5, .mat v7.3


class Hdf5File(CampaignFile):
    """An HDF5 file or a MATLAB v7.3 ``.mat`` file (``h5py``), read a block at a time."""

    format = 'hdf5'

    def __init__(self, path: Path, options: ReadOptions, matlab: bool = False):
        import h5py
        super().__init__(path, options)
        self.matlab = matlab
        try:
            self._file = h5py.File(str(path), 'r')
        except OSError as exc:
            raise UserError(f'{path}: not an HDF5 file ({exc})') from None
        group = options.group
        node = self._file
        if group:
            if group not in self._file:
                self.close()
                raise UserError(f'{path}: group {group!r} (the mapping\'s group) does not '
                                f"exist; the file has: {', '.join(self._top())}")
            node = self._file[group]
        self._table = node if isinstance(node, h5py.Dataset) else None
        if self._table is not None:
            if node.dtype.names is None:
                self.close()
                raise UserError(f'{path}: {group!r} is a dataset without fields, not a table; '
                                'give the group that holds it')
            self.columns = list(node.dtype.names)
        else:
            self._group = node
            self.columns = [k for k, v in node.items() if isinstance(v, h5py.Dataset)
                            and k not in _MATLAB_INTERNAL]

    def _top(self) -> List[str]:
        return [k for k in self._file if k not in _MATLAB_INTERNAL]

    def _noun(self) -> str:
        import h5py
        if self._table is not None:
            return f'table {self.options.group!r}'
        groups, tables = [], []

        def visit(name, node):
            if isinstance(node, h5py.Group) and not name.startswith(_MATLAB_INTERNAL):
                groups.append(name)
            elif getattr(node, 'dtype', None) is not None and node.dtype.names:
                tables.append(name)
        self._file.visititems(visit)
        hints = ([f"groups: {', '.join(groups[:20])}"] if groups else []) + (
            [f"tables: {', '.join(tables[:20])}"] if tables else [])
        hint = f" (give one as group:; {'; '.join(hints)})" if hints else ''
        return f"group {self.options.group or '/'!r}{hint}"

    def _dataset(self, name: str):
        """Return the dataset of column ``name`` and the axis its rows run along."""
        ds = self._group[name]
        kind = ds.attrs.get('MATLAB_class', b'') if self.matlab else b''
        kind = kind.decode() if isinstance(kind, bytes) else str(kind)
        if ds.dtype.kind not in _NUMERIC_KINDS or kind in ('char', 'cell', 'struct'):
            _fail_not_numeric(self.path, name, f'MATLAB class {kind}' if kind else
                              f'HDF5 type {ds.dtype}')
        if ds.ndim == 1:
            return ds, 0
        if ds.ndim == 2 and min(ds.shape) == 1:
            return ds, int(ds.shape[1] > ds.shape[0] or ds.shape[0] == 1)
        raise UserError(f'{self.path}: column {name!r} is a '
                        f"{'x'.join(map(str, ds.shape))} array, not a vector")

    def blocks(self, names, block_rows=BLOCK_ROWS, integer=()) -> Iterator[Block]:
        """Read ``block_rows`` rows of each dataset (or of the table's fields) at a time."""
        if self._table is not None:
            table = self._table
            for name in names:
                if table.dtype[name].kind not in _NUMERIC_KINDS:
                    _fail_not_numeric(self.path, name, f'HDF5 type {table.dtype[name]}')
            rows, fields = table.shape[0], table.fields(list(names))

            def read(start, stop):
                part = fields[start:stop]
                if part.dtype.names is None:        # h5py drops the record of one field
                    return {names[0]: _as_numbers(part)}
                return {n: _as_numbers(part[n]) for n in names}
        else:
            sets = {n: self._dataset(n) for n in names}
            rows = _check_equal_lengths(self.path, {n: ds.shape[axis]
                                                    for n, (ds, axis) in sets.items()})

            def read(start, stop):
                return {n: _as_numbers(ds[start:stop] if ds.ndim == 1 else (
                    ds[0, start:stop] if axis else ds[start:stop, 0]))
                    for n, (ds, axis) in sets.items()}
        for start in range(0, rows, block_rows):
            stop = min(start + block_rows, rows)
            yield Block(start + 1, read(start, stop), stop / rows)

    def close(self) -> None:
        """Close the HDF5 file."""
        self._file.close()


# --------------------------------------------------------------------------- Parquet


class ParquetFile(CampaignFile):
    """A Parquet file, read in record batches."""

    format = 'parquet'

    def __init__(self, path: Path, options: ReadOptions):
        import pyarrow as pa
        import pyarrow.parquet as pq
        super().__init__(path, options)
        try:
            self._file = pq.ParquetFile(str(path))
        except (pa.ArrowException, OSError) as exc:
            raise UserError(f'{path}: not a Parquet file ({exc})') from None
        self._schema = self._file.schema_arrow
        self.columns = list(self._schema.names)

    def blocks(self, names, block_rows=BLOCK_ROWS, integer=()) -> Iterator[Block]:
        """Yield record batches of ``block_rows`` rows."""
        import pyarrow as pa
        for name in names:
            kind = self._schema.field(name).type
            if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)
                    or pa.types.is_boolean(kind)):
                _fail_not_numeric(self.path, name, f'Parquet type {kind}')
        rows = max(self._file.metadata.num_rows, 1)
        row = 1
        for batch in self._file.iter_batches(batch_size=block_rows, columns=list(names)):
            columns = {n: _arrow_numbers(batch.column(n)) for n in names}
            yield Block(row, columns, min((row - 1 + batch.num_rows) / rows, 1.0))
            row += batch.num_rows

    def close(self) -> None:
        """Close the Parquet file."""
        self._file.close()


# --------------------------------------------------------------------------- opening


def file_format(path: Path, given: Optional[str] = None) -> str:
    """Return the file's format: ``given`` (the mapping's ``format``), else by suffix."""
    if given:
        return given
    kind = SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise UserError(f'{path}: unknown file type {path.suffix or "(no suffix)"!r} (known: '
                        f"{', '.join(SUFFIXES)}); give format: in the mapping "
                        f"({', '.join(FORMATS)})")
    return kind


def _mat_version(path: Path) -> int:
    """Return the major version of a ``.mat`` file: 0 (v4), 1 (v5-v7) or 2 (v7.3, HDF5)."""
    from scipy.io.matlab import matfile_version
    try:
        return int(matfile_version(str(path))[0])
    except Exception as exc:  # noqa: BLE001 - scipy raises several kinds for a bad file
        raise UserError(f'{path}: not a MATLAB .mat file ({exc})') from None


def open_campaign_file(path, options: ReadOptions = ReadOptions(),
                       fmt: Optional[str] = None) -> CampaignFile:
    """Open one measurement file (format from ``fmt`` or the suffix)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: file not found')
    kind = file_format(path, fmt)
    if kind == 'csv':
        return CsvFile(path, options)
    if kind == 'parquet':
        return ParquetFile(path, options)
    if kind == 'hdf5':
        return Hdf5File(path, options)
    if _mat_version(path) == 2:
        return Hdf5File(path, options, matlab=True)
    return Mat5File(path, options)
