"""Fleet: batch on Dask into the condition store, read back by pyarrow, DuckDB, pandas; query.

A module's store, made once: the committed bag twice (a copy under another name), a 300 m
pass of ``config/scenarios/fleet_a.yaml`` (sections with band levels) and a corrupt bag,
batched through the CLI with two workers (threads: process workers take ~1.2 s to start
plus ~2 s of imports and warm-up each, longer than these bags; one test uses processes).
"""
import contextlib
import io
import json
import re
import shutil

import numpy as np
import pytest

from conftest import ROOT
from train_rough_ros.app.cli import main
from train_rough_ros.errors import UserError
from train_rough_ros.fleet import batch, store as fleet_store
from train_rough_ros.fleet.query import run_query
from train_rough_ros.fleet.store import bins_table, content_hash, run_tables, Store

pa = pytest.importorskip('pyarrow')
ds = pytest.importorskip('pyarrow.dataset')
pacsv = pytest.importorskip('pyarrow.csv')
pc = pytest.importorskip('pyarrow.compute')
pq = pytest.importorskip('pyarrow.parquet')
duckdb = pytest.importorskip('duckdb')
pytest.importorskip('distributed')

BAG = ROOT / 'bags' / 'default_short'
VEHICLE = ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml'


def _run(argv):
    """``main(argv)``: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main([str(a) for a in argv])
    return status, out.getvalue(), err.getvalue()


def _copy_bag(source, target):
    """A copy of a bag with its .mcap renamed (another recording for the content hash)."""
    shutil.copytree(source, target, ignore=shutil.ignore_patterns('truth'))
    old = next(target.glob('*.mcap'))
    old.rename(target / f'{target.name}_0.mcap')
    meta = target / 'metadata.yaml'
    meta.write_text(meta.read_text().replace(old.name, f'{target.name}_0.mcap'))
    return target


@pytest.fixture(scope='module')
def fleet(tmp_path_factory):
    """The bags, a direct ``process`` of the committed bag, and the batch's store."""
    root = tmp_path_factory.mktemp('fleet')
    bags = root / 'bags'
    bags.mkdir()
    _copy_bag(BAG, bags / 'copy')
    bad = bags / 'corrupt'
    bad.mkdir()
    (bad / 'corrupt_0.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(range(256)) * 40)
    status, _, err = _run(['simulate', '--scenario', 'fleet_a', '--out', bags / 'pass_a',
                           '--quiet'])
    assert status == 0, err
    listing = bags / 'list.yaml'
    listing.write_text(f'defaults: {{vehicle: {VEHICLE}, line: north}}\n'
                       f'bags:\n  - {{bag: {BAG}}}\n  - {{bag: copy}}\n'
                       '  - {bag: pass_a, start_chainage_m: 0.0}\n  - {bag: corrupt}\n')
    status, out, err = _run(['process', BAG, '--vehicle', VEHICLE, '--out', root / 'direct',
                             '--quiet'])
    assert status == 0, err
    result = _run(['batch', '--from', listing, '--out', root / 'store', '--workers', 2,
                   '--threads', '--quiet'])
    return {'root': root, 'bags': bags, 'list': listing, 'store': root / 'store',
            'direct': root / 'direct', 'batch': result}


def _runs(store):
    return {r['bag'].rsplit('/', 1)[-1]: r for r in Store(store).runs()}


def test_batch_stores_the_good_bags_and_reports_the_corrupt_one(fleet):
    status, out, err = fleet['batch']
    assert status == 1, err                              # one bag failed
    lines = out.splitlines()
    assert sum(line.startswith('ok ') for line in lines) == 3, out
    failed = [line for line in lines if line.startswith('failed')]
    assert len(failed) == 1 and 'corrupt: no messages in the recording' in failed[0], out
    assert lines[-1].startswith('batch: 3 stored, 1 failed, 0 skipped'), out
    runs = _runs(fleet['store'])
    assert {k: r['status'] for k, r in runs.items()} == {
        'default_short': 'ok', 'copy': 'ok', 'pass_a': 'ok', 'corrupt': 'failed'}
    assert runs['corrupt']['error'].endswith('corrupt: no messages in the recording')
    good = runs['default_short']
    assert good['line'] == 'north' and good['vehicle'].startswith('Manchester')
    assert good['max_speed_mps'] == pytest.approx(20.0, abs=0.5)
    assert good['date'].year >= 2020 and good['odometry_scale_status'] == 'calibrated'
    assert json.loads(good['params_json'])['estimator']['bin_m'] == 0.01
    assert good['content_hash'] == content_hash(BAG)
    assert not (fleet['store'] / '.staging').exists()


def test_a_rerun_skips_what_is_stored_and_tries_the_failed_again(fleet):
    parts = sorted(fleet['store'].glob('bins/*/*/*.parquet'))
    stamps = [p.stat().st_mtime_ns for p in parts]
    status, out, _ = _run(['batch', '--from', fleet['list'], '--out', fleet['store'],
                           '--workers', 1, '--threads', '--quiet'])
    assert status == 1
    assert out.splitlines()[-1].startswith('batch: 0 stored, 1 failed, 3 skipped'), out
    assert [p.stat().st_mtime_ns for p in parts] == stamps      # not written again
    assert len(Store(fleet['store']).runs()) == 4


def test_the_stored_bins_are_the_runs_roughness_csv(fleet):
    """pyarrow reads the dataset back; the committed bag's bins are its roughness.csv's."""
    dataset = ds.dataset(fleet['store'] / 'bins', format='parquet', partitioning='hive')
    table = dataset.to_table(filter=ds.field('run_id') == _runs(fleet['store'])[
        'default_short']['run_id'])
    direct = bins_table(fleet['direct'] / 'roughness.csv')
    assert table.num_rows == direct.num_rows > 20000
    for name in ('chainage_m', 'rail', 'roughness_m', 'valid', 'std_m'):
        assert table[name].to_pylist() == direct[name].to_pylist(), name
    assert set(table['line'].to_pylist()) == {'north'}
    files = list((fleet['store'] / 'bins').rglob('*.parquet'))
    assert {pq.ParquetFile(f).metadata.row_group(0).column(0).compression
            for f in files} == {'ZSTD'}


def test_duckdb_and_pandas_read_the_same_store(fleet):
    sql = ("SELECT run_id, count(*) AS n FROM read_parquet('{}/bins/*/*/*.parquet', "
           'hive_partitioning = true) GROUP BY run_id ORDER BY run_id')
    counts = dict(duckdb.sql(sql.format(fleet['store'])).fetchall())
    assert len(counts) == 3
    pandas = pytest.importorskip('pandas')
    frame = pandas.read_parquet(fleet['store'] / 'defects')
    assert len(frame) == len(duckdb.sql(
        f"SELECT * FROM read_parquet('{fleet['store']}/defects/*/*/*.parquet')").fetchall())
    assert set(frame['kind']) >= {'weld', 'squat'}
    bins = pandas.read_parquet(fleet['store'] / 'bins', columns=['run_id'])
    assert bins['run_id'].value_counts().to_dict() == counts


def test_query_prints_a_table_csv_and_json(fleet):
    sql = 'SELECT rail, count(*) AS n FROM defects GROUP BY rail ORDER BY rail'
    status, out, _ = _run(['query', fleet['store'], sql])
    assert status == 0 and out.splitlines()[0].split() == ['rail', 'n']
    assert out.splitlines()[-1] == '(2 rows)'
    status, out, _ = _run(['query', fleet['store'], sql, '--csv'])
    assert out.splitlines()[0] == 'rail,n' and out.splitlines()[1].startswith('left,')
    status, out, _ = _run(['query', fleet['store'], sql, '--json'])
    assert [row['rail'] for row in json.loads(out)] == ['left', 'right']


@pytest.mark.parametrize('sql', ['selec 1', 'SELECT nope FROM runs', 'SELECT * FROM nothere'])
def test_a_bad_query_is_one_line(fleet, sql):
    status, out, err = _run(['query', fleet['store'], sql])
    assert status == 2 and out == ''
    assert len(err.strip().splitlines()) == 1 and err.startswith('train-rough: error: query:')


def test_the_documented_queries_run_and_give_the_runs_numbers(fleet):
    text = (ROOT / 'docs' / 'fleet.md').read_text()
    queries = re.findall(r'```sql\n(.*?)```', text, re.S)
    assert len(queries) >= 5
    results = [run_query(fleet['store'], sql) for sql in queries]
    assert all(rows for _, rows in results)
    # Worst sections: the first row is the pass's largest max_excess_db of a valid section.
    columns, rows = results[1]
    sections = pacsv.read_csv(fleet['store'].parent / 'direct' / 'sections.csv')
    assert columns[:4] == ['line', 'section_start_m', 'rail', 'worst_excess_db']
    stored = duckdb.sql(
        f"SELECT max(max_excess_db) FROM read_parquet('{fleet['store']}/sections/*/*/*.parquet')"
        ' WHERE valid_fraction >= 0.9').fetchall()[0][0]
    assert rows[0][3] == pytest.approx(stored) and sections.num_rows > 0
    # A defect's history: the simulated squat at 230 m, right rail, in the pass.
    columns, rows = results[2]
    assert [(r[2], round(r[3])) for r in rows] == [('squat', 230)]


def test_a_run_is_written_whole_or_not_at_all(fleet, tmp_path, monkeypatch):
    tables = run_tables(fleet['direct'])
    store = Store(tmp_path / 'store')
    record = fleet_store.RunRecord('r-1', 'north', {'status': 'ok', 'content_hash': 'abc'})
    calls = []
    real = fleet_store.pq.write_table

    def failing(table, path, **kw):
        calls.append(path)
        if len(calls) == 3:
            raise OSError('disk full')
        real(table, path, **kw)
    monkeypatch.setattr(fleet_store.pq, 'write_table', failing)
    with pytest.raises(OSError):
        store.write_run(record, tables)
    assert not list(store.path.glob('*/line=*/run_id=*'))        # nothing in place
    monkeypatch.setattr(fleet_store.pq, 'write_table', real)
    store.write_run(record, tables)
    assert store.ok_hashes() == {'abc': 'r-1'}
    # A crash between renames: partitions without a runs row, removed at the next start.
    shutil.rmtree(store.partition('runs', 'north', 'r-1'))
    assert store.clean_orphans() == ['r-1']
    assert not list(store.path.glob('*/line=*/run_id=*'))


def test_any_known_csv_of_a_run_is_stored(fleet, tmp_path):
    out = tmp_path / 'run'
    shutil.copytree(fleet['direct'], out, ignore=shutil.ignore_patterns('wheel*.csv'))
    (out / 'wheels.csv').write_text('wheel,name,rail,flat_depth_m,flats\n0,w1_left,left,1e-4,3\n'
                                    '1,w1_right,right,,2\n')
    tables = run_tables(out)
    assert set(tables) == {'bins', 'sections', 'defects', 'quality', 'wheels'}
    wheels = tables['wheels']
    assert wheels['name'].to_pylist() == ['w1_left', 'w1_right']
    assert wheels.schema.field('flats').type == pa.float64()
    assert wheels['flat_depth_m'].to_pylist() == [1e-4, None]


def test_the_content_hash_sees_the_name_size_and_ends(tmp_path):
    bag = _copy_bag(BAG, tmp_path / 'one')
    first = content_hash(bag)
    mcap = next(bag.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    data[-1] ^= 1
    mcap.write_bytes(bytes(data))
    assert content_hash(bag) != first
    assert content_hash(_copy_bag(bag, tmp_path / 'two')) != content_hash(bag)


def test_the_bag_list_csv_and_yaml(tmp_path):
    defaults = batch.Job(bag='', vehicle=str(VEHICLE))
    (tmp_path / 'list.csv').write_text('bag,line,direction,start_chainage_m\n'
                                       'a,north,decreasing,1250\nb,,,\n')
    jobs = batch.read_list(tmp_path / 'list.csv', defaults)
    assert [(j.bag, j.line, j.direction, j.start_chainage_m) for j in jobs] == [
        (str(tmp_path / 'a'), 'north', 'decreasing', 1250.0),
        (str(tmp_path / 'b'), 'default', 'increasing', None)]
    (tmp_path / 'list.yaml').write_text('defaults: {line: south}\nbags:\n  - {bag: x}\n')
    assert batch.read_list(tmp_path / 'list.yaml', defaults)[0].line == 'south'
    (tmp_path / 'bad.csv').write_text('bag,speed\na,3\n')
    with pytest.raises(UserError, match=r'bad.csv: line 1: column .speed.'):
        batch.read_list(tmp_path / 'bad.csv', defaults)
    (tmp_path / 'bad2.csv').write_text('bag,start_chainage_m\na,far\n')
    with pytest.raises(UserError, match=r'bad2.csv: line 2: start_chainage_m'):
        batch.read_list(tmp_path / 'bad2.csv', defaults)
    with pytest.raises(UserError, match='direction'):
        batch.check_job(batch.Job(bag='a', vehicle=str(VEHICLE), direction='up'), 'row 1')
    with pytest.raises(UserError, match='line'):
        batch.check_job(batch.Job(bag='a', vehicle=str(VEHICLE), line='a/b'), 'row 1')


def test_process_workers_make_the_same_store(fleet, tmp_path):
    """A LocalCluster of two worker processes: the same bins as the threads' store."""
    bags = [BAG, fleet['bags'] / 'copy']
    outcomes = batch.run_batch([batch.Job(bag=str(b), vehicle=str(VEHICLE), line='north')
                                for b in bags], tmp_path / 'store', workers=2, processes=True)
    assert [o.status for o in outcomes] == ['ok', 'ok']
    sql = ('SELECT run_id, rail, sum(roughness_m), count(*) FROM bins '
           'GROUP BY ALL ORDER BY ALL')
    assert run_query(tmp_path / 'store', sql)[1] == [
        r for r in run_query(fleet['store'], sql)[1] if not r[0].startswith('pass_a')]


@pytest.mark.slow
def test_a_scheduler_and_two_worker_processes_make_the_same_store(fleet, tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes; batch --scheduler ADDRESS."""
    import subprocess
    import sys
    import time
    dask = [sys.executable, '-m', 'distributed.cli.dask_scheduler']
    address_file = tmp_path / 'scheduler.json'
    started = [subprocess.Popen(dask + ['--scheduler-file', address_file, '--port', '0',
                                        '--dashboard-address', ':0'],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(200):
            if address_file.is_file() and address_file.read_text().strip():
                break
            time.sleep(0.1)
        address = json.loads(address_file.read_text())['address']
        for _ in range(2):
            started.append(subprocess.Popen(
                [sys.executable, '-m', 'distributed.cli.dask_worker', address, '--nthreads',
                 '1', '--no-nanny'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        status, out, err = _run(['batch', '--from', fleet['list'], '--out', tmp_path / 'store',
                                 '--scheduler', address, '--quiet'])
    finally:
        for process in reversed(started):
            process.terminate()
            process.wait(timeout=30)
    assert status == 1 and out.splitlines()[-1].startswith('batch: 3 stored, 1 failed'), out
    sql = ('SELECT run_id, rail, sum(roughness_m), count(*) FROM bins '
           'GROUP BY ALL ORDER BY ALL')
    assert run_query(tmp_path / 'store', sql)[1] == run_query(fleet['store'], sql)[1]


@pytest.fixture(scope='module')
def aligned(fleet):
    """fleet_a's pass, fleet_b's (odometry 0.5 % long, start told 12.5 m early, no scale
    calibration) and fleet_a's bins as a pass the other way (decreasing from 300 m, rails
    swapped, 5 m off), aligned to fleet_a's; 100 m windows (the passes are 300 m)."""
    from datetime import datetime, timezone
    from train_rough_ros.fleet.align import align_line
    root = fleet['root']
    status, _, err = _run(['simulate', '--scenario', 'fleet_b', '--out', root / 'pass_b',
                           '--quiet'])
    assert status == 0, err
    (root / 'noscale.yaml').write_text('scale_calibration: false\n')
    (root / 'ab.csv').write_text(f"bag,params,start_chainage_m\n{fleet['bags'] / 'pass_a'},,\n"
                                 'pass_b,noscale.yaml,-12.5\n')
    status, out, err = _run(['batch', '--from', root / 'ab.csv', '--out', root / 'ab',
                             '--threads', '--quiet'])
    assert status == 0, out + err
    store = Store(root / 'ab')
    runs = {r['run_id'].split('-')[0]: r for r in store.runs()}
    bins = pq.read_table(store.partition('bins', 'default', runs['pass_a']['run_id'])
                         / 'part-0.parquet')
    back = bins.set_column(0, 'chainage_m', pc.subtract(605.0, bins['chainage_m']))
    back = back.set_column(1, 'rail', pa.array(
        ['right' if r == 'left' else 'left' for r in bins['rail'].to_pylist()]))
    # As batch stores a decreasing run: in line chainage and line rails.
    store.write_run(fleet_store.RunRecord('back-1', 'default', {
        'status': 'ok', 'direction': 'decreasing', 'start_chainage_m': 300.0,
        'date': datetime(2030, 1, 1, tzinfo=timezone.utc)}),
        fleet_store.to_line_frame({'bins': back}, 300.0, 100.0))
    return store, align_line(store.path, 'default', window_m=100.0)


def test_alignment_finds_the_start_offset_and_the_odometry_drift(aligned):
    store, results = aligned
    by_name = {k.split('-')[0]: v for k, v in results.items()}
    assert by_name['pass_a'].offset_m == pytest.approx(0.0, abs=1e-3)   # the reference
    b = by_name['pass_b']
    # Truth: x_true = (x + 12.5) / 1.005, so offset 12.5 m at the start, drift -0.4975 %.
    assert b.offset_m == pytest.approx(12.5, abs=0.02)
    assert b.drift == pytest.approx(-0.005 / 1.005, abs=2e-4)
    expected = (b.centres_m + 12.5) / 1.005 - b.centres_m
    assert np.median(np.abs(b.offsets_m - expected)) < 0.01 and b.residual_m < 0.02
    back = by_name['back']
    assert back.offset_m == pytest.approx(5.0, abs=1e-3) and abs(back.drift) < 1e-5
    columns, rows = run_query(store.path, 'SELECT run_id, aligned_to, align_offset_m, '
                              'align_residual_m FROM runs ORDER BY run_id')
    assert all(r[1].startswith('pass_a') for r in rows)
    assert [round(r[2], 1) for r in rows] == [5.0, 0.0, 12.5]
