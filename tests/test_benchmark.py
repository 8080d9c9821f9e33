"""The end-to-end benchmark: task specs, trials with real physics and rendering, runner, reports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from redsim.benchmark import report
from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark
from redsim.episode.tasks import TaskSpecError, load_task, parse_task, task_names
from redsim.errors import UnknownNameError

SMALL = {"height": 120, "width": 160}


def _config(trials: int = 2, policies: tuple[str, ...] = ("initial",)) -> BenchConfig:
    return BenchConfig("single_object", policies, ("oracle",), ("oracle",), trials, **SMALL)


def _stable(record: dict) -> dict:
    """A record without its wall times (everything else must be reproducible)."""
    out = {k: v for k, v in record.items() if k != "timing"}
    if isinstance(out.get("execution"), dict):
        out["execution"] = {k: v for k, v in out["execution"].items() if k != "wall_seconds"}
    return out


@pytest.fixture(scope="module")
def two_trials(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("bench")
    out = root / "run"
    summary = run_benchmark(
        _config(2, ("initial", "top-down")), out, workers=1, progress=False, cache=root / "cache"
    )
    return out, summary


def test_shipped_tasks_load() -> None:
    """The shipped specs load and name RED-like clutter and a single-object sanity task."""
    assert {"red_clutter", "single_object"} <= set(task_names())
    clutter = load_task("red_clutter")
    assert (
        clutter.scenes.num_objects == (3, 8)
        and clutter.episode.delta == 0.9
        and clutter.episode.max_steps == 20
    )
    assert load_task("single_object").scenes.num_objects == (1, 1)


def test_two_trials_end_to_end(two_trials: tuple[Path, dict]) -> None:
    """Two trials per policy run the whole pipeline (scene, live views, detector, policy, planner,
    physics) and write records, summary.json (the documented shape), summary.md and a chart."""
    out, summary = two_trials
    records = read_records(out / "trials.jsonl")
    assert len(records) == 4
    for rec in records:
        assert "error" not in rec, rec.get("error")
        assert rec["views"] >= 1 and 0.0 <= rec["psi_grasp"] <= 1.0
        assert rec["physical_success"] in (True, False)
        assert set(rec["timing"]) >= {"scene", "views", "policy", "plan", "execute", "total"}
        assert rec["timing"]["total_cpu"] > 0 and rec["timing"]["plan_cpu"] >= 0
        if not rec["physical_success"]:
            assert rec["failure"] is not None
    for rec in records:  # feasibility: judged once per scene and target, kept in the cache
        t = rec["target"]
        assert t["achievable"] == (t["best_psi"] > 0.9 and t["oracle_grasp"])
    assert list((out.parent / "cache").glob("scene_*_grasp_*.json"))
    assert not (out / "scenes").exists()
    top_down = [r for r in records if r["spec"]["policy"] == "top-down"]
    assert all(r["viewpoints"][-1][0] == 70.0 for r in top_down)
    data = json.loads((out / "summary.json").read_text())
    assert set(data) == {"config", "commit", "rows", "paired", "paired_viewpoint", "errors"}
    assert all({"achievable", "by_psi", "disturbance_mm"} <= set(row) for row in data["rows"])
    assert len(data["rows"]) == 2
    for row in data["rows"]:
        for key in (
            "policy",
            "detector",
            "planner",
            "trials",
            "viewpoint_success",
            "physical_success",
            "physical_success_ci95",
            "mean_views",
            "failures",
            "stage_seconds",
        ):
            assert key in row
        assert 0.0 <= row["physical_success"] <= 1.0 and row["trials"] == 2
        lo, hi = row["physical_success_ci95"]
        assert 0.0 <= lo <= row["physical_success"] <= hi <= 1.0
    assert "| policy |" in (out / "summary.md").read_text()
    assert (out / "success.png").stat().st_size > 1000
    assert summary["rows"] == data["rows"]


def test_same_records_whatever_the_workers(two_trials: tuple[Path, dict], tmp_path: Path) -> None:
    """Two workers produce the same records as one (wall times aside)."""
    out, _ = two_trials
    par = tmp_path / "par"
    run_benchmark(_config(2, ("initial", "top-down")), par, workers=2, progress=False)
    a = {r["key"]: _stable(r) for r in read_records(out / "trials.jsonl")}
    b = {r["key"]: _stable(r) for r in read_records(par / "trials.jsonl")}
    assert a == b


@pytest.mark.slow
def test_the_ray_backend_gives_the_local_records(
    two_trials: tuple[Path, dict], tmp_path: Path
) -> None:
    """A local Ray instance with two workers runs the same trials to the same records, and
    a resumed Ray run redoes nothing (slow: Ray starts its processes)."""
    pytest.importorskip("ray")
    import ray

    from redsim.parallel import RayBackend

    out, _ = two_trials
    par = tmp_path / "ray"
    try:
        run_benchmark(
            _config(2, ("initial", "top-down")), par, backend=RayBackend(workers=2), progress=False
        )
        a = {r["key"]: _stable(r) for r in read_records(out / "trials.jsonl")}
        b = {r["key"]: _stable(r) for r in read_records(par / "trials.jsonl")}
        assert a == b
        before = (par / "trials.jsonl").read_text()
        run_benchmark(
            _config(2, ("initial", "top-down")), par, backend=RayBackend(workers=2), progress=False
        )
        assert (par / "trials.jsonl").read_text() == before
    finally:
        ray.shutdown()


def test_a_missing_or_unknown_backend_is_one_clear_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import builtins

    from redsim.errors import RedsimError, UnknownNameError
    from redsim.parallel import LocalBackend, make_backend

    assert isinstance(make_backend("local", 2), LocalBackend)
    with pytest.raises(UnknownNameError, match="local, ray"):
        make_backend("dask", 2)
    real_import = builtins.__import__

    def no_ray(name: str, *args: object, **kwargs: object) -> object:
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(RedsimError, match=r'pip install "redsim\[ray\]"'):
        make_backend("ray", 2)


def test_videos_of_trials_and_a_replay(
    two_trials: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--video all writes one playable MP4 per trial, linked from summary.md, and changes no
    record; `redsim replay` runs a trial again to the same outcome with its video and frames."""
    import cv2

    from redsim.cli import main

    out, _ = two_trials
    vid = tmp_path / "vid"
    run_benchmark(_config(2, ("initial", "top-down")), vid, progress=False, video="all")
    a = {r["key"]: _stable(r) for r in read_records(out / "trials.jsonl")}
    b = {r["key"]: _stable(r) for r in read_records(vid / "trials.jsonl")}
    assert a == b
    videos = sorted((vid / "videos").glob("*.mp4"))
    assert len(videos) == 4
    cap = cv2.VideoCapture(str(videos[0]))
    ok, frame = cap.read()
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert ok and frame.shape == (240, 640, 3) and n > 20
    assert frame.std() > 5  # a picture, not a blank
    summary = (vid / "summary.md").read_text()
    assert "## Trial videos" in summary and f"(videos/{videos[0].name})" in summary
    dest = tmp_path / "replay"
    assert (
        main(["replay", str(out), "--trial", "top-down/oracle/oracle/00001", "--out", str(dest)])
        == 0
    )
    printed = capsys.readouterr()
    assert "warning" not in printed.err, printed.err
    assert len(list(dest.glob("*.mp4"))) == 1 and len(list((dest / "frames").glob("*.png"))) > 20
    replayed = json.loads((dest / "record.json").read_text())
    recorded = next(
        r
        for r in read_records(out / "trials.jsonl")
        if r["key"].endswith("top-down/oracle/oracle/00001")
    )
    assert _stable(replayed) == _stable(recorded)
    assert main(["replay", str(out), "--trial", "nope", "--out", str(dest)]) == 2
    assert "matches no trial" in capsys.readouterr().err


