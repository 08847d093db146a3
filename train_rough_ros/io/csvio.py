"""The one CSV module: the streaming ``roughness.csv`` writer and the readers of every CSV.

Numbers are formatted a block of rows at a time by numpy (:func:`format_rows`: the same
characters as Python's ``%``, 1.8x faster than one ``%`` call per block, itself ~10x faster
than a loop per row; an hour of bins is 7.2 M rows). An empty cell is a value that is not
known (a rail not estimated there); readers return it as NaN. Bad input files give a one-line
:class:`~train_rough_ros.errors.UserError` naming the file, the line and the column.
"""
import io
from pathlib import Path
import re
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import UserError

RAILS = ('left', 'right')                 # the columns' order in roughness.csv
CHAINAGE_FORMAT = '%.3f'
# Per-rail quantities: (column suffix, format). Columns are ``chainage_m``, then each
# quantity for each rail in turn (``left_m,right_m``, later ``left_valid,right_valid``, ...).
# Formats must be float formats ('%.0f' for flags): NaN, an empty cell, must format.
ROUGHNESS_FIELDS: Tuple[Tuple[str, str], ...] = (('m', '%.4e'),)
_READ_BLOCK_BYTES = 32 << 20              # the readers parse this much text at a time
_FLOAT_FORMAT = re.compile(r'^%\.(\d)([ef])$')       # what format_rows vectorises
_TIE = 1e-6              # a scaled value this close to a rounding tie: Python formats it


QUALITY_HEADER = ('from_m', 'to_m', 'rail', 'reason')


def write_quality_csv(path, stretches) -> None:
    """``quality.csv``: one row per stretch where a rail's estimate does not hold.

    ``stretches``: ``(from_m, to_m, rail, reason)``; the reasons are those of
    :mod:`~train_rough_ros.estimation.quality` (a bin may be in stretches of several).
    """
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(','.join(QUALITY_HEADER) + '\n')
        for lo, hi, rail, reason in stretches:
            stream.write(f'{lo:.3f},{hi:.3f},{rail},{reason}\n')


def read_quality_csv(path) -> List[Tuple[float, float, str, str]]:
    """Read ``quality.csv`` back: ``(from_m, to_m, rail, reason)`` rows."""
    path = Path(path)
    rows = []
    with open(path, encoding='utf-8') as stream:
        header = stream.readline().strip().split(',')
        if tuple(header) != QUALITY_HEADER:
            raise UserError(f'{path}: line 1: expected the header {",".join(QUALITY_HEADER)}')
        for number, line in enumerate(stream, start=2):
            cells = line.strip().split(',')
            try:
                rows.append((float(cells[0]), float(cells[1]), cells[2], cells[3]))
            except (ValueError, IndexError):
                raise UserError(f'{path}: line {number}: expected from_m,to_m,rail,reason') \
                    from None
    return rows


class _RailQueue:
    """Bins of one rail pushed but not yet written: (first row index, {field: values})."""

    def __init__(self):
        self.pieces: List[Tuple[int, Dict[str, np.ndarray]]] = []
        self.pending: List[Tuple[np.ndarray, Dict[str, np.ndarray]]] = []   # before the origin
        self.end: Optional[int] = None    # rows below are final for this rail
        self.last_m = -np.inf             # chainage of the newest bin pushed


