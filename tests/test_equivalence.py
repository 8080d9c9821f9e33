"""Refactors and optimisations must not change outcomes: a small recorded run is replayed.

``tests/data/golden_red_clutter_<cpu>.jsonl`` holds the records of

    redsim bench --task red_clutter --policy initial,oracle-greedy,pointnet-a2c \
        --planner gpd --trials 2 --workers 1 --resolution 120x160

on one kind of CPU, rewritten by ``python tests/test_equivalence.py --regenerate``
whenever a change is meant to alter outcomes (the commit says why; the last: the GPD
classifier retrained on four times the data, issue 11; only the AMD EPYC file could be
rewritten then, so the Intel Xeon file was removed; the AMD EPYC with AVX-512 file
was added at commit 1f8e98a's code, its records the same as the AVX2 file's in every
outcome and different in the last digits). Rerunning the same trials must
give the same records, wall times aside: the same scenes, start views, targets,
visited viewpoints, psi, planner output and physical outcome.

Why per CPU: MuJoCo's and NumPy's floating point follow the vector instructions the
CPU offers, so a settled scene differs in the last digits between, say, an Intel Xeon
with AVX-512 and an AMD EPYC with AVX2, and a grasp on the edge can then go either
way. Records repeat exactly on one machine, not across kinds. Where no golden file
matches this CPU, the test still asserts that a cold run (empty scene cache) and a
warm run (every scene read back from the cache) give the same records.
"""

from __future__ import annotations

import json
import math
import platform
import re
from pathlib import Path
from typing import Any

from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark

DATA = Path(__file__).parent / "data"
FLAGS = ("avx2", "avx512f", "fma")
"""CPU flags that change floating-point results (the golden file's name lists them)."""


def cpu_signature() -> str:
    """``<model>_<flags>`` of this CPU, e.g. ``amd-epyc_avx2-fma``."""
    model, flags = platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == platform.machine():
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    name = re.sub(r"[^a-z0-9]+", "-", model.lower()).strip("-")
    return f"{name}_{'-'.join(f for f in FLAGS if f in flags) or 'none'}"


GOLDEN = DATA / f"golden_red_clutter_{cpu_signature()}.jsonl"
NEW_FIELDS: dict[str, Any] = {"focus_points": 0, "focus_margin": 0.5}
"""Fields added to the records since the golden file was written, with the value that
keeps the old behaviour (the observation settings' focus points: none)."""
WALL_CLOCK = {"timing", "wall_seconds"}


def _stable(value: Any) -> Any:
    """A record without wall-clock fields (everything else must be reproducible)."""
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in WALL_CLOCK}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


def _assert_same(a: Any, b: Any, where: str) -> None:
    if isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, int | float) and isinstance(b, int | float), where
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a} != {b}"
    elif isinstance(a, dict):
        # a field added since the golden file was written may be on one side only (the
        # new records'), with the value that keeps the old behaviour; where both runs
        # are new (no golden file for this CPU), both have it
        assert isinstance(b, dict), f"{where}: {a!r} != {b!r}"
        assert set(a) - set(NEW_FIELDS) == set(b) - set(NEW_FIELDS), f"{where}: {set(a) ^ set(b)}"
        for k in set(a) ^ set(b):
            value = a[k] if k in a else b[k]
            assert value == NEW_FIELDS[k], (
                f"{where}.{k}: {value} (the old behaviour's {NEW_FIELDS[k]})"
            )
        for k in set(a) & set(b):
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: {a} != {b}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


CONFIG = BenchConfig(
    "red_clutter",
    ("initial", "oracle-greedy", "pointnet-a2c"),
    ("oracle",),
    ("gpd",),
    2,
    height=120,
    width=160,
)


def test_recorded_trials_are_reproduced(tmp_path: Path) -> None:
    """The golden run's six red_clutter trials (three policies, gpd, physical execution)
    come out the same, field by field, as when they were recorded: with an empty scene
    cache (everything computed) and again from the filled cache (redsim.cache). Without
    a golden file for this CPU, the warm run must repeat the cold one."""
    golden = None
    if GOLDEN.is_file():
        golden = {r["key"]: _stable(r) for r in map(json.loads, GOLDEN.read_text().splitlines())}
    for run in ("cold", "warm"):
        out = tmp_path / run
        run_benchmark(CONFIG, out, workers=1, progress=False, cache=tmp_path / "cache")
        now = {r["key"]: _stable(r) for r in read_records(out / "trials.jsonl")}
        if golden is None:
            golden = now  # the cold run is the reference of the warm one
            continue
        assert set(now) == set(golden), run
        for key in sorted(golden):
            _assert_same(now[key], golden[key], f"{run} {key}")
    assert len(list((tmp_path / "cache").glob("scene_*_grasp_*.json"))) >= 1


if __name__ == "__main__":
    import sys
    import tempfile

    if sys.argv[1:] != ["--regenerate"]:
        raise SystemExit("usage: python tests/test_equivalence.py --regenerate")
    with tempfile.TemporaryDirectory() as tmp:
        run_benchmark(CONFIG, Path(tmp) / "run", workers=1, progress=False, cache=False)
        lines = (Path(tmp) / "run" / "trials.jsonl").read_text()
    GOLDEN.write_text(lines)  # this CPU's file (see the module doc)
    print(f"wrote {GOLDEN} ({len(lines.splitlines())} records)")