def test_resume_after_interruption(two_trials: tuple[Path, dict], tmp_path: Path) -> None:
    """A run killed with SIGKILL after its first record resumes without redoing or losing trials,
    and a torn last line is dropped."""
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "redsim.cli",
        "bench",
        "--task",
        "single_object",
        "--policy",
        "initial,top-down",
        "--planner",
        "oracle",
        "--trials",
        "2",
        "--workers",
        "1",
        "--resolution",
        "120x160",
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(
        cmd, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    records = out / "trials.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and (
        not records.exists() or not records.read_bytes().count(b"\n")
    ):
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = read_records(records)
    assert 1 <= len(first) < 4
    with open(records, "ab") as fh:
        fh.write(b'{"key": "torn')  # a crash in the middle of a write
    seen = []
    run_benchmark(
        _config(2, ("initial", "top-down")), out, workers=1, progress=False, on_record=seen.append
    )
    assert len(seen) == 4 - len(first)
    final = read_records(records)
    assert sorted(r["key"] for r in final) == sorted({r["key"] for r in final})
    reference = {r["key"]: _stable(r) for r in read_records(two_trials[0] / "trials.jsonl")}
    assert {r["key"]: _stable(r) for r in final} == reference


def test_bad_specs_and_names(tmp_path: Path) -> None:
    """Unknown keys and bad values name the file and the key; unknown names list the valid ones."""
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[scenes]\ncount = 3\ncolour = "red"\n')
    with pytest.raises(TaskSpecError, match=r"bad\.toml.*scenes.*'colour'.*valid"):
        load_task(bad)
    with pytest.raises(TaskSpecError, match=r"spec\.toml: episode: delta"):
        parse_task({"name": "x", "episode": {"delta": 1.5}}, "spec.toml")
    with pytest.raises(TaskSpecError, match="max_steps"):
        parse_task({"name": "x", "episode": {"max_steps": "many"}}, "spec.toml")
    with pytest.raises(TaskSpecError, match=r"objects.*teapot"):
        parse_task({"name": "x", "scenes": {"objects": ["teapot"]}}, "spec.toml")
    with pytest.raises(
        UnknownNameError, match="valid: declutter_packed, declutter_pile, red_clutter"
    ):
        load_task("nope")
    for field, value, valid in (
        ("policies", ("greedy",), "oracle-greedy"),
        ("detectors", ("yolo",), "oracle"),
        ("planners", ("magic",), "oracle"),
    ):
        cfg = BenchConfig("single_object", ("initial",), ("oracle",), ("oracle",), 1)
        cfg = BenchConfig(**{**cfg.__dict__, field: value})
        with pytest.raises(UnknownNameError, match=f"valid: .*{valid}"):
            run_benchmark(cfg, tmp_path / field, progress=False)