class RoughnessCsvWriter:
    """Write ``roughness.csv`` as the rails' bins arrive, on one uniform grid of ``bin_m``.

    ``push(rail, chainage_m, roughness_m)`` takes each rail's finished bins (increasing
    chainage; a rail may skip bins or hold NaN: an empty cell). The rails arrive at different
    positions: a row is written once every rail of ``rails`` has passed it, so the writer holds
    only the rails' lag. The first row is the first bin of any rail, like the one-shot writer's;
    :meth:`close` writes the rest up to the last bin of any rail. ``fields`` names per-rail
    columns beyond the roughness (``(('m', '%.4e'), ('std_m', '%.4e'))``); ``push`` then takes
    them by suffix (``std_m=...``).
    """

    def __init__(self, path, bin_m: float, rails: Sequence[str] = RAILS,
                 fields: Sequence[Tuple[str, str]] = ROUGHNESS_FIELDS):
        unknown = [r for r in rails if r not in RAILS]
        if unknown or not rails:
            raise ValueError(f'rails must be some of {RAILS}, got {tuple(rails)}')
        self.path, self.bin_m = Path(path), float(bin_m)
        self.rails, self.fields = tuple(rails), tuple(fields)
        self.names = [name for name, _ in self.fields]
        self._queues = {rail: _RailQueue() for rail in self.rails}
        self._origin_m: Optional[float] = None    # chainage of row 0
        self._origin_index = 0                    # row index of the origin bin
        self._written = 0                         # rows below are on disk
        self._formats = [CHAINAGE_FORMAT] + [fmt for _, fmt in self.fields for _ in RAILS]
        header = ['chainage_m'] + [f'{rail}_{name}' for name, _ in self.fields
                                   for rail in RAILS]
        self._stream = open(self.path, 'w', encoding='utf-8')
        self._stream.write(','.join(header) + '\n')
        self.rows = 0

    def push(self, rail: str, chainage_m: np.ndarray, roughness_m: np.ndarray,
             **more: np.ndarray) -> None:
        """Add finished bins of ``rail``; writes the rows that every rail has now passed."""
        if rail not in self._queues:
            raise ValueError(f'rail {rail!r} not among {self.rails}')
        x = np.asarray(chainage_m, dtype=float)
        if not len(x):
            return
        values = dict(more, m=roughness_m)
        if set(values) != set(self.names):
            raise ValueError(f'push needs the fields {self.names}, got {sorted(values)}')
        queue = self._queues[rail]
        if x[0] <= queue.last_m or np.any(np.diff(x) <= 0):
            raise ValueError(f'{rail} rail: chainage must increase from push to push')
        queue.last_m = float(x[-1])
        values = {k: np.asarray(v, dtype=float) for k, v in values.items()}
        queue.pending.append((x, values))
        if self._origin_m is None and all(q.pending for q in self._queues.values()):
            self._set_origin()
        if self._origin_m is not None:
            self._index_pending(queue)
            self._write(min(q.end for q in self._queues.values()))

    def close(self) -> None:
        """Write the remaining rows (up to the last bin of any rail) and close the file."""
        if self._stream.closed:
            return
        if self._origin_m is None and any(q.pending for q in self._queues.values()):
            self._set_origin()
        if self._origin_m is not None:
            for queue in self._queues.values():
                self._index_pending(queue)
            ends = [q.end for q in self._queues.values() if q.end is not None]
            self._write(max(ends))
        self._stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _set_origin(self) -> None:
        """Row 0 is the earliest first bin over the rails that have pushed."""
        firsts = [q.pending[0][0][0] for q in self._queues.values() if q.pending]
        self._origin_m = float(min(firsts))
        for queue in self._queues.values():
            self._index_pending(queue)

    def _index_pending(self, queue: _RailQueue) -> None:
        for x, values in queue.pending:
            index = np.round((x - self._origin_m) / self.bin_m).astype(np.int64)
            if index[0] < self._written:
                raise ValueError('bins arrived for rows already written (chainage went back)')
            queue.pieces.append((index, values))
            queue.end = int(index[-1]) + 1
        queue.pending.clear()

    def _write(self, end: int) -> None:
        """Write rows ``_written .. end - 1`` from the queued pieces."""
        start = self._written
        if end <= start:
            return
        n, n_rails = end - start, len(RAILS)
        table = np.full((n, 1 + n_rails * len(self.names)), np.nan)
        # Row chainage as the one-shot writer computes it: first + bin * k.
        table[:, 0] = self._origin_m + self.bin_m * np.arange(start, end)
        for rail, queue in self._queues.items():
            column = RAILS.index(rail)
            if 'valid' in self.names:
                # A row this rail has no bin for (a gap): not valid, rather than unknown.
                table[:, 1 + self.names.index('valid') * n_rails + column] = 0.0
            kept = []
            for index, values in queue.pieces:
                inside = index < end
                for f, name in enumerate(self.names):
                    table[index[inside] - start, 1 + f * n_rails + column] = values[name][inside]
                if not inside.all():
                    kept.append((index[~inside], {k: v[~inside] for k, v in values.items()}))
            queue.pieces = kept
        self._stream.write(format_rows(table, self._formats))
        self._written = end
        self.rows += n


_DIGITS4 = np.frombuffer(''.join(f'{i:04d}' for i in range(10000)).encode(), dtype='<u4')
with np.errstate(over='ignore'):
    _POW10 = 10.0 ** np.arange(-340, 341)                 # _POW10[340 + k] == 10 ** k


def _put_digits(out: np.ndarray, q: np.ndarray) -> None:
    """Write the decimal digits of integers ``0 <= q < 10**width`` into ``out`` (n, width)."""
    width = out.shape[1]
    q = q.astype(np.int32 if width <= 9 else np.int64)
    end = width
    while end > 0:
        q, r = np.divmod(q, 10000) if end > 4 else (q, q)
        start = max(0, end - 4)
        out[:, start:end] = _DIGITS4[r].view(np.uint8).reshape(-1, 4)[:, 4 - end + start:]
        end = start


