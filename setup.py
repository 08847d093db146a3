"""ament_python set-up of train_rough_ros (installs with pip or colcon)."""
from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'train_rough_ros'


def _tree(folder):
    """Return data_files entries that install ``folder`` under share/<package>/."""
    entries = []
    for root, _dirs, files in os.walk(folder):
        paths = [os.path.join(root, f) for f in files if not f.startswith('.')]
        if paths:
            entries.append((os.path.join('share', PACKAGE, root), paths))
    return entries


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ] + _tree('config'),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='train_rough_ros developers',
    maintainer_email='dev@train-rough-ros.invalid',
    description='Rail roughness from axle-box accelerations with a Dual Kalman Filter.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'train-rough = train_rough_ros.app.cli:console_main',
            'roughness_node = train_rough_ros.ros.node:main',
        ],
    },
)