def test_wilson_interval() -> None:
    """The Wilson interval matches known values and contains the estimate."""
    lo, hi = report.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert report.wilson_interval(0, 10)[0] == 0.0 and report.wilson_interval(10, 10)[
        1
    ] == pytest.approx(1.0)
    assert report.wilson_interval(0, 0) == (0.0, 1.0)


def test_mcnemar_exact_matches_the_binomial_test() -> None:
    """The exact McNemar p-value equals scipy's two-sided binomial test of the discordant
    pairs at one half (an independent computation), and is 1 without discordant pairs."""
    from scipy.stats import binomtest

    for a_only, b_only in ((0, 0), (3, 0), (10, 2), (7, 7), (1, 12), (25, 9)):
        n = a_only + b_only
        want = 1.0 if n == 0 else binomtest(a_only, n, 0.5).pvalue
        assert report.mcnemar_exact(a_only, b_only) == pytest.approx(want, rel=1e-9)


def test_summary_pairs_rows_on_shared_trials_and_splits_by_psi() -> None:
    """The summary compares two policies on the trial indices both ran (discordant counts and
    p) and splits each row's physical success at psi = delta."""

    def rec(policy: str, index: int, ok: bool, psi: float) -> dict:
        spec = {"policy": policy, "detector": "oracle", "planner": "gpd", "index": index}
        return {
            "spec": spec, "viewpoint_success": psi > 0.9, "physical_success": ok, "psi_grasp": psi,
            "views": 1, "failure": None if ok else "empty_grasp", "timing": {"total": 1.0},
        }  # fmt: skip

    a = [rec("a", i, ok, 0.95) for i, ok in enumerate([1, 1, 1, 1, 0, 1])]
    b = [rec("b", i, ok, 0.5) for i, ok in enumerate([0, 0, 1, 0, 0])]  # trial 5 not run
    summary = report.summarize(a + b, {"delta": 0.9}, "abc")
    (pair,) = summary["paired"]
    assert (pair["trials"], pair["a_only"], pair["b_only"]) == (5, 3, 0)
    assert pair["mcnemar_p"] == pytest.approx(0.25)
    row_a = next(r for r in summary["rows"] if r["policy"] == "a")
    assert row_a["by_psi"]["above_delta"]["trials"] == 6
    assert row_a["by_psi"]["at_or_below_delta"]["trials"] == 0
    assert "McNemar" in report.markdown_details(summary)


