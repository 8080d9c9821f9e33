"""Declutter rounds: the protocol's rules, determinism, the command and its resume."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from redsim.benchmark.declutter import run_declutter, summarize
from redsim.cli import main
from redsim.episode.declutter import DeclutterConfig, round_scene, run_round
from redsim.episode.tasks import TaskSpecError, load_task
from redsim.errors import InvalidValueError

TASK = """
name = "declutter_tiny"
description = "two lying objects per round"
[scenes]
seed = 31
count = 10
objects = ["cube", "cola", "tape", "box"]
num_objects = [2, 2]
layout = "pile"
"""


def test_a_round_follows_the_rules_and_repeats(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TASK)
    out = tmp_path / "run"
    assert main(["declutter", "--task", str(spec), "--planner", "oracle", "--seeds", "1",
                 "--rounds", "1", "--workers", "1", "--out", str(out), "--quiet"]) == 0  # fmt: skip
    rec = json.loads((out / "rounds.jsonl").read_text().splitlines()[0])
    assert rec["placed"] == 2 and 1 <= len(rec["attempts"]) <= 2 + 2
    assert rec["removed"] == rec["successes"] <= len(rec["attempts"])
    assert rec["end"] in ("cleared", "no_grasp", "consecutive_failures")
    if rec["end"] == "cleared":
        assert rec["removed"] + sum(len(a["fell_off"]) for a in rec["attempts"]) == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rows"][0]["planner"] == "oracle" and summary["rows"][0]["rounds"] == 1
    # the same round again, directly: the same record
    config = DeclutterConfig.from_task(load_task(str(spec)))
    again = run_round(config, "oracle", 0, 0)
    assert {k: v for k, v in again.items()} == {
        k: v for k, v in rec.items() if k not in ("key", "task")
    }
    # a resume runs nothing more
    before = (out / "rounds.jsonl").read_text()
    run_declutter(str(spec), ("oracle",), 1, 1, out, progress=False)
    assert (out / "rounds.jsonl").read_text() == before


def test_layouts_and_bad_specs() -> None:
    packed = round_scene(DeclutterConfig.from_task(load_task("declutter_packed")), 0)
    assert len(packed.objects) == 5
    with pytest.raises(InvalidValueError, match="fixed number"):
        DeclutterConfig.from_task(load_task("red_clutter"))
    with pytest.raises(InvalidValueError, match="layout"):
        DeclutterConfig(layout="drop")
    with pytest.raises(TaskSpecError, match="layout"):
        from redsim.episode.tasks import parse_task

        parse_task({"name": "x", "scenes": {"layout": "heap"}}, "spec.toml")
    assert summarize([])["rows"] == []
