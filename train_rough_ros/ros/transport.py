"""The DDS transport profile that the node, replay and record start with.

Fast DDS's default shared-memory transport (0.5 MB segment per participant, 512-message port
queue) loses best-effort samples whenever a reader's receive thread is held up for a few tens
of milliseconds at 8 x 1 kHz: a 60 s benchmark lost 0.07-2.4 % of the Imu samples. The packaged
``config/fastdds.xml`` gives the participant an 8 MB segment and an 8192-message port queue
(about one second of all sensors); with it the same benchmark lost none (README). A profile
the user chose (``FASTRTPS_DEFAULT_PROFILES_FILE`` / ``FASTDDS_DEFAULT_PROFILES_FILE``) or
another RMW is left alone.
"""
import os
from pathlib import Path
from typing import Optional

from ..paths import config_path

PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def use_packaged_profile() -> Optional[Path]:
    """Point Fast DDS at ``config/fastdds.xml`` before ``rclpy.init``; returns it, or None.

    None when the RMW is not Fast DDS or the user set a profile file of their own.
    """
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    if any(os.environ.get(name) for name in PROFILE_VARIABLES):
        return None
    path = config_path('fastdds.xml')
    if not path.is_file():
        return None
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(path)
    return path
