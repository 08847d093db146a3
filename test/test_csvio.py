"""The CSV module: the streaming roughness.csv writer and the readers with one-line errors."""
import numpy as np
import pytest

from train_rough_ros.errors import UserError
from train_rough_ros.io.csvio import format_rows, read_columns, read_rows, RoughnessCsvWriter

BIN_M = 0.01


def _reference_csv(rails, bin_m=BIN_M, quantities=(('m', '%.4e'),)) -> str:
    """The file as specified, row by row: one grid from the first to the last bin of any rail.

    ``rails``: ``{rail: (chainage_m, {quantity: values})}``; an empty cell where a rail has no
    bin or a NaN.
    """
    first = min(x[0] for x, _ in rails.values())
    last = max(x[-1] for x, _ in rails.values())
    n = int(round((last - first) / bin_m)) + 1
    cells = {}
    for rail, (x, values) in rails.items():
        for i, k in enumerate(np.round((x - first) / bin_m).astype(int)):
            for name, fmt in quantities:
                v = values[name][i]
                cells[(k, rail, name)] = '' if np.isnan(v) else fmt % v
    lines = ['chainage_m,' + ','.join(f'{rail}_{name}' for name, _ in quantities
                                      for rail in ('left', 'right'))]
    for k in range(n):
        row = ['%.3f' % (first + bin_m * k)]
        row += [cells.get((k, rail, name), '') for name, _ in quantities
                for rail in ('left', 'right')]
        lines.append(','.join(row))
    return '\n'.join(lines) + '\n'


def _two_rails(rng, n=6000, lag_m=20.0, right_first=False):
    """Left from 10.79 m; right starting 0.5 m later, ending 3 m earlier, with holes.

    ``right_first``: the left rail starts 1 m later instead (the lagging rail starts first).
    """
    x_left = 10.79 + BIN_M * np.arange(n)
    x_right = x_left[50:-300]
    if right_first:
        x_left, x_right = x_left[100:], x_left[:-300]
    x_right = np.delete(x_right, np.arange(1000, 1040))      # bins the rail never had
    left = rng.normal(0.0, 1e-5, len(x_left))
    right = rng.normal(0.0, 3e-5, len(x_right))
    left[2000:2300] = np.nan                                   # a rail may have NaN bins
    return {'left': (x_left, {'m': left}), 'right': (x_right, {'m': right})}, lag_m


def _push(writer, rail, x, values, start, stop):
    writer.push(rail, x[start:stop], values['m'][start:stop],
                **{k: v[start:stop] for k, v in values.items() if k != 'm'})


def _stream(writer, rails, lag_m, rng):
    """Push both rails in random blocks, the right rail final ``lag_m`` behind the left."""
    (x_left, left), (x_right, right) = rails['left'], rails['right']
    i = j = 0
    while i < len(x_left) or j < len(x_right):
        if i < len(x_left):
            stop = min(len(x_left), i + int(rng.integers(1, 400)))
            _push(writer, 'left', x_left, left, i, stop)
            i = stop
        while j < len(x_right):
            stop = min(len(x_right), j + int(rng.integers(1, 400)))
            if i < len(x_left) and x_right[stop - 1] > x_left[i - 1] - lag_m:
                break
            _push(writer, 'right', x_right, right, j, stop)
            j = stop


@pytest.mark.parametrize('right_first', [False, True])
def test_streamed_file_equals_the_one_shot_file(tmp_path, right_first):
    rng = np.random.default_rng(1)
    rails, lag_m = _two_rails(rng, right_first=right_first)
    writer = RoughnessCsvWriter(tmp_path / 'roughness.csv', BIN_M)
    _stream(writer, rails, lag_m, rng)
    writer.close()
    assert (tmp_path / 'roughness.csv').read_text() == _reference_csv(rails)
    assert writer.rows == len(_reference_csv(rails).splitlines()) - 1


def test_rows_are_written_once_both_rails_passed_them(tmp_path):
    rng = np.random.default_rng(2)
    (x_left, left), (x_right, right) = _two_rails(rng)[0].values()
    writer = RoughnessCsvWriter(tmp_path / 'r.csv', BIN_M)
    writer.push('left', x_left[:3000], left['m'][:3000])
    assert writer.rows == 0                                   # the right rail not in yet
    writer.push('right', x_right[:500], right['m'][:500])
    assert writer.rows == 550                                 # up to the right rail's last bin
    writer.push('right', x_right[500:4000], right['m'][500:4000])
    assert writer.rows == 3000                                # now the left rail holds back
    writer.close()


def test_one_rail_and_extra_quantities(tmp_path):
    rng = np.random.default_rng(3)
    x = 5.0 + BIN_M * np.arange(800)
    values = {'m': rng.normal(0, 1e-5, 800), 'std_m': rng.uniform(1e-7, 1e-6, 800),
              'valid': (rng.uniform(size=800) > 0.3).astype(float)}
    quantities = (('m', '%.4e'), ('valid', '%.0f'), ('std_m', '%.4e'))
    writer = RoughnessCsvWriter(tmp_path / 'r.csv', BIN_M, rails=('left',), fields=quantities)
    for start in range(0, 800, 333):
        writer.push('left', x[start:start + 333], values['m'][start:start + 333],
                    valid=values['valid'][start:start + 333],
                    std_m=values['std_m'][start:start + 333])
    writer.close()
    text = (tmp_path / 'r.csv').read_text()
    assert text.splitlines()[0] == ('chainage_m,left_m,right_m,left_valid,right_valid,'
                                    'left_std_m,right_std_m')
    assert text == _reference_csv({'left': (x, values)}, quantities=quantities)
    with pytest.raises(ValueError, match='fields'):
        RoughnessCsvWriter(tmp_path / 'q.csv', BIN_M, fields=quantities).push('left', x, x)


