"""Write a simulated run as a bag with its truth (``BAG_DIR/truth/``, see INTERFACES.md).

With a scenario's ``wheels:`` the truth adds ``wheels.csv``, ``wheel_profiles.csv`` and
``wheel_flats.csv`` (:mod:`.wheels`; read back by :func:`.wheels.read_wheel_truth`); the rail
files stay the rail's alone.
"""
from pathlib import Path
import shutil
from typing import Callable, Optional

import numpy as np

from ..io import cdr
from ..io.bag import IMU_TYPE, ODOM_TYPE, TopicData, imu_topic, write_bag
from ..io.sensor_description import SensorDescription
from ..io.yamlio import dump_yaml
from .simulate import anti_alias_delay_s, SimulationResult


def _write_profile_csv(path: Path, x_m: np.ndarray, left_m: np.ndarray, right_m: np.ndarray):
    table = np.column_stack([x_m, left_m, right_m])
    np.savetxt(path, table, delimiter=',', fmt=['%.4f', '%.4e', '%.4e'],
               header='chainage_m,left_m,right_m', comments='')


TRACK_DX_M = 0.01        # truth/track.csv grid: 60 points per 0.6 m sleeper bay, ~3.5 MB per km


def _write_track_csv(path: Path, result: SimulationResult) -> None:
    """Write the support stiffness along the line (``track_line``) on a 1 cm grid."""
    rails, line = result.rails, result.track_line
    x = rails.x_m[::max(1, int(round(TRACK_DX_M / rails.dx_m)))]
    table = np.column_stack([x, line.pad_stiffness_n_per_m(x), line.ballast_stiffness_n_per_m(x)])
    np.savetxt(path, table, delimiter=',', fmt=['%.4f', '%.6e', '%.6e'],
               header='chainage_m,pad_stiffness_n_per_m,ballast_stiffness_n_per_m', comments='')


def _write_wheel_truth(truth: Path, result: SimulationResult) -> None:
    """Write the wheels as simulated: one row each, their profiles (long format), flats."""
    with open(truth / 'wheels.csv', 'w', encoding='utf-8') as stream:
        stream.write('wheel,rail,radius_m,circumference_m,dominant_order,dominant_amplitude_m,'
                     'flats\n')
        for wheel in result.wheels:
            order, amplitude = wheel.dominant_order()
            stream.write(f'{wheel.wheel},{wheel.rail},{wheel.radius_m:.7f},'
                         f'{wheel.circumference_m:.7f},{order},{amplitude:.4e},'
                         f'{len(wheel.flats)}\n')
    table = np.vstack([np.column_stack([np.full(len(w.s_m), w.wheel), w.s_m, w.profile_m,
                                        w.contact_m]) for w in result.wheels])
    np.savetxt(truth / 'wheel_profiles.csv', table, delimiter=',',
               fmt=['%d', '%.6f', '%.4e', '%.4e'], header='wheel,s_m,profile_m,contact_m',
               comments='')
    with open(truth / 'wheel_flats.csv', 'w', encoding='utf-8') as stream:
        stream.write('wheel,rail,s_m,length_m,depth_m,first_strike_chainage_m\n')
        for wheel in result.wheels:
            for flat in wheel.flats:
                stream.write(f'{wheel.wheel},{wheel.rail},{flat.s_m:.6f},{flat.length_m:.4f},'
                             f'{flat.depth_m:.4e},{wheel.first_strike_chainage_m(flat):.4f}\n')


def sensor_description(result: SimulationResult) -> SensorDescription:
    """Describe the simulated sensors as a recording does (delay, noise, filter)."""
    sensors = result.scenario.sensors
    return SensorDescription(
        delay_s=round(anti_alias_delay_s(result.scenario), 9),
        anti_alias_cutoff_hz=float(sensors.cutoff_hz),
        noise_variance_mps2_sq=float(result.noise_variance_mps2_sq),
        anti_alias=f'Butterworth order {sensors.aa_order} at {sensors.cutoff_hz:g} Hz',
        source='simulator')


def write_simulation(result: SimulationResult, bag_dir,
                     progress: Optional[Callable[[float], None]] = None) -> Path:
    """Write ``result`` to the new bag directory ``bag_dir`` (refuses to overwrite a bag)."""
    bag_dir = Path(bag_dir)
    if (bag_dir / 'metadata.yaml').exists():
        from ..errors import UserError
        raise UserError(f'{bag_dir}: a bag is already there; remove it or choose another --out')
    scenario = result.scenario
    t0_ns = int(round(scenario.start_time_unix_s * 1e9))
    imu_ns = t0_ns + np.round(result.imu_time_s * 1e9).astype(np.int64)
    topics = [TopicData(imu_topic(name), IMU_TYPE, imu_ns,
                        cdr.encode_imu(imu_ns, result.accel_mps2[:, i], name,
                                       result.noise_variance_mps2_sq))
              for i, name in enumerate(result.sensor_names)]
    odom_ns = t0_ns + np.round(result.odom_time_s * 1e9).astype(np.int64)
    topics.append(TopicData('/odom', ODOM_TYPE, odom_ns, cdr.encode_odometry(
        odom_ns, result.odom_distance_m, result.odom_speed_mps)))
    tmp = bag_dir.with_name(bag_dir.name + '.partial')
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        write_bag(tmp / bag_dir.name, topics, progress,
                  custom_data=sensor_description(result).to_custom_data())
        _write_truth(result, tmp / bag_dir.name / 'truth')
        if bag_dir.exists():
            bag_dir.rmdir()  # an empty folder the user made for it; anything else is refused
        (tmp / bag_dir.name).rename(bag_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return bag_dir


def _write_truth(result: SimulationResult, truth: Path) -> None:
    truth.mkdir(parents=True)
    rails = result.rails
    step = max(1, int(round(result.scenario.truth_dx_m / rails.dx_m)))
    x = rails.x_m[::step]
    _write_profile_csv(truth / 'roughness.csv', x, rails.rail_m[0, ::step],
                       rails.rail_m[1, ::step])
    _write_profile_csv(truth / 'contact_roughness.csv', x, rails.contact_m[0, ::step],
                       rails.contact_m[1, ::step])
    with open(truth / 'defects.csv', 'w', encoding='utf-8') as stream:
        stream.write('chainage_m,rail,kind,depth_m,length_m\n')
        for d in rails.defects:
            stream.write(f'{d.chainage_m:.4f},{d.rail},{d.kind},{d.depth_m:.4e},'
                         f'{d.length_m:.4f}\n')
    with open(truth / 'contact_loss.csv', 'w', encoding='utf-8') as stream:
        # Where the nonlinear contact opened: the filter's linear contact does not hold there.
        stream.write('wheel,start_chainage_m,end_chainage_m\n')
        for wheel, start_m, end_m in result.contact_loss_intervals:
            stream.write(f'{wheel},{start_m:.4f},{end_m:.4f}\n')
    if result.track_line is not None:
        _write_track_csv(truth / 'track.csv', result)
    if result.wheels is not None:
        _write_wheel_truth(truth, result)
    shutil.copyfile(result.vehicle.source, truth / 'vehicle.yaml')
    scenario = result.scenario.to_dict()
    scenario['run'] = result.summary()
    scenario['run']['sensor_bias_mps2'] = [round(float(b), 6) for b in result.bias_mps2]
    scenario['run']['contact_loss_per_wheel'] = [float(f) for f in
                                                 result.contact_loss_per_wheel]
    dump_yaml(scenario, truth / 'scenario.yaml')
