"""Shared fixtures: the default vehicle files and their models."""
from pathlib import Path

import pytest

from train_rough_ros import model as mdl
from train_rough_ros.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ROOT / 'config' / 'vehicles'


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
