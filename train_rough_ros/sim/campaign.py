"""A simulated run as a measurement campaign writes it (``simulate --export``), with its mapping.

``BAG_DIR/campaign/`` receives the run in the formats asked for (CSV, MATLAB v5 and v7.3,
HDF5, Parquet) and ``mapping.yaml``, the :mod:`import mapping <train_rough_ros.app.
campaign_mapping>` that turns them back into the bag: ``train-rough import`` of any of them
gives the simulator's own samples to float rounding. The files look like a campaign's, not
like the bag: one row per sensor sample, the time in seconds from the start
(``start_time_unix_s`` in the mapping), the distance in m and the speed in km/h at every row
(the odometry linearly interpolated to the sensor instants), and one column per sensor in g
with gravity removed: ``(a - 9.80665) / 9.80665``, the exact inverse of what the import does
with ``unit: g, gravity_included: false``. With the sensors at a multiple of the odometry
rate, the rows the import keeps for ``/odom`` are the simulator's odometry samples.

Layout: CSV ``run.csv`` (header row, ``%.17g``: every double read back exactly); MATLAB
``run_v5.mat`` and ``run_v73.mat`` (HDF5 inside) and HDF5 ``run.h5``: a struct (group)
``run`` of column vectors; Parquet ``run.parquet``. ``file_duration_s`` splits the run into
files of that length (``run_000.csv``, ``run_001.csv``, ...), one run in sequence, no gap.
"""
import math
from pathlib import Path
import time
from typing import Dict, List, Optional, Sequence

import numpy as np
import yaml

from ..app.campaign_mapping import STANDARD_GRAVITY_MPS2
from ..errors import UserError
from .output import sensor_description
from .simulate import SimulationResult

EXPORT_FORMATS = ('csv', 'mat5', 'mat73', 'hdf5', 'parquet')
_NAMES = {'csv': ('run', '.csv'), 'mat5': ('run', '_v5.mat'), 'mat73': ('run', '_v73.mat'),
          'hdf5': ('run', '.h5'), 'parquet': ('run', '.parquet')}
GROUP = 'run'                            # the struct / HDF5 group holding the columns
KMH_PER_MPS = 3.6


def parse_formats(text: str) -> List[str]:
    """Return the formats of ``--export``: a comma-separated list of them, or ``all``."""
    names = [n.strip() for n in str(text).split(',') if n.strip()]
    if names == ['all']:
        return list(EXPORT_FORMATS)
    unknown = [n for n in names if n not in EXPORT_FORMATS]
    if unknown or not names:
        raise UserError(f"--export: unknown format {(unknown or [text])[0]!r} (known: "
                        f"{', '.join(EXPORT_FORMATS)}, or all)")
    return list(dict.fromkeys(names))


def sensor_column(name: str) -> str:
    """Return the campaign column of a sensor (its unit in the name)."""
    return f'{name}_g'


def campaign_table(result: SimulationResult) -> Dict[str, np.ndarray]:
    """Return the run's columns, in file order: time, distance, speed, one per sensor."""
    t_s = result.imu_time_s
    columns = {
        'time_s': t_s,
        'distance_m': np.interp(t_s, result.odom_time_s, result.odom_distance_m),
        'speed_kmh': np.interp(t_s, result.odom_time_s, result.odom_speed_mps) * KMH_PER_MPS,
    }
    for i, name in enumerate(result.sensor_names):
        columns[sensor_column(name)] = (result.accel_mps2[:, i] - STANDARD_GRAVITY_MPS2) \
            / STANDARD_GRAVITY_MPS2
    return columns


def campaign_mapping(result: SimulationResult) -> dict:
    """Return the import mapping of the exported files (with the sensor description)."""
    scenario, description = result.scenario, sensor_description(result)
    by_name = {s.name: s for s in result.vehicle.sensors}
    return {
        'description': f'{scenario.name}: simulated campaign, {scenario.sensors.rate_hz:g} Hz',
        'group': GROUP,
        'time': {'column': 'time_s', 'unit': 's'},
        'start_time_unix_s': float(scenario.start_time_unix_s),
        'distance': {'column': 'distance_m', 'unit': 'm'},
        'speed': {'column': 'speed_kmh', 'unit': 'km/h'},
        'gravity_included': False,
        # The mapping's allowed range; the simulator's odometry is 100 Hz unless changed.
        'odometry_rate_hz': float(min(max(scenario.odometry.rate_hz, 50.0), 200.0)),
        'sensor': {'delay_s': description.delay_s,
                   'cutoff_hz': description.anti_alias_cutoff_hz,
                   'noise_std_mps2': math.sqrt(description.noise_variance_mps2_sq),
                   'anti_alias': description.anti_alias},
        'sensors': [{'column': sensor_column(name), 'wheelset': by_name[name].wheelset,
                     'side': by_name[name].side, 'unit': 'g'} for name in result.sensor_names],
    }


