"""Inference time of the shipped detectors on one core (issue 12's goal: <= 40 ms per
240 x 320 view for the shipped model).

Usage:
  python benchmarks/bench_detector.py --data data/red_dr240 [--views 60] [--rounds 3]

One torch thread, and the process pinned to one core where the OS allows it. Each view
of the dataset's test scenes (every 9th view of successive scenes, ``--views`` in all)
is timed through the public call:

* ``learned`` (the shipped semantic segmenter): ``detect`` (the target's mask);
* ``panoptic-deeplab``: ``analyse`` (the class map and the instances).

The baseline is the implementation before: the stem's max-pool as ``max_pool2d`` (before
the strided-slice pool) and, for ``detect``, the target's mask read from the whole class
map (``segment(...) == class id``, before :func:`~redsim.detection.segnet.target_mask`).
It is timed in the same process, alternating view by view with the current code, so the
ratio compares like with like on a shared, drifting machine. Both give the same mask and
class map (checked on every timed view). Wall and CPU time are both recorded: other jobs
may share the machine, and CPU time is what the one core spends. Writes the
``detector_inference`` section of RESULTS.md and results/detector_inference.json.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402

GOAL_MS = 40.0


@contextlib.contextmanager
def _baseline_pool() -> Iterator[None]:
    """The stem's pool as ``max_pool2d`` (the earlier inference path)."""
    import torch.nn.functional as F

    import redsim.detection.segnet as segnet

    fast = segnet._max_pool_3x3_s2
    segnet._max_pool_3x3_s2 = lambda x: F.max_pool2d(x, 3, 2, 1)  # type: ignore[assignment]
    try:
        yield
    finally:
        segnet._max_pool_3x3_s2 = fast  # type: ignore[assignment]


def _views(data: Path, count: int) -> list[tuple[Any, Any, str]]:
    from redsim.dataset.readers import open_dataset

    reader = open_dataset(data)
    out: list[tuple[Any, Any, str]] = []
    for sid in reader.split("test"):
        info = reader.scene_info(sid)
        for v in range(0, 180, 9):
            view = reader.view(sid, v, rgb=True, depth=True)
            out.append((view.rgb, view.need("depth_m"), info.names[len(out) % len(info.names)]))
            if len(out) == count:
                return out
    return out


def _time(
    call: Any, before: Any, views: list[tuple[Any, Any, str]], rounds: int
) -> tuple[dict[str, list[float]], int]:
    """Per-call wall and CPU ms of the current code (``call``) and of the baseline
    (``before``, run with the baseline pool), alternating; and how many views' outputs
    differ between the two."""
    ms: dict[str, list[float]] = {"now": [], "base": [], "now_cpu": [], "base_cpu": []}
    differ = 0
    call(*views[0])  # warm-up
    with _baseline_pool():
        before(*views[0])
    for r in range(rounds):
        for rgb, depth, name in views:
            order = (False, True) if r % 2 == 0 else (True, False)
            outs = {}
            for baseline in order:
                ctx = _baseline_pool() if baseline else contextlib.nullcontext()
                fn = before if baseline else call
                with ctx:
                    t0, c0 = time.perf_counter(), time.process_time()
                    outs[baseline] = fn(rgb, depth, name)
                    dt, dc = time.perf_counter() - t0, time.process_time() - c0
                key = "base" if baseline else "now"
                ms[key].append(1000.0 * dt)
                ms[key + "_cpu"].append(1000.0 * dc)
            if r == 0:
                differ += int(not np.array_equal(outs[False], outs[True]))
    return ms, differ


def main() -> None:
    import torch

    from redsim.assets import catalog
    from redsim.detection import DetectionInput, make_detector

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--views", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    views = _views(args.data, args.views)
    learned = make_detector("learned")
    panoptic = make_detector("panoptic-deeplab")

    def detect(rgb: Any, depth: Any, name: str) -> Any:
        return learned.detect(DetectionInput(rgb, depth, name))

    def detect_before(rgb: Any, depth: Any, name: str) -> Any:
        class_id = catalog.load_catalog()[name].class_id
        return learned.segment(rgb, depth) == class_id  # type: ignore[attr-defined]

    def analyse(rgb: Any, depth: Any, name: str) -> Any:
        return panoptic.analyse(rgb, depth)[0]  # type: ignore[attr-defined]

    rows = []
    calls = (
        ("learned: detect", detect, detect_before),
        ("panoptic-deeplab: analyse", analyse, analyse),
    )
    for label, call, before in calls:
        ms, differ = _time(call, before, views, args.rounds)
        ratio = np.asarray(ms["base"]) / np.asarray(ms["now"])
        rows.append(
            {
                "call": label,
                "ms_median": float(np.median(ms["now"])),
                "ms_p90": float(np.percentile(ms["now"], 90)),
                "cpu_ms_median": float(np.median(ms["now_cpu"])),
                "baseline_ms_median": float(np.median(ms["base"])),
                "baseline_cpu_ms_median": float(np.median(ms["base_cpu"])),
                "ratio_median": float(np.median(ratio)),
                "views_differing": differ,
                "timed_calls": len(ms["now"]),
            }
        )
        print(rows[-1], flush=True)
    md = _markdown(rows, args, len(views))
    payload = {
        "rows": rows,
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    write_section("detector_inference", md, payload)
    print(md)


def _markdown(rows: list[dict[str, Any]], args: argparse.Namespace, n_views: int) -> str:
    m = machine()
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    shipped, shipped_cpu = rows[0]["ms_median"], rows[0]["cpu_ms_median"]
    lines = [
        "## Detector inference time (`benchmarks/bench_detector.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}; "
        f"one torch thread, pinned to one core; load average {load} (1 / 5 / 15 min) at the end. "
        f"{n_views} test views of `{args.data}` (240 x 320), {args.rounds} rounds, the "
        "current code and the baseline (as before: the stem's max-pool as `max_pool2d`, and "
        "for `detect` the whole class map) alternating view by view in one process.",
        "",
        "| call | wall median [ms] | wall p90 [ms] | CPU median [ms] | baseline wall / CPU median [ms] | baseline / current, wall (median of pairs) | views with a different output |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *(
            f"| {r['call']} | {r['ms_median']:.1f} | {r['ms_p90']:.1f} | "
            f"{r['cpu_ms_median']:.1f} | {r['baseline_ms_median']:.1f} / "
            f"{r['baseline_cpu_ms_median']:.1f} | {r['ratio_median']:.3f} | "
            f"{r['views_differing']} |"
            for r in rows
        ),
        "",
        f"Goal (issue 12): <= {GOAL_MS:.0f} ms per view for the shipped model on one core: "
        + (
            f"**reached** ({shipped:.1f} ms wall median, {shipped_cpu:.1f} ms CPU)."
            if shipped <= GOAL_MS
            else f"**not reached** ({shipped:.1f} ms wall median, {shipped_cpu:.1f} ms CPU)."
        ),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
