"""Shared fixtures: the default vehicle files, their models, simulated runs."""
from dataclasses import replace
from pathlib import Path

import pytest

from train_rough_ros.model import linear as mdl
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.model.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ROOT / 'config' / 'vehicles'
LENGTH_M = 500.0      # shortened scenarios for the quick end-to-end tests


def pytest_configure(config):
    """Register the ``slow`` marker (``make test-fast`` leaves those tests out)."""
    config.addinivalue_line('markers', 'slow: long (end-to-end runs, DDS, CLI subprocesses); '
                            'left out of make test-fast')


@pytest.fixture(scope='session')
def coach():
    """Load the Manchester coach with eight sensors."""
    return load_vehicle(VEHICLES / 'manchester_coach.yaml')


@pytest.fixture(scope='session')
def full(coach):
    """Build its full linear model."""
    return mdl.full_model(coach)


@pytest.fixture(scope='session')
def reduced(full):
    """Build its substructure-reduced model."""
    return mdl.reduced_model(full)


def params_for(name, params):
    """``params`` with the filter told the track, as a user would, if the scenario has one."""
    return replace(params, track='ballasted') if load_scenario(name).track else params


@pytest.fixture(scope='session')
def runs(tmp_path_factory):
    """Simulate each scenario once per session; returns a getter of (bag, vehicle)."""
    cache = {}

    def get(name, length_m=LENGTH_M, **changes):
        key = (name, length_m, tuple(sorted(changes.items())))
        if key not in cache:
            scenario = load_scenario(name)
            scenario = replace(scenario, length_m=length_m,
                               defects=tuple(d for d in scenario.defects
                                             if d.chainage_m < length_m - 30), **changes)
            result = simulate(scenario)
            bag = tmp_path_factory.mktemp(name) / 'bag'
            write_simulation(result, bag)
            cache[key] = (bag, result.vehicle)
        return cache[key]
    return get


STIFF_ZONE_M = (250.0, 300.0)


@pytest.fixture(scope='session')
def stiff_zone_calibrated(runs, tmp_path_factory):
    """Process a 450 m ballasted line with a 50 m stiff zone with ``calibration: auto``.

    The zone: pad x3, ballast x4 at ``STIFF_ZONE_M``. Returns ``(bag, vehicle, summary,
    out_dir)``.
    """
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import params_from_dict
    from train_rough_ros.sim.track_line import TrackVariation, Zone
    variation = TrackVariation(zones=(Zone(*STIFF_ZONE_M, pad_factor=3.0, ballast_factor=4.0,
                                           transition_m=5.0),))
    bag, vehicle = runs('no_defects', length_m=450.0, track=mdl.Track(),
                        track_variation=variation)
    out = tmp_path_factory.mktemp('stiff_zone') / 'out'
    summary = process_bag(bag, vehicle, out, params_from_dict({'calibration': 'auto'}),
                          figure=False)
    return bag, vehicle, summary, out
