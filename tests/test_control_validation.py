"""Slow checks of the oracle validation (benchmarks/validate_oracle.py): determinism, coverage."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

import pytest

from redsim.assets import catalog

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
TIMING_KEYS = ("plan_s", "exec_wall_s", "trial_wall_s")


def _validate_module() -> Any:
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    import validate_oracle  # type: ignore[import-not-found]

    return validate_oracle


def _physical(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k not in TIMING_KEYS}


@pytest.mark.slow
def test_validation_trials_do_not_depend_on_the_worker_count() -> None:
    """The same (object, seed) trials give identical records in-process and in a 2-worker spawn pool."""
    mod = _validate_module()
    jobs = [("cube", 0), ("bowl", 1), ("spoon", 2), ("juice", 3), ("notebook", 0)]
    serial = [mod.run_trial(n, k, False) for n, k in jobs]
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx, initializer=mod._init_worker) as pool:
        parallel = list(pool.map(mod.run_trial, *zip(*jobs, strict=True), [False] * len(jobs)))
    assert [_physical(r) for r in serial] == [_physical(r) for r in parallel]
    assert all(r["success"] for r in serial[:4])


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in catalog.OBJECT_NAMES if n != "notebook"])
def test_oracle_grasp_succeeds_on_every_object(name: str) -> None:
    """Every object but the flat notebook is lifted and held by its oracle grasp (scene seed 0)."""
    record = _validate_module().run_trial(name, 0, False)
    assert record["success"], record
