"""train_rough_ros: rail roughness from axle-box accelerations with a Dual Kalman Filter.

The core (``vehicle``, ``model``, ``discretize``, ``dkf``, ``profile``, ``sim``) needs only
numpy, scipy and PyYAML; the ROS layer lives in ``train_rough_ros.ros``.
"""

__version__ = '0.1.0'
