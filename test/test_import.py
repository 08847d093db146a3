"""``train-rough import``: campaign files back into the simulator's bag, and its one-line errors.

A short simulated run (70 m at 20 m/s) is exported by ``simulate --export`` in every format
at 2 kHz and at 5 kHz; importing each gives the simulator's own samples and odometry (to float
rounding) and the same roughness from ``process``. Hand-made files cover what the export does
not: several files with a gap, no time column, derived speed or distance, NaN cells, sign and
scale, the other layouts of .mat and HDF5, and every bad-mapping case.
"""
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, VEHICLES
from train_rough_ros.app import campaign_files
from train_rough_ros.app.campaign_import import import_campaign
from train_rough_ros.app.campaign_mapping import load_mapping, STANDARD_GRAVITY_MPS2
from train_rough_ros.app.cli import main
from train_rough_ros.errors import UserError
from train_rough_ros.io.bag import read_bag
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.sim.campaign import EXPORT_FORMATS, export_campaign, parse_formats
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import scenario_from_dict
from train_rough_ros.sim.simulate import simulate

RATES_HZ = (2000.0, 5000.0)


def _scenario(rate_hz: float):
    return scenario_from_dict({
        'name': f'import_{rate_hz:g}', 'vehicle': 'manchester_coach.yaml', 'length_m': 70.0,
        'speed': {'kind': 'constant', 'speed_mps': 20.0}, 'run_in_m': 10.0,
        'defects': [{'chainage_m': 40.0, 'rail': 'left', 'kind': 'weld', 'depth_m': 3e-4,
                     'length_m': 0.6}],
        'sensors': {'rate_hz': rate_hz}, 'truth_dx_m': 0.005})


@pytest.fixture(scope='module', params=RATES_HZ, ids=lambda r: f'{r:g}Hz')
def campaign(request, tmp_path_factory):
    """A simulated bag with its campaign export (all formats) and the run's result."""
    result = simulate(_scenario(request.param))
    folder = tmp_path_factory.mktemp(f'campaign_{request.param:g}')
    bag = folder / 'sim'
    write_simulation(result, bag)
    files = export_campaign(result, bag, EXPORT_FORMATS)
    split = export_campaign(result, folder / 'split', ['csv'], file_duration_s=1.3)['csv']
    return {'result': result, 'bag': bag, 'files': files, 'split': split, 'folder': folder,
            'mapping': bag / 'campaign' / 'mapping.yaml', 'reference': read_bag(bag)}


def _import(files, mapping, out, vehicle=None):
    vehicle = vehicle or load_vehicle(VEHICLES / 'manchester_coach.yaml')
    return import_campaign(files, mapping, vehicle, out)


def _assert_same_samples(got, ref):
    assert set(got.imu) == set(ref.imu)
    for topic, series in ref.imu.items():
        mine = got.imu[topic]
        assert np.array_equal(mine.stamp_ns, series.stamp_ns), topic
        np.testing.assert_allclose(mine.accel_z_mps2, series.accel_z_mps2, rtol=1e-9,
                                   atol=1e-11)
        assert mine.variance_mps2_sq == pytest.approx(series.variance_mps2_sq, rel=1e-12)
        assert mine.frame_id == series.frame_id
    assert np.array_equal(got.odom.stamp_ns, ref.odom.stamp_ns)
    np.testing.assert_allclose(got.odom.distance_m, ref.odom.distance_m, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.odom.speed_mps, ref.odom.speed_mps, rtol=1e-12)


@pytest.mark.parametrize('fmt', EXPORT_FORMATS + ('csv_split',))
def test_import_gives_the_simulators_samples(campaign, fmt, tmp_path):
    files = campaign['split'] if fmt == 'csv_split' else campaign['files'][fmt]
    summary = _import(files, campaign['mapping'], tmp_path / 'bag')
    _assert_same_samples(read_bag(tmp_path / 'bag'), campaign['reference'])
    assert summary['gaps']['count'] == 0 and len(summary['files']) == len(files)
    assert summary['sampling_rate_hz'] == pytest.approx(campaign['result'].scenario.sensors
                                                        .rate_hz)
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information']['custom_data']
    sim = yaml.safe_load((campaign['bag'] / 'metadata.yaml').read_text())
    sim_custom = sim['rosbag2_bagfile_information']['custom_data']
    key = 'train_rough_ros.sensor.'
    assert custom[key + 'delay_s'] == sim_custom[key + 'delay_s']
    cutoff = key + 'anti_alias_cutoff_hz'
    assert float(custom[cutoff]) == float(sim_custom[cutoff])
    assert custom[key + 'anti_alias'] == sim_custom[key + 'anti_alias']
    assert float(custom[key + 'noise_variance_mps2_sq']) == pytest.approx(
        float(sim_custom[key + 'noise_variance_mps2_sq']), rel=1e-12)
    assert custom[key + 'source'] == str(campaign['mapping'])


