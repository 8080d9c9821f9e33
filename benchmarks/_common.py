"""Shared helpers for benchmarks: machine description, git commit, result files."""

from __future__ import annotations

import json
import os
import platform
import re
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS_MD = HERE / "RESULTS.md"


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True
        )
        # the result files the benchmarks write themselves do not make the code dirty
        dirty = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--",
                ".",
                ":!benchmarks/RESULTS.md",
                ":!benchmarks/results",
            ],
            cwd=HERE.parent,
            capture_output=True,
            text=True,
        )
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def machine() -> dict[str, Any]:
    cpu = platform.processor() or "unknown"
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "cpu family", "model", "flags"):
                info.setdefault(key.strip(), value.strip())
            if not line.strip() and info:
                break  # the first processor's block
    except OSError:
        pass
    if "model name" in info:
        # virtual machines may name only the vendor ("AMD EPYC"): the family, model and
        # widest vector unit tell the CPU generations apart
        vector = "AVX-512" if "avx512f" in info.get("flags", "").split() else "AVX2"
        cpu = f"{info['model name']} (family {info.get('cpu family', '?')}, model {info.get('model', '?')}, {vector})"
    import mujoco

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "gl": os.environ.get("MUJOCO_GL", ""),
        "date": time.strftime("%Y-%m-%d"),
    }


def timeit(fn: Callable[[], Any], repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median / min wall time of ``fn`` over ``repeats`` calls [s]."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "repeats": repeats}


def write_section(name: str, markdown: str, payload: dict[str, Any]) -> None:
    """Replace the ``name`` section of RESULTS.md and write results/<name>.json."""
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / f"{name}.json").write_text(
        json.dumps(payload, indent=2, sort_keys=True) + "\n"
    )
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    block = f"{begin}\n{markdown.strip()}\n{end}"
    text = RESULTS_MD.read_text() if RESULTS_MD.exists() else "# Benchmark results\n"
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    text = (
        pattern.sub(lambda _: block, text)
        if pattern.search(text)
        else text.rstrip() + "\n\n" + block + "\n"
    )
    RESULTS_MD.write_text(text)


def cached_eval(path: Path, evaluate: Callable[[], Any], newer_than: float = 0.0) -> Any:
    """An :class:`~redsim.training.evaluate.EvalResult` kept in ``path`` (.npz): read if
    the file is there and not older than ``newer_than`` (e.g. the weights' mtime), else
    ``evaluate()``d and written atomically. Evaluations are deterministic (the same
    episodes and weights give the same outcomes), so the viewpoint benchmarks share them."""
    import numpy as np

    from redsim.training.evaluate import EvalResult

    if path.is_file() and path.stat().st_mtime >= newer_than:
        with np.load(path) as z:
            return EvalResult(**{k: z[k] for k in z.files})
    r = evaluate()
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, success=r.success, steps=r.steps, returns=r.returns,
             final_psi=r.final_psi, grasped=r.grasped)  # fmt: skip
    os.replace(tmp, path)
    return r