def _write_csv(path: Path, table: Dict[str, np.ndarray]) -> None:
    np.savetxt(path, np.column_stack(list(table.values())), fmt='%.17g', delimiter=',',
               header=','.join(table), comments='')


def _write_mat5(path: Path, table: Dict[str, np.ndarray]) -> None:
    from scipy.io import savemat
    savemat(str(path), {GROUP: {k: v.reshape(-1, 1) for k, v in table.items()}},
            format='5', long_field_names=True, oned_as='column')


def _mat73_header() -> bytes:
    """Return the 128 bytes MATLAB puts before the HDF5 data of a v7.3 file (0x0200)."""
    text = (f'MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: '
            f'{time.strftime("%a %b %d %H:%M:%S %Y")} HDF5 schema 1.00 .')
    return text.encode('ascii').ljust(116, b' ') + b'\x00' * 8 + b'\x00\x02' + b'IM'


def _write_mat73(path: Path, table: Dict[str, np.ndarray]) -> None:
    import h5py
    with h5py.File(str(path), 'w', userblock_size=512) as out:
        group = out.create_group(GROUP)
        group.attrs['MATLAB_class'] = np.bytes_('struct')
        for name, values in table.items():
            # MATLAB writes a column vector (n, 1) as the HDF5 dataset (1, n).
            ds = group.create_dataset(name, data=values.reshape(1, -1))
            ds.attrs['MATLAB_class'] = np.bytes_('double')
    with open(path, 'r+b') as stream:
        stream.write(_mat73_header())


def _write_hdf5(path: Path, table: Dict[str, np.ndarray]) -> None:
    import h5py
    with h5py.File(str(path), 'w') as out:
        group = out.create_group(GROUP)
        for name, values in table.items():
            group.create_dataset(name, data=values, chunks=(min(len(values), 65536),))


def _write_parquet(path: Path, table: Dict[str, np.ndarray]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    pq.write_table(pa.table(table), str(path), row_group_size=100_000)


_WRITERS = {'csv': _write_csv, 'mat5': _write_mat5, 'mat73': _write_mat73,
            'hdf5': _write_hdf5, 'parquet': _write_parquet}


def export_campaign(result: SimulationResult, bag_dir, formats: Sequence[str],
                    file_duration_s: Optional[float] = None) -> Dict[str, List[Path]]:
    """Write ``BAG_DIR/campaign/``: the run in ``formats`` and ``mapping.yaml``.

    Returns the files written per format (several in sequence with ``file_duration_s``).
    """
    folder = Path(bag_dir) / 'campaign'
    if folder.exists():
        raise UserError(f'{folder}: already exists; remove it or choose another --out')
    folder.mkdir(parents=True)
    table = campaign_table(result)
    n = len(table['time_s'])
    rate_hz = result.scenario.sensors.rate_hz
    per_file = max(1, int(round(file_duration_s * rate_hz))) if file_duration_s else n
    starts = list(range(0, n, per_file))
    written = {}
    for fmt in formats:
        stem, suffix = _NAMES[fmt]
        written[fmt] = []
        for k, start in enumerate(starts):
            part = {name: values[start:start + per_file] for name, values in table.items()}
            path = folder / (f'{stem}{suffix}' if len(starts) == 1 else
                             f'{stem}_{k:03d}{suffix}')
            _WRITERS[fmt](path, part)
            written[fmt].append(path)
    # Flow style for the leaves: one line per column, as a hand-written mapping would be.
    text = yaml.safe_dump(campaign_mapping(result), sort_keys=False, default_flow_style=None,
                          width=99)
    (folder / 'mapping.yaml').write_text(
        '# Import mapping of the simulated campaign files beside it (train-rough simulate '
        '--export):\n# train-rough import FILE... --mapping mapping.yaml --vehicle '
        'truth/vehicle.yaml --out BAG\n' + text, encoding='utf-8')
    return written