def _near_tie(s: np.ndarray) -> np.ndarray:
    """Where ``s`` (scaled, >= 0) may round either way: its float error reaches the tie.

    ``s`` carries at most two roundings (the power of ten, the product): ``4e-16 s``.
    """
    return np.abs(s - np.floor(s) - 0.5) < _TIE + 4e-16 * s


class _Fixed:
    """``%.{decimals}f`` of a column: its digits now, its characters on :meth:`write`."""

    def __init__(self, x: np.ndarray, decimals: int):
        self.x, self.decimals = x, decimals
        a = np.abs(x)
        self.hard = np.isinf(a) | (a >= 1e15 / 10 ** decimals)
        s = np.where(self.hard | np.isnan(a), 0.0, a) * 10.0 ** decimals
        self.hard |= _near_tie(s)
        self.whole, self.frac = np.divmod(np.rint(s).astype(np.int64), 10 ** decimals)
        self.digits = len(str(int(self.whole.max()))) if len(x) else 1
        self.width = 1 + self.digits + (1 + decimals if decimals else 0)

    def write(self, chars: np.ndarray, keep: np.ndarray) -> None:
        d = self.digits
        chars[:, 0] = ord('-')
        keep[:, 0] = np.signbit(self.x)
        _put_digits(chars[:, 1:1 + d], self.whole)
        for k in range(1, d):                              # no leading zeros
            keep[:, d - k] = self.whole >= 10 ** k
        if self.decimals:
            chars[:, 1 + d] = ord('.')
            _put_digits(chars[:, 2 + d:], self.frac)