def test_a_scene_that_cannot_settle_is_resampled_with_derived_seeds(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """When the drop-and-settle cannot place the objects (SceneError), the trial's scene is
    sampled again with seeds derived from its own, the same ones every time, keeping the
    objects; after SCENE_ATTEMPTS failures the error says so."""
    from redsim.errors import SceneError
    from redsim.scene import Scene, sampling

    calls: list[tuple[int, tuple[str, ...]]] = []

    def fake(
        seed: int, *, names: list[str], config: object = None, allow_repeats: bool = False
    ) -> Scene:
        calls.append((seed, tuple(names)))
        if len(calls) < 3:
            raise SceneError("object 1 touches table_top")
        return Scene((), seed=seed)

    monkeypatch.setattr(sampling, "sample_scene", fake)
    got = sampling.sample_scene_with_retries(123, names=["cola", "cup"])
    assert got.seed == calls[-1][0] and got.info["placement_attempt"] == 2
    seeds = [s for s, _ in calls]
    assert seeds[0] == 123 and len(set(seeds)) == 3 and {n for _, n in calls} == {("cola", "cup")}
    first = list(calls)
    calls.clear()
    sampling.sample_scene_with_retries(123, names=["cola", "cup"])
    assert calls == first

    def never(
        seed: int, *, names: list[str], config: object = None, allow_repeats: bool = False
    ) -> Scene:
        raise SceneError("object 1 touches table_top")

    monkeypatch.setattr(sampling, "sample_scene", never)
    with pytest.raises(SceneError, match=f"after {sampling.SCENE_ATTEMPTS} seeds"):
        sampling.sample_scene_with_retries(123, names=["cola"])


def test_a_learned_policy_gets_the_observation_it_was_trained_with() -> None:
    """The shipped pointnet-a2c sees clouds of its own size in a trial (not the spec's
    default 1024 points), and the record says which observation it got."""
    from redsim.benchmark.trial import TrialSpec, run_trial
    from redsim.policies import make_policy

    trained = make_policy("pointnet-a2c").observation_config
    spec = TrialSpec("single_object", 0, "pointnet-a2c", "oracle", "baseline", **SMALL)
    record = run_trial(spec, load_task("single_object"))
    assert record.observation is not None
    assert record.observation["num_points"] == trained.num_points != spec.num_points
    assert record.observation["stride"] == trained.stride


def _die_once(item: tuple[str, int]) -> int:
    """A worker function that kills its process the first time it sees item 3."""
    marker, value = item
    if value == 3 and not Path(marker).exists():
        Path(marker).write_text("died")
        os._exit(17)  # like an OOM kill: no exception, no cleanup
    return value * 10


def _die_always(item: tuple[str, int]) -> int:
    if item[1] == 3:
        os._exit(17)
    return item[1] * 10


def test_a_dead_worker_is_replaced_or_named_never_a_hang(tmp_path: Path) -> None:
    """A worker process that dies (os._exit, as an OOM kill would) breaks its pool: the
    unfinished items run again in a new pool, and a second death is one clear RedsimError
    instead of a hang. (redsim bench used to wait forever for the lost task.)"""
    from redsim.errors import RedsimError
    from redsim.parallel import LocalBackend

    marker = str(tmp_path / "died")
    items = [(marker, v) for v in range(6)]
    with pytest.warns(RuntimeWarning, match="worker process died"):
        out = sorted(LocalBackend(2).map(_die_once, items))
    assert out == [0, 10, 20, 30, 40, 50] and Path(marker).exists()
    with pytest.warns(RuntimeWarning), pytest.raises(RedsimError, match="died twice"):
        list(LocalBackend(2).map(_die_always, items))


_MANY_ITEMS = """
import sys
from redsim.parallel import LocalBackend

def square(x):
    return x * x

if __name__ == "__main__":
    out = sorted(LocalBackend(2).map(square, list(range(60))))
    assert out == [x * x for x in range(60)], out
    print("ok")
"""


def test_a_pool_finishes_more_items_than_a_worker_lifetime(tmp_path: Path) -> None:
    """Many more items than workers finish (a pool with max_tasks_per_child hung for good
    on CPython 3.11 once its first workers retired, after 40 trials of a bench run)."""
    script = tmp_path / "many.py"
    script.write_text(_MANY_ITEMS)
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_a_corrupt_record_line_loses_nothing_else(
    two_trials: tuple[Path, dict], tmp_path: Path
) -> None:
    """One unreadable line in the middle of trials.jsonl: reading warns, returns every other
    record and leaves every byte of the file in place; resuming reruns only that trial and
    appends its record (it used to truncate the file there, deleting the later results)."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(two_trials[0], out)
    records = out / "trials.jsonl"
    lines = records.read_bytes().splitlines(keepends=True)
    broken = lines[1].replace(b"{", b"X", 1)
    records.write_bytes(lines[0] + broken + b"".join(lines[2:]))
    before = records.read_bytes()
    with pytest.warns(RuntimeWarning, match="1 record line"):
        kept = read_records(records)
    assert len(kept) == len(lines) - 1 and records.read_bytes() == before
    seen: list[dict] = []
    with pytest.warns(RuntimeWarning):
        run_benchmark(
            _config(2, ("initial", "top-down")),
            out,
            workers=1,
            progress=False,
            on_record=seen.append,
        )
    assert len(seen) == 1 and records.read_bytes().startswith(before)
    reference = {r["key"]: _stable(r) for r in read_records(two_trials[0] / "trials.jsonl")}
    with pytest.warns(RuntimeWarning):
        assert {r["key"]: _stable(r) for r in read_records(records)} == reference


def test_trials_that_error_are_not_grasp_failures(tmp_path: Path) -> None:
    """With --data naming a folder that does not exist every trial is a trial_error: the
    command exits non-zero naming the error, the summary counts them apart from grasp
    failures (no 0 % row), and a resume runs them again instead of counting them done."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "redsim.cli", "bench", "--task", "single_object",
           "--policy", "initial", "--planner", "oracle", "--trials", "2", "--workers", "1",
           "--resolution", "120x160", "--data", str(tmp_path / "missing"), "--out", str(out),
           "--quiet"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    assert res.returncode == 1, res.stderr
    assert "2 trial(s) did not run" in res.stderr and "missing" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    (row,) = summary["rows"]
    assert row["trials"] == 0 and row["trial_errors"] == 2 and len(summary["errors"]) == 2
    again = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    assert again.returncode == 1
    assert len(read_records(out / "trials.jsonl")) == 4  # rerun, appended