def test_process_gives_the_same_roughness(campaign, tmp_path):
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import load_params
    vehicle = load_vehicle(VEHICLES / 'manchester_coach.yaml')
    params = load_params(ROOT / 'config' / 'estimator.yaml')
    bags = {'sim': campaign['bag']}
    for fmt in EXPORT_FORMATS:             # every format, at both rates
        bags[fmt] = tmp_path / f'bag_{fmt}'
        _import(campaign['files'][fmt], campaign['mapping'], bags[fmt])
    tables, summaries = {}, {}
    for name, bag in bags.items():
        summaries[name] = process_bag(bag, vehicle, tmp_path / f'out_{name}', params,
                                      figure=False)
        tables[name] = np.loadtxt(tmp_path / f'out_{name}' / 'roughness.csv', delimiter=',',
                                  skiprows=1)
    assert len(tables['sim']) > 5000
    for name in bags:
        assert tables[name].shape == tables['sim'].shape, name
        assert np.allclose(tables[name], tables['sim'], rtol=1e-9, atol=1e-15), name
        for key in ('delay_s', 'anti_alias_cutoff_hz'):
            assert summaries[name]['sensor'][key]['value'] == \
                summaries['sim']['sensor'][key]['value'], (name, key)
        assert summaries[name]['sensor']['assumed'] == [], name