class _Exponent:
    """``%.{decimals}e`` of a column: mantissa and exponent now, characters on :meth:`write`."""

    def __init__(self, x: np.ndarray, decimals: int):
        self.x, self.decimals = x, decimals
        a = np.abs(x)
        zero = a == 0
        self.hard = np.isinf(a) | ((a < 1e-280) & ~zero)       # inf, 10**-280 or less: Python
        a = np.where(self.hard | zero | np.isnan(a), 1.0, a)
        e = np.floor(np.log10(a)).astype(np.int64)
        s = a * _POW10[340 + decimals - e]
        e += (s >= 10.0 ** (decimals + 1)).astype(np.int64) - (s < 10.0 ** decimals)
        s = a * _POW10[340 + decimals - e]
        self.hard |= _near_tie(s)
        q = np.rint(s).astype(np.int64)
        carry = q >= 10 ** (decimals + 1)                 # 9.99995e-05 is 1.0000e-04
        q[carry] //= 10
        e[carry] += 1
        q[zero], e[zero] = 0, 0
        self.q, self.e = q, e
        self.width = decimals + 8 if decimals else 7

    def write(self, chars: np.ndarray, keep: np.ndarray) -> None:
        d = self.decimals
        chars[:, 0] = ord('-')
        keep[:, 0] = np.signbit(self.x)
        _put_digits(chars[:, 1:2], self.q // 10 ** d)
        tail = 2
        if d:
            chars[:, 2] = ord('.')
            _put_digits(chars[:, 3:3 + d], self.q % 10 ** d)
            tail = 3 + d
        chars[:, tail] = ord('e')
        chars[:, tail + 1] = np.where(self.e < 0, ord('-'), ord('+'))
        _put_digits(chars[:, tail + 2:], np.abs(self.e))
        keep[:, tail + 2] = np.abs(self.e) >= 100          # two exponent digits at least


def format_rows(table: np.ndarray, formats) -> str:
    r"""Format ``(','.join(formats) + '\n') * n % table``, NaN as an empty cell.

    Vectorised for ``%.Nf`` and ``%.Ne`` (the same characters as Python's, which rounds the
    exact binary value: the few values within ``_TIE`` of a rounding tie are formatted by
    Python); other formats go through ``%`` whole.
    """
    specs = [_FLOAT_FORMAT.match(f) for f in formats]
    if not all(specs) or not len(table):
        return _percent_rows(table, formats)
    columns = [(_Fixed if m.group(2) == 'f' else _Exponent)(x, int(m.group(1)))
               for m, x in zip(specs, np.ascontiguousarray(np.asarray(table, float).T))]
    n = len(table)
    chars = np.empty((n, sum(c.width + 1 for c in columns)), np.uint8)
    keep = np.ones(chars.shape, bool)
    slow = np.zeros(n, bool)
    at = 0
    for j, column in enumerate(columns):
        cells = slice(at, at + column.width)
        column.write(chars[:, cells], keep[:, cells])
        empty = np.isnan(column.x)
        if empty.any():
            keep[empty, cells] = False
        slow |= column.hard & ~empty
        at += column.width
        chars[:, at] = ord(',') if j < len(columns) - 1 else ord('\n')
        at += 1
    text = chars[keep].tobytes().decode('ascii')
    rows = np.flatnonzero(slow)
    if not len(rows):
        return text
    if len(rows) > n // 100:                              # ties everywhere (decimal data)
        return _percent_rows(table, formats)
    ends = np.cumsum(keep.sum(axis=1))
    out, start = [], 0
    for row in rows:
        out += [text[start:ends[row - 1] if row else 0],
                _percent_rows(table[row:row + 1], formats)]
        start = ends[row]
    out.append(text[start:])
    return ''.join(out)


def _percent_rows(table, formats) -> str:
    """Format the rows with one ``%`` call: the reference, and the fallback."""
    text = ((','.join(formats) + '\n') * len(table)) % tuple(np.ravel(table).tolist())
    return text.replace('nan', '')


def _open_text(path: Path):
    if not path.is_file():
        raise UserError(f'{path}: file not found')
    return open(path, encoding='utf-8', newline=None)


def _header(path: Path, stream, required: Sequence[str]) -> List[str]:
    line = stream.readline()
    header = [h.strip() for h in line.rstrip('\n').split(',')]
    if not line.strip():
        raise UserError(f'{path}: empty file, expected a header line')
    missing = [r for r in required if r not in header]
    if missing:
        raise UserError(f"{path}: no column {missing[0]!r} (the columns are "
                        f"{', '.join(header)})")
    return header


def _cell_error(path: Path, first_line: int, lines: Sequence[str], header: Sequence[str],
                numeric: Sequence[str]) -> UserError:
    """Find the first bad row of a block that failed to parse and describe it."""
    for number, line in enumerate(lines, start=first_line):
        if not line.strip():
            continue
        cells = line.rstrip('\n').split(',')
        if len(cells) != len(header):
            return UserError(f'{path}: line {number}: {len(cells)} cells, expected '
                             f'{len(header)} ({",".join(header)})')
        for name, cell in zip(header, cells):
            if name not in numeric or not cell.strip():
                continue
            try:
                float(cell)
            except ValueError:
                return UserError(f'{path}: line {number}, column {name}: not a number: '
                                 f'{cell.strip()!r}')
    return UserError(f'{path}: lines {first_line}-{first_line + len(lines) - 1}: unreadable')


def _parse_block(text: str) -> np.ndarray:
    """Numbers of complete CSV lines; an empty cell is NaN (``np.loadtxt`` refuses them)."""
    text = '\n' + text
    for _ in range(2):                               # ',,,' needs two passes
        text = text.replace(',,', ',nan,')
    text = text.replace('\n,', '\nnan,').replace(',\n', ',nan\n')
    return np.loadtxt(io.StringIO(text), delimiter=',', ndmin=2, dtype=float)


def read_columns(path, required: Sequence[str] = ()) -> Dict[str, np.ndarray]:
    """Read a numeric CSV file with a header line: ``{column: values}``, an empty cell NaN."""
    path = Path(path)
    blocks, line = [], 2
    with _open_text(path) as stream:
        header = _header(path, stream, required)
        while True:
            lines = stream.readlines(_READ_BLOCK_BYTES)
            if not lines:
                break
            if not lines[-1].endswith('\n'):
                lines[-1] += '\n'
            try:
                block = _parse_block(''.join(lines))
            except ValueError:
                raise _cell_error(path, line, lines, header, header) from None
            if block.size and block.shape[1] != len(header):
                raise _cell_error(path, line, lines, header, header)
            blocks.append(block)
            line += len(lines)
    data = (np.concatenate(blocks) if blocks else np.zeros((0, len(header))))
    return {name: np.ascontiguousarray(data[:, i]) for i, name in enumerate(header)}


def read_rows(path, required: Sequence[str] = (),
              numeric: Sequence[str] = ()) -> List[Dict[str, object]]:
    """Read a CSV file with a header line as one dict per row (text cells, stripped).

    Columns named in ``numeric`` are converted to float (an empty cell: NaN).
    """
    path = Path(path)
    rows = []
    with _open_text(path) as stream:
        header = _header(path, stream, tuple(required) + tuple(numeric))
        for number, text in enumerate(stream, start=2):
            if not text.strip():
                continue
            cells = [c.strip() for c in text.rstrip('\n').split(',')]
            if len(cells) != len(header):
                raise _cell_error(path, number, [text], header, numeric)
            row: Dict[str, object] = dict(zip(header, cells))
            try:
                for name in numeric:
                    row[name] = float(row[name]) if row[name] else float('nan')
            except ValueError:
                raise _cell_error(path, number, [text], header, numeric) from None
            rows.append(row)
    return rows
