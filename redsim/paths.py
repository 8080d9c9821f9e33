"""Where assets, task specs and data live: the one place that knows paths.

Two layouts are supported:

* a source checkout or editable install: ``<repo>/assets`` and ``<repo>/tasks``
  next to the ``redsim`` package;
* a wheel (``pip install .``): the same folders shipped inside the package as
  ``redsim/_data/assets`` and ``redsim/_data/tasks``.

Environment variables override both: ``REDSIM_ASSETS``, ``REDSIM_TASKS`` and
``REDSIM_DATA`` (large generated data; default ``~/.cache/redsim``).
"""

from __future__ import annotations

import os
from pathlib import Path

from redsim.errors import AssetError

PACKAGE_DIR = Path(__file__).resolve().parent
_INSTALLED_DATA = PACKAGE_DIR / "_data"
_SOURCE_ROOT = PACKAGE_DIR.parent


def _locate(name: str, env_var: str) -> Path:
    override = os.environ.get(env_var)
    if override:
        path = Path(override).expanduser().resolve()
        if not path.is_dir():
            raise AssetError(f"{env_var}={override!r} is not a directory")
        return path
    for candidate in (_INSTALLED_DATA / name, _SOURCE_ROOT / name):
        if candidate.is_dir():
            return candidate
    raise AssetError(
        f"cannot find the '{name}' folder: looked in {_INSTALLED_DATA / name} (wheel) and "
        f"{_SOURCE_ROOT / name} (source checkout); set {env_var} to its location"
    )


def assets_dir() -> Path:
    """The ``assets/`` folder (robot MJCF, objects)."""
    return _locate("assets", "REDSIM_ASSETS")


def tasks_dir() -> Path:
    """The ``tasks/`` folder (benchmark task specs)."""
    return _locate("tasks", "REDSIM_TASKS")


def robot_dir() -> Path:
    """``assets/ur5e``: ur5e.xml, the arm alone."""
    return assets_dir() / "ur5e"


def gripper_dir() -> Path:
    """``assets/gripper_2f85``: gripper.xml, the 2F-85-style gripper with the wrist camera."""
    return assets_dir() / "gripper_2f85"


def world_dir() -> Path:
    """``assets/world``: world.xml (table, turntable, lights, dataset camera) and scene.xml
    (the world with the robot mounted, for viewers)."""
    return assets_dir() / "world"


def objects_dir() -> Path:
    """``assets/objects``: one folder per object class and ``catalog.json``."""
    return assets_dir() / "objects"


def data_dir() -> Path:
    """Root for large generated data (datasets, caches). Not created here."""
    override = os.environ.get("REDSIM_DATA")
    if override:
        return Path(override).expanduser().resolve()
    return Path.home() / ".cache" / "redsim"


def repo_root() -> Path | None:
    """The source checkout root, or None for a wheel install."""
    root = _SOURCE_ROOT
    return root if (root / "pyproject.toml").is_file() else None