def test_another_library_reads_the_imported_bag(campaign, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    _import(campaign['files']['hdf5'], campaign['mapping'], tmp_path / 'bag')
    store = get_typestore(Stores.ROS2_JAZZY)
    ref = campaign['reference']
    with Reader(tmp_path / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        first = {}
        for connection, _, raw in reader.messages():
            if connection.topic not in first:
                first[connection.topic] = store.deserialize_cdr(raw, connection.msgtype)
    assert counts['/odom'] == len(ref.odom.stamp_ns)
    for topic, series in ref.imu.items():
        assert counts[topic] == len(series.stamp_ns)
        msg = first[topic]
        assert msg.header.frame_id == topic.split('/')[1]
        assert msg.linear_acceleration.z == pytest.approx(series.accel_z_mps2[0], rel=1e-12)
    assert first['/odom'].twist.twist.linear.x == pytest.approx(ref.odom.speed_mps[0])


# ------------------------------------------------------------------ hand-made files


N_ROWS = 3000
RATE_HZ = 1000.0


def _table(n=N_ROWS, rate_hz=RATE_HZ):
    """A ramp run: speed 10 + 2 t m/s, distance 10 t + t^2 m, two sensors in m/s^2."""
    t = np.arange(n) / rate_hz
    rng = np.random.default_rng(3)
    return {'time_s': t, 'distance_m': 10 * t + t ** 2, 'speed_mps': 10 + 2 * t,
            'acc_a': 9.81 + rng.normal(0, 1, n), 'acc_b': 9.81 + rng.normal(0, 1, n)}


def _write_csv(path: Path, table, rows=slice(None)):
    data = np.column_stack([v[rows] for v in table.values()])
    np.savetxt(path, data, fmt='%.17g', delimiter=',', header=','.join(table), comments='')
    return path


def _mapping(tmp_path: Path, name='m.yaml', **changes):
    data = {'time': {'column': 'time_s', 'unit': 's'},
            'distance': {'column': 'distance_m', 'unit': 'm'},
            'speed': {'column': 'speed_mps', 'unit': 'm/s'},
            'gravity_included': True,
            'sensors': [{'column': 'acc_a', 'wheelset': 1, 'side': 'left', 'unit': 'm/s2'},
                        {'column': 'acc_b', 'wheelset': 1, 'side': 'right', 'unit': 'm/s2'}]}
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _imu(bag, name):
    return read_bag(bag).imu[f'/{name}/imu/data_raw']


def test_several_files_with_a_gap_keep_it(tmp_path):
    table = _table()
    first = _write_csv(tmp_path / 'a.csv', table, slice(0, 1000))
    second = _write_csv(tmp_path / 'b.csv', table, slice(1500, None))    # 0.5 s missing
    summary = _import([first, second], _mapping(tmp_path), tmp_path / 'bag')
    imu = _imu(tmp_path / 'bag', 'axlebox_1_left')
    expected = np.round(np.r_[table['time_s'][:1000], table['time_s'][1500:]] * 1e9)
    assert np.array_equal(imu.stamp_ns, expected.astype(np.int64))
    assert np.array_equal(imu.accel_z_mps2, np.r_[table['acc_a'][:1000], table['acc_a'][1500:]])
    assert summary['gaps'] == {'count': 1, 'total_s': pytest.approx(0.5),
                               'longest_s': pytest.approx(0.5)}
    odom = read_bag(tmp_path / 'bag').odom
    # every 10th row of the run (files counted as one table): rows 0, 10, ..., 990, 1000, ...
    rows = np.r_[np.arange(0, 1000), np.arange(1500, N_ROWS)][::10]
    assert np.array_equal(odom.distance_m, table['distance_m'][rows])


def test_sampling_rate_instead_of_a_time_column(tmp_path):
    table = _table()
    del table['time_s']
    files = [_write_csv(tmp_path / 'a.csv', table, slice(0, 1234)),
             _write_csv(tmp_path / 'b.csv', table, slice(1234, None))]
    mapping = _mapping(tmp_path, time=None, sampling_rate_hz=RATE_HZ,
                       start_time_unix_s=1.7e9)
    _import(files, mapping, tmp_path / 'bag')
    imu = _imu(tmp_path / 'bag', 'axlebox_1_right')
    assert np.array_equal(imu.stamp_ns, 1_700_000_000_000_000_000 + np.arange(N_ROWS) * 1_000_000)
    assert np.array_equal(imu.accel_z_mps2, table['acc_b'])


def test_speed_differentiated_and_distance_integrated(tmp_path):
    table = _table()
    path = _write_csv(tmp_path / 'a.csv', table)
    _import([path], _mapping(tmp_path, 'no_speed.yaml', speed=None), tmp_path / 'no_speed')
    odom = read_bag(tmp_path / 'no_speed').odom
    t = (odom.stamp_ns - odom.stamp_ns[0]) * 1e-9
    # Central differences are exact on the quadratic distance; the ends are one-sided.
    np.testing.assert_allclose(odom.speed_mps[1:-1], 10 + 2 * t[1:-1], rtol=1e-9)
    assert odom.speed_mps[0] == pytest.approx(10 + 2 * 0.005, rel=1e-9)
    assert len(odom.stamp_ns) == N_ROWS // 10
    _import([path], _mapping(tmp_path, 'no_distance.yaml', distance=None),
            tmp_path / 'no_distance')
    odom = read_bag(tmp_path / 'no_distance').odom
    t = (odom.stamp_ns - odom.stamp_ns[0]) * 1e-9
    np.testing.assert_allclose(odom.distance_m, 10 * t + t ** 2, atol=1e-9)  # trapezoid: exact


def test_a_csv_cut_mid_row_loses_only_that_row(tmp_path):
    """A logger cut by a power failure: the rows written before the cut are all imported."""
    table = _table()
    text = _write_csv(tmp_path / 'a.csv', table).read_text()
    last = text.rindex('\n', 0, len(text) - 1) + 1           # the last row: 5 fields
    cut = text.index(',', text.index(',', text.index(',', last) + 1) + 1) + 4
    (tmp_path / 'cut.csv').write_text(text[:cut])              # 4 fields, the fourth cut
    summary = _import([tmp_path / 'cut.csv'], _mapping(tmp_path), tmp_path / 'bag')
    whole = text.count('\n') - 2                       # the header and the cut row out
    bag = read_bag(tmp_path / 'bag')
    assert {len(series.stamp_ns) for series in bag.imu.values()} == {whole}
    assert summary['warnings'][-1] == (f"{tmp_path / 'cut.csv'}: the last row is cut short "
                                       '(4 of 5 fields): left out')


def test_nan_cells_are_skipped_and_counted(tmp_path):
    table = _table()
    table['acc_a'][[5, 6, 700]] = np.nan
    table['distance_m'][20] = np.nan                 # a row that carries /odom
    text = _write_csv(tmp_path / 'a.csv', table).read_text().replace('nan', '', 2)
    (tmp_path / 'a.csv').write_text(text)            # two of them empty cells
    summary = _import([tmp_path / 'a.csv'], _mapping(tmp_path), tmp_path / 'bag')
    assert summary['sensors']['axlebox_1_left']['skipped_nan'] == 3
    assert summary['sensors']['axlebox_1_right']['skipped_nan'] == 0
    assert summary['odometry']['skipped_nan'] == 1
    assert len(_imu(tmp_path / 'bag', 'axlebox_1_left').stamp_ns) == N_ROWS - 3
    assert len(read_bag(tmp_path / 'bag').odom.stamp_ns) == N_ROWS // 10 - 1


def test_units_sign_scale_and_gravity(tmp_path):
    table = _table()
    table['acc_a'] = table['acc_a'] / STANDARD_GRAVITY_MPS2 - 1.0    # g, gravity removed
    table['distance_m'] = table['distance_m'] / 1000.0                 # km
    table['speed_mps'] = table['speed_mps'] * 3.6                      # km/h
    table['time_s'] = table['time_s'] * 1000.0                         # ms
    path = _write_csv(tmp_path / 'a.csv', table)
    mapping = _mapping(
        tmp_path, gravity_included=False, time={'column': 'time_s', 'unit': 'ms'},
        distance={'column': 'distance_m', 'unit': 'km'},
        speed={'column': 'speed_mps', 'unit': 'km/h'},
        sensors=[{'column': 'acc_a', 'name': 'axlebox_1_left', 'unit': 'g'},
                 {'column': 'acc_b', 'wheelset': 1, 'side': 'right', 'unit': 'm/s2',
                  'sign': -1, 'scale': 2.0}])
    _import([path], mapping, tmp_path / 'bag')
    ref = _table()
    np.testing.assert_allclose(_imu(tmp_path / 'bag', 'axlebox_1_left').accel_z_mps2,
                               ref['acc_a'], rtol=1e-12)
    # gravity_included: false adds g to every column, sign and scale first
    np.testing.assert_allclose(_imu(tmp_path / 'bag', 'axlebox_1_right').accel_z_mps2,
                               -2.0 * ref['acc_b'] + STANDARD_GRAVITY_MPS2, rtol=1e-12)
    odom = read_bag(tmp_path / 'bag').odom
    np.testing.assert_allclose(odom.distance_m, ref['distance_m'][::10], rtol=1e-12)
    np.testing.assert_allclose(odom.speed_mps, ref['speed_mps'][::10], rtol=1e-12)


def test_distance_restarting_in_each_file(tmp_path):
    table = _table()
    second = {k: v[1500:].copy() for k, v in table.items()}
    second['distance_m'] -= second['distance_m'][0]                # starts again at 0
    files = [_write_csv(tmp_path / 'a.csv', table, slice(0, 1500)),
             _write_csv(tmp_path / 'b.csv', second)]
    with pytest.raises(UserError, match=r'b\.csv: row 1, column .distance_m.: .*'
                                        r'distance_restarts: true'):
        _import(files, _mapping(tmp_path), tmp_path / 'bag')
    assert not (tmp_path / 'bag').exists() and not (tmp_path / 'bag.partial').exists()
    _import(files, _mapping(tmp_path, distance_restarts=True), tmp_path / 'bag')
    odom = read_bag(tmp_path / 'bag').odom
    # bridged at the speed of the seam: within (dv/dt) dt^2 of the written distance
    np.testing.assert_allclose(odom.distance_m, table['distance_m'][::10], atol=1e-5)


def _matlab_and_hdf5_layouts(tmp_path: Path, table):
    import h5py
    from scipy.io import savemat
    files = {}
    files['variables.mat'] = tmp_path / 'variables.mat'        # v5, one variable per column
    savemat(files['variables.mat'], {k: v.reshape(1, -1) for k, v in table.items()})
    files['rows.mat'] = tmp_path / 'rows.mat'                   # v7.3 shapes (n, 1) and (1, n)
    with h5py.File(files['rows.mat'], 'w', userblock_size=512) as out:
        for i, (k, v) in enumerate(table.items()):
            out.create_dataset(k, data=v.reshape(-1, 1) if i % 2 else v.reshape(1, -1))
    with open(files['rows.mat'], 'r+b') as stream:
        stream.write(b'MATLAB 7.3 MAT-file'.ljust(116) + b'\0' * 8 + b'\x00\x02IM')
    files['table.h5'] = tmp_path / 'table.h5'                   # a compound dataset
    records = np.zeros(len(table['time_s']), dtype=[(k, 'f8') for k in table])
    for k, v in table.items():
        records[k] = v
    with h5py.File(files['table.h5'], 'w') as out:
        out.create_dataset('log/table', data=records, chunks=(1000,))
    return files


def test_other_layouts_of_mat_and_hdf5(tmp_path):
    table = _table()
    files = _matlab_and_hdf5_layouts(tmp_path, table)
    for name, path in files.items():
        group = {'table.h5': 'log/table'}.get(name)
        mapping = _mapping(tmp_path, f'{name}.yaml', group=group)
        _import([path], mapping, tmp_path / f'bag_{name}')
        assert np.array_equal(_imu(tmp_path / f'bag_{name}', 'axlebox_1_left').accel_z_mps2,
                              table['acc_a']), name
    with pytest.raises(UserError, match=r"table\.h5: column 'time_s' \(time\.column\) does "
                                        r"not exist; the group '/' \(give one as group:; "
                                        r"groups: log; tables: log/table\) has: no columns"):
        _import([files['table.h5']], _mapping(tmp_path, 'g.yaml'), tmp_path / 'bag_g')


def test_the_example_mapping_is_valid():
    mapping = load_mapping(ROOT / 'config' / 'import' / 'mapping_example.yaml',
                           load_vehicle(VEHICLES / 'manchester_coach.yaml'))
    assert [s.name for s in mapping.sensors] == ['axlebox_1_left', 'axlebox_1_right']
    assert mapping.sensors[1].factor == -STANDARD_GRAVITY_MPS2
    assert mapping.distance.factor == 1000.0 and mapping.time.factor == 1e6
    assert mapping.sensor.delay_s == 0.00052 and not mapping.gravity_included
    assert mapping.warnings          # six sensors of the coach without a column


def test_export_formats_are_checked():
    assert parse_formats('all') == list(EXPORT_FORMATS)
    assert parse_formats('csv, hdf5,csv') == ['csv', 'hdf5']
    with pytest.raises(UserError, match="--export: unknown format 'xlsx'"):
        parse_formats('csv,xlsx')


# ------------------------------------------------------------------ one-line errors


def _error(capsys, files, mapping, out, vehicle=None):
    """Run ``train-rough import``; returns its one error line (exit 2, nothing left)."""
    args = ['import', *map(str, files), '--mapping', str(mapping), '--out', str(out),
            '--quiet'] + (['--vehicle', str(vehicle)] if vehicle else [])
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith('train-rough: error: '), err
    assert not Path(out).exists() and not Path(str(out) + '.partial').exists()
    return err


def test_data_errors_name_file_row_and_column(tmp_path, capsys, monkeypatch):
    table = _table()
    good = _write_csv(tmp_path / 'good.csv', table)
    mapping = _mapping(tmp_path)
    lines = good.read_text().splitlines()
    lines[1235] = lines[1235].replace(lines[1235].split(',')[3], 'abc')   # data row 1235
    (tmp_path / 'cell.csv').write_text('\n'.join(lines) + '\n')
    monkeypatch.setattr(campaign_files, 'CSV_BLOCK_BYTES', 4096)           # many blocks
    err = _error(capsys, [tmp_path / 'cell.csv'], mapping, tmp_path / 'b')
    assert f"{tmp_path / 'cell.csv'}: row 1235, column 'acc_a': not a number: 'abc'" in err
    lines = good.read_text().splitlines()
    lines[500], lines[501] = lines[501], lines[500]                       # rows 500 and 501
    (tmp_path / 'time.csv').write_text('\n'.join(lines) + '\n')
    err = _error(capsys, [tmp_path / 'time.csv'], mapping, tmp_path / 'b')
    assert f"{tmp_path / 'time.csv'}: row 501, column 'time_s': time 0.499" in err
    assert 'is not after' in err
    err = _error(capsys, [good, good], mapping, tmp_path / 'b')           # the same file twice
    assert f"{good}: row 1, column 'time_s': time 0.0 s is not after the last of {good}" in err
    lines = good.read_text().splitlines()
    lines[42] = ','.join(lines[42].split(',')[:3])
    (tmp_path / 'fields.csv').write_text('\n'.join(lines) + '\n')
    err = _error(capsys, [tmp_path / 'fields.csv'], mapping, tmp_path / 'b')
    assert f"{tmp_path / 'fields.csv'}: row 42: 3 fields, the header has 5" in err
    err = _error(capsys, [good], _mapping(tmp_path, sensors=[
        {'column': 'acc_c', 'wheelset': 1, 'side': 'left', 'unit': 'g'}]), tmp_path / 'b')
    assert f"{good}: column 'acc_c' (sensors[0].column) does not exist; the header has: " \
        'time_s, distance_m, speed_mps, acc_a, acc_b' in err


def test_mapping_errors_name_file_and_key(tmp_path, capsys):
    good = _write_csv(tmp_path / 'good.csv', _table())
    cases = {
        'missing rate': (dict(time=None), 'sampling_rate_hz: missing'),
        'both': (dict(sampling_rate_hz=1000.0), 'sampling_rate_hz: give a time column or'),
        'unknown unit': (dict(sensors=[{'column': 'acc_a', 'wheelset': 1, 'side': 'left',
                                        'unit': 'G'}]),
                         "sensors[0].unit: must be 'm/s2' or 'g', got 'G'"),
        'time unit': (dict(time={'column': 'time_s', 'unit': 'sec'}),
                      "time.unit: must be one of 's', 'ms', 'us', 'ns', got 'sec'"),
        'unknown key': (dict(gravity=False), 'gravity: unknown key (allowed: description,'),
        'sensor key': (dict(sensors=[{'column': 'acc_a', 'wheelset': 1, 'side': 'left',
                                      'unit': 'g', 'offset': 1}]),
                       'sensors[0].offset: unknown key'),
        'no odometry': (dict(distance=None, speed=None), 'distance: missing'),
        'sign': (dict(sensors=[{'column': 'acc_a', 'wheelset': 1, 'side': 'left',
                                'unit': 'g', 'sign': 2}]), 'sensors[0].sign: must be 1 or -1'),
        'gravity': (dict(gravity_included=None), 'gravity_included: missing'),
    }
    for name, (changes, expected) in cases.items():
        mapping = _mapping(tmp_path, f'{name.replace(" ", "_")}.yaml', **changes)
        err = _error(capsys, [good], mapping, tmp_path / 'b')
        assert f'{mapping}: {expected}' in err, (name, err)
    four = VEHICLES / 'manchester_coach_4sensors.yaml'
    err = _error(capsys, [good], _mapping(tmp_path), tmp_path / 'b', vehicle=four)
    assert f"{tmp_path / 'm.yaml'}: sensors[1]: the vehicle file {four} has no sensor on " \
        'wheelset 1 right (it has: axlebox_1_left (wheelset 1 left)' in err


def test_files_and_outputs_errors(tmp_path, capsys):
    good = _write_csv(tmp_path / 'good.csv', _table())
    mapping = _mapping(tmp_path)
    err = _error(capsys, [tmp_path / 'none.csv'], mapping, tmp_path / 'b')
    assert f"{tmp_path / 'none.csv'}: file not found" in err
    (tmp_path / 'run.xlsx').write_bytes(b'PK')
    err = _error(capsys, [tmp_path / 'run.xlsx'], mapping, tmp_path / 'b')
    assert "unknown file type '.xlsx'" in err and 'give format: in the mapping' in err
    from scipy.io import savemat
    savemat(tmp_path / 'text.mat', {**_table(), 'acc_a': 'not numbers'})
    err = _error(capsys, [tmp_path / 'text.mat'], mapping, tmp_path / 'b')
    assert f"{tmp_path / 'text.mat'}: column 'acc_a': not numeric (MATLAB class char)" in err
    _import([good], mapping, tmp_path / 'bag')
    assert main(['import', str(good), '--mapping', str(mapping), '--out', str(tmp_path / 'bag'),
                 '--quiet']) == 2
    assert 'a bag is already there' in capsys.readouterr().err
