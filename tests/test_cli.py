"""The redsim console script, run as a user would (a real subprocess)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run(
        [sys.executable, "-m", "redsim.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


def test_help_lists_the_commands() -> None:
    """`redsim --help` lists the foundation verbs."""
    out = run_cli("--help")
    assert out.returncode == 0
    for verb in ("assets", "scene", "render", "demo"):
        assert verb in out.stdout


def test_scene_sample_then_render(tmp_path: Path) -> None:
    """`scene sample` writes a scene JSON and `render` writes a 4-panel PNG of it."""
    scene_path = tmp_path / "scene.json"
    out = run_cli("scene", "sample", "--seed", "3", "--out", str(scene_path))
    assert out.returncode == 0, out.stderr
    data = json.loads(scene_path.read_text())
    assert 3 <= len(data["objects"]) <= 8
    png = tmp_path / "view.png"
    out = run_cli(
        "render",
        "--scene",
        str(scene_path),
        "--elevation",
        "40",
        "--azimuth",
        "120",
        "--resolution",
        "120x160",
        "--out",
        str(png),
    )
    assert out.returncode == 0, out.stderr
    img = cv2.imread(str(png))
    assert img.shape == (120, 4 * 160, 3)
    assert img[:, :160].std() > 5  # the RGB panel is not blank


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("render", "--seed", "1", "--elevation", "95"), "elevation"),
        (("render", "--scene", "does_not_exist.json"), "does_not_exist.json"),
        (("render", "--seed", "1", "--resolution", "100x100"), "3:4"),
        (("scene", "sample", "--seed", "1", "--objects", "cola,teapot"), "valid:"),
    ],
)
def test_bad_input_is_one_clear_line(args: tuple[str, ...], message: str, tmp_path: Path) -> None:
    """Bad input exits with status 2 and one 'redsim: error:' line that says what is wrong."""
    out = (
        run_cli(*args, "--out", str(tmp_path / "x.png"))
        if args[0] == "render"
        else run_cli(*args, "--out", str(tmp_path / "x.json"))
    )
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("redsim: error:") and message in lines[0], (
        out.stderr
    )
