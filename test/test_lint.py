"""ROS 2 style lint: flake8 at 99 columns and pep257 docstrings, as ament_flake8/ament_pep257."""
import subprocess
import sys

from conftest import ROOT

TARGETS = ['train_rough_ros', 'test', 'scripts', 'setup.py', 'launch']


def _existing():
    return [t for t in TARGETS if (ROOT / t).exists()]


def test_flake8():
    out = subprocess.run([sys.executable, '-m', 'flake8', *_existing()], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_pep257():
    out = subprocess.run([sys.executable, '-m', 'pydocstyle', *_existing()], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
