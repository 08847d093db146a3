"""Where the installed configuration files are (source tree, pip install or colcon)."""
from pathlib import Path
import sys

PACKAGE = 'train_rough_ros'


def share_dir() -> Path:
    """Return the folder holding ``config/`` (and ``launch/``) for this installation."""
    source_tree = Path(__file__).resolve().parents[1]
    if (source_tree / 'config' / 'vehicles').is_dir():
        return source_tree
    candidates = [Path(sys.prefix) / 'share' / PACKAGE]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    for candidate in candidates:
        if (candidate / 'config').is_dir():
            return candidate
    return source_tree


def config_path(*parts: str) -> Path:
    """Return a path inside the installed ``config/`` folder."""
    return share_dir().joinpath('config', *parts)


def default_vehicle_path() -> Path:
    """Return the default vehicle file (the Manchester benchmark coach)."""
    return config_path('vehicles', 'manchester_coach.yaml')