def test_chainage_must_increase(tmp_path):
    writer = RoughnessCsvWriter(tmp_path / 'r.csv', BIN_M, rails=('left',))
    writer.push('left', np.array([1.0, 1.01]), np.zeros(2))
    with pytest.raises(ValueError, match='increase'):
        writer.push('left', np.array([1.01, 1.02]), np.zeros(2))
    with pytest.raises(ValueError, match='not among'):
        writer.push('right', np.array([1.0]), np.zeros(1))
    writer.close()


def test_read_columns_gives_back_what_was_written(tmp_path):
    rng = np.random.default_rng(4)
    rails, _ = _two_rails(rng, n=3000)
    with RoughnessCsvWriter(tmp_path / 'r.csv', BIN_M) as writer:
        for rail, (x, values) in rails.items():
            writer.push(rail, x, values['m'])
    data = read_columns(tmp_path / 'r.csv', required=('chainage_m', 'left_m', 'right_m'))
    x_left, left = rails['left'][0], rails['left'][1]['m']
    assert len(data['chainage_m']) == len(x_left)
    np.testing.assert_allclose(data['chainage_m'], x_left, atol=5e-4)
    written = np.array([float('%.4e' % v) for v in left])
    np.testing.assert_array_equal(data['left_m'], written)               # NaN where empty
    assert np.isnan(data['right_m'][:50]).all() and np.isnan(data['right_m'][-300:]).all()
    assert np.isfinite(data['right_m'][50:1050]).all()


@pytest.mark.parametrize('text, message', [
    (None, 'r.csv: file not found'),
    ('', 'r.csv: empty file, expected a header line'),
    ('chainage_m,left_m\n1.0,2.0\n', "r.csv: no column 'right_m' (the columns are "
                                     'chainage_m, left_m)'),
    ('chainage_m,left_m,right_m\n1.0,2.0,3.0\n1.01,abc,3.0\n',
     "r.csv: line 3, column left_m: not a number: 'abc'"),
    ('chainage_m,left_m,right_m\n1.0,2.0,3.0\n1.01,2.0\n',
     'r.csv: line 3: 2 cells, expected 3 (chainage_m,left_m,right_m)'),
])
def test_bad_files_give_one_line_errors(tmp_path, text, message):
    path = tmp_path / 'r.csv'
    if text is not None:
        path.write_text(text)
    with pytest.raises(UserError) as error:
        read_columns(path, required=('chainage_m', 'left_m', 'right_m'))
    assert str(error.value) == f'{tmp_path}/{message}'
    assert len(str(error.value).splitlines()) == 1


def test_read_rows_text_and_numbers(tmp_path):
    path = tmp_path / 'defects.csv'
    path.write_text('chainage_m,rail,kind,depth_m\n60.0,left,weld,3.0e-4\n\n90.5,right,squat,\n')
    rows = read_rows(path, required=('rail', 'kind'), numeric=('chainage_m', 'depth_m'))
    assert rows[0] == {'chainage_m': 60.0, 'rail': 'left', 'kind': 'weld', 'depth_m': 3e-4}
    assert rows[1]['kind'] == 'squat' and np.isnan(rows[1]['depth_m'])
    assert read_rows(path)[1]['depth_m'] == ''
    path.write_text('chainage_m,rail\n60.0,left\nsixty,left\n')
    with pytest.raises(UserError, match=r"defects.csv: line 3, column chainage_m: not a number: "
                                        r"'sixty'$"):
        read_rows(path, numeric=('chainage_m',))
    with pytest.raises(UserError, match="no column 'kind'"):
        read_rows(path, required=('kind',))


@pytest.mark.parametrize('formats', [['%.3f', '%.4e', '%.4e'], ['%.1f', '%.0e', '%.6f'],
                                     ['%.0f', '%.9e', '%g']])
def test_vectorised_formatting_gives_pythons_characters(formats):
    """Random values over 60 decades, signs, zeros, NaN, inf, ties and carries (9.99995e-5)."""
    rng = np.random.default_rng(7)
    n = 20000
    table = np.column_stack([
        rng.normal(0, 1e3, n) * 10.0 ** rng.integers(-4, 4, n),
        rng.normal(0, 1e-5, n) * 10.0 ** rng.integers(-30, 30, n),
        rng.integers(-10 ** 6, 10 ** 6, n) / 8.0])                # exact binary ties
    table[::37, 0] = np.nan
    table[::53, 1] = 0.0
    table[1:12, 1] = [-0.0, 9.99995e-5, 1.23455e-5, np.inf, -np.inf, 5e-320, 1e300,
                      -9.99999e-100, 0.0125, 2.5, -0.0004]
    table[1:5, 0] = [-0.0004, 0.0125, -1234.5675, 999.9995]
    expected = ((','.join(formats) + '\n') * n) % tuple(table.ravel().tolist())
    assert format_rows(table, formats) == expected.replace('nan', '')
