"""Wheels through the whole chain (issue #16): simulate out-of-round wheels, process, score.

The simulator's wheels (tread roughness, random polygons, w2_left's order-18 polygon, radii
460 +- 1 mm) on 450 m of ``config/scenarios/wheels.yaml``; the filter is told nothing of
them. With the separation the rail's bands must be closer to the rail truth than without,
the circumference found within 0.2 %, and the polygon found on the wheel that has it.
"""
from dataclasses import replace

import pytest

from train_rough_ros.analysis.wheels_csv import read_wheels_csv
from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import EstimatorParams
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def processed(tmp_path_factory):
    scenario = load_scenario('wheels')
    scenario = replace(scenario, length_m=450.0,
                       defects=tuple(d for d in scenario.defects if d.chainage_m < 430.0))
    root = tmp_path_factory.mktemp('wheels')
    write_simulation(simulate(scenario), root / 'bag')
    vehicle = load_vehicle(scenario.vehicle_path())
    out = {}
    for separation in (False, True):
        out[separation] = (process_bag(root / 'bag', vehicle, root / f'out_{separation}',
                                       EstimatorParams(wheel_separation=separation),
                                       figure=False), root / f'out_{separation}')
    out['bag'] = root / 'bag'
    return out


def _worst_band_db(summary) -> float:
    return max(summary['accuracy'][rail]['max_abs_level_error_db']
               for rail in summary['accuracy'])


def test_separation_brings_the_rail_bands_to_the_rail_truth(processed):
    off, on = _worst_band_db(processed[False][0]), _worst_band_db(processed[True][0])
    assert on < 2.0 and on < off - 0.5, (off, on)
    fa = [processed[s][0]['defect_accuracy']['false_alarms'] for s in (False, True)]
    assert fa[1] <= max(fa[0], 1), fa


def test_each_wheels_circumference_and_the_polygon_are_found(processed):
    summary, out_dir = processed[True]
    accuracy = summary['wheel_accuracy']['wheels']
    assert len(accuracy) == 8
    assert all(abs(w['circumference_error_pct']) < 0.2 for w in accuracy.values()), accuracy
    assert accuracy['w2_left']['polygon_order'] == 18
    rows = {row['name']: row for row in read_wheels_csv(out_dir / 'wheels.csv')}
    assert rows['w2_left']['polygon_found'] == 1 and rows['w2_left']['detected'] == 1
    # Within 3 dB of the truth in the middle bands the data resolve (50 .. 16 cm).
    middle = ('L_50cm_db', 'L_40cm_db', 'L_31.5cm_db', 'L_25cm_db', 'L_20cm_db', 'L_16cm_db')
    errors = [abs(e) for w in accuracy.values() for band, e in w['band_error_db'].items()
              if band in middle]
    assert errors and max(errors) < 3.0, max(errors)
    assert summary['wheel_accuracy']['false_flats'] == 0


def test_without_separation_there_is_no_wheel_output(processed):
    summary, out_dir = processed[False]
    assert not (out_dir / 'wheels.csv').exists() and summary['wheels'] == {}


def test_the_live_path_finds_the_same_wheels(processed):
    """The node's pipeline (in process, no DDS): the same circumference and polygon."""
    from train_rough_ros.io.mcap_stream import BagStream
    from train_rough_ros.pipeline.offline import live_bins
    vehicle = load_vehicle(load_scenario('wheels').vehicle_path())
    live = live_bins(BagStream(processed['bag']), vehicle, EstimatorParams(), 1000.0, 20.0)
    conditions = {w: (e, c) for w, e, c in live['wheels']}
    assert len(conditions) == 8 and all(e.detected for e, _ in conditions.values())
    rows = {int(r['wheel']): r for r in read_wheels_csv(processed[True][1] / 'wheels.csv')}
    for wheel, (_, condition) in conditions.items():
        assert condition.circumference_m == pytest.approx(rows[wheel]['circumference_m'],
                                                          rel=2e-4)
    assert conditions[2][1].polygon_order == 18 and conditions[2][1].polygon_found
    assert live['wheel_flats'] == []
