"""A plain (non-editable) wheel ships assets/ and tasks/ and finds them."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from redsim import paths

ROOT = paths.repo_root()


@pytest.mark.skipif(ROOT is None, reason="needs the source checkout")
def test_wheel_carries_assets_and_finds_them(tmp_path: Path) -> None:
    """`pip wheel .` packs assets/ and tasks/ under redsim/_data; an unpacked wheel resolves paths there."""
    assert ROOT is not None
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = tmp_path.glob("redsim-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in (
        "redsim/_data/assets/world/world.xml",
        "redsim/_data/assets/world/scene.xml",
        "redsim/_data/assets/ur5e/ur5e.xml",
        "redsim/_data/assets/gripper_2f85/gripper.xml",
        "redsim/_data/assets/objects/catalog.json",
        "redsim/py.typed",
    ):
        assert required in names, required
    assert any(n.startswith("redsim/_data/tasks/") for n in names)
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {k: v for k, v in os.environ.items() if not k.startswith("REDSIM_")}
    env["PYTHONPATH"] = str(site)
    code = (
        "import redsim.paths as p, redsim.assets.catalog as c; "
        "print(p.assets_dir()); print(p.tasks_dir()); print(len(c.load_catalog()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert out.returncode == 0, out.stderr
    assets, tasks, count = out.stdout.split()
    assert Path(assets) == site / "redsim" / "_data" / "assets"
    assert Path(tasks) == site / "redsim" / "_data" / "tasks"
    assert int(count) == 17


def test_env_override_and_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """REDSIM_ASSETS moves the assets; a wrong value raises an AssetError naming it."""
    monkeypatch.setenv("REDSIM_ASSETS", str(tmp_path))
    assert paths.assets_dir() == tmp_path.resolve()
    monkeypatch.setenv("REDSIM_ASSETS", str(tmp_path / "nope"))
    from redsim.errors import AssetError

    with pytest.raises(AssetError, match="REDSIM_ASSETS"):
        paths.assets_dir()
