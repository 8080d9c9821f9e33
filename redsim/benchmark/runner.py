"""The benchmark runner: trials on a backend, JSONL records, resume, summaries.

``run_benchmark`` enumerates task trial x policy x detector x planner, skips the
trials already in ``OUT/trials.jsonl``, runs the rest on a :class:`Backend` (a
local process pool here; a cluster backend implements the same ``map``), appends
one record per finished trial (one ``write`` + ``fsync`` of a whole line: after a
crash at most a torn last line remains, which is dropped on resume), and writes
``summary.json``, ``summary.md`` and ``success.png``.

Records depend only on the trial spec, so the same seeds give the same records
whatever the number of workers (wall times aside).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import traceback
import warnings
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from redsim import io, provenance
from redsim.benchmark import report
from redsim.benchmark.trial import TrialRecord, TrialSpec, run_trial
from redsim.benchmark.video import VIDEO_MODES, TrialRecorder, video_name
from redsim.cache import scene_cache_dir
from redsim.detection import DETECTORS
from redsim.episode.tasks import TaskSpec, load_task
from redsim.errors import InvalidValueError, RedsimError, UnknownNameError
from redsim.grasping import PLANNERS
from redsim.parallel import Backend, LocalBackend
from redsim.policies import POLICIES

RECORDS = "trials.jsonl"
MAX_TRIALS = 100_000
"""Trials per row at most (3,000,000 used to list 1.1 GB of specs before the first ran)."""


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """What a benchmark run is (stored in OUT/config.json and in the summary)."""

    task: str
    policies: tuple[str, ...]
    detectors: tuple[str, ...]
    planners: tuple[str, ...]
    trials: int
    height: int = 480
    width: int = 640
    data: str | None = None
    num_points: int = 1024
    objects: tuple[str, ...] | None = None
    """Object classes instead of the task's (``--objects``); None: the task's."""

    def identity(self) -> dict[str, Any]:
        """The part that must match to resume (the trial count may grow)."""
        d = dataclasses.asdict(self)
        d.pop("trials")
        for k in ("policies", "detectors", "planners"):
            d.pop(k)
        return d


VIDEOS = "videos"
"""Subfolder of a run's output with the trial videos (``--video``)."""


def _run_one(item: tuple[Any, ...]) -> dict[str, Any]:
    spec_dict, task_source, cache, video, out, objects = item
    spec = TrialSpec(**spec_dict)
    task = load_task(task_source)
    if objects:
        task = task.with_objects(objects)
    recorder = TrialRecorder() if video != "none" else None
    try:
        record = run_trial(
            spec, task, scene_cache=None if cache is None else Path(cache), recorder=recorder
        )
        if recorder is not None and (video == "all" or not record.physical_success):
            recorder.write_mp4(Path(out) / VIDEOS / video_name(spec.key))
    except RedsimError as exc:
        record = TrialRecord.failed(spec, f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a bug must not lose the other trials; it is recorded
        message = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"
        record = TrialRecord.failed(spec, message)
    return record.to_dict()


def read_records(path: Path) -> list[dict[str, Any]]:
    """The whole records of a JSONL file, nothing else changed in it but a torn last line.

    A line that does not parse is skipped with a warning (its trial runs again and its
    new record is appended); only an unfinished last line (no newline: a crash in the
    middle of a write) is cut off, so that appends stay line-aligned. Every other byte
    of the file is left as it was.
    """
    if not path.is_file():
        return []
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    records = []
    bad = 0
    for line in lines:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            rec = None
        if isinstance(rec, dict) and isinstance(rec.get("key"), str):
            records.append(rec)
        else:
            bad += 1
    if bad:
        warnings.warn(
            f"{path}: {bad} record line(s) are not valid records; left in place, their trials run again",
            RuntimeWarning,
            stacklevel=2,
        )
    if tail.strip():
        with open(path, "r+b") as fh:  # cut the torn tail so appends stay line-aligned
            fh.truncate(len(raw) - len(tail))
    return records


def _append(fh: Any, record: dict[str, Any]) -> None:
    fh.write((json.dumps(record, sort_keys=True) + "\n").encode())
    fh.flush()
    os.fsync(fh.fileno())


def validate_names(
    policies: Iterable[str], detectors: Iterable[str], planners: Iterable[str]
) -> None:
    """Unknown names fail before any work, listing the valid ones (planner ``none``: a
    viewpoint-only run, see :data:`redsim.benchmark.trial.NO_PLANNER`)."""
    from redsim.benchmark.trial import NO_PLANNER
    from redsim.errors import UnknownNameError

    for registry, names in ((POLICIES, policies), (DETECTORS, detectors), (PLANNERS, planners)):
        for name in names:
            if registry is PLANNERS and name == NO_PLANNER:
                continue
            try:
                registry.factory(name)
            except UnknownNameError:
                if registry is not PLANNERS:
                    raise
                valid = (*PLANNERS.names(), NO_PLANNER)
                raise UnknownNameError("planner", name, valid) from None


def _claim_output(out: Path, config: BenchConfig, task: TaskSpec) -> None:
    """Create ``out`` or check that it holds a run of the same settings; record them."""
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.json"
    identity = {**config.identity(), "task_spec": task.to_dict()}
    if cfg_path.is_file():
        previous = json.loads(cfg_path.read_text())
        if previous.get("identity") != json.loads(json.dumps(identity)):
            raise RedsimError(
                f"{out} holds a run with other settings ({previous.get('identity')}); use another --out"
            )
    io.atomic_write_json(
        cfg_path,
        {
            "identity": identity,
            "config": dataclasses.asdict(config),
            "commit": provenance.git_commit(),
        },
    )


def trial_specs(config: BenchConfig, task: TaskSpec) -> list[TrialSpec]:
    """Every trial of a run: trial index x policy x detector x planner."""
    return [
        TrialSpec(
            task.name, i, p, d, g, config.height, config.width, config.data, config.num_points
        )
        for i in range(config.trials)
        for p in config.policies
        for d in config.detectors
        for g in config.planners
    ]


def run_benchmark(
    config: BenchConfig,
    out: str | os.PathLike[str],
    *,
    workers: int = 1,
    backend: Backend | None = None,
    progress: bool = True,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    cache: str | os.PathLike[str] | bool | None = True,
    video: str = "none",
) -> dict[str, Any]:
    """Run (or resume) a benchmark; returns the summary.

    ``cache``: where live scenes, their visibility tables and feasibility answers are
    kept: True for the shared cache (:mod:`redsim.cache`; off with ``REDSIM_CACHE=off``),
    a folder for that one, False or None for none (every trial samples its scene anew).
    Cached or not, the records are the same. ``video``: ``none``, ``failures`` or
    ``all``: an MP4 per trial (failed ones, or every one) in ``OUT/videos/``
    (:mod:`redsim.benchmark.video`), linked from ``summary.md``; records do not change.
    """
    if video not in VIDEO_MODES:
        raise UnknownNameError("video mode", video, VIDEO_MODES)
    task: TaskSpec = load_task(config.task)
    if config.objects:
        task = task.with_objects(config.objects)
    validate_names(config.policies, config.detectors, config.planners)
    if not 1 <= config.trials <= MAX_TRIALS:
        raise InvalidValueError(
            f"trials must be in 1..{MAX_TRIALS} per policy x detector x planner, got "
            f"{config.trials} (every trial's record is kept in memory for the summary)"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):
        if cache is True:
            cache_dir = scene_cache_dir()
        elif cache is False or cache is None:
            cache_dir = None
        else:
            cache_dir = Path(cache)
        return _run(config, task, out, workers, backend, progress, on_record, cache_dir, video)


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``out`` for this run: a second run on the same folder fails at once (it would
    run the same trials twice and interleave their records)."""
    fh = open(out / ".lock", "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise RedsimError(
            f"{out} is in use by another redsim bench; wait for it to finish or use another --out"
        ) from None
    try:
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


def _run(
    config: BenchConfig,
    task: TaskSpec,
    out: Path,
    workers: int,
    backend: Backend | None,
    progress: bool,
    on_record: Callable[[dict[str, Any]], None] | None,
    cache: Path | None,
    video: str = "none",
) -> dict[str, Any]:
    _claim_output(out, config, task)
    records_path = out / RECORDS
    done = {r["key"]: r for r in read_records(records_path) if r.get("failure") != "trial_error"}
    specs = trial_specs(config, task)
    pending = [s for s in specs if s.key not in done]
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    items = [
        (
            s.to_dict(),
            task.source,
            None if cache is None else str(cache),
            video,
            str(out),
            config.objects,
        )
        for s in pending
    ]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(specs), initial=len(specs) - len(pending), unit="trial", desc=task.name
        )
    backend = backend or LocalBackend(workers)
    with open(records_path, "ab") as fh:
        for record in backend.map(_run_one, items):
            _append(fh, record)
            done[record["key"]] = record
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(
                    f"{record['spec']['policy']}: {'ok' if record['physical_success'] else record['failure']}"
                )
            if on_record is not None:
                on_record(record)
    if bar is not None:
        bar.close()
    records = [done[k] for k in sorted({s.key for s in specs})]
    views = (
        f"dataset {config.data}" if config.data else f"live render {config.height}x{config.width}"
    )
    summary = report.summarize(
        records,
        {
            **dataclasses.asdict(config),
            "task_spec": task.to_dict(),
            "views": views,
            "delta": task.episode.delta,
        },
        provenance.git_commit(),
    )
    report.write_summary(out, summary)
    return summary


__all__ = [
    "POLICIES",
    "RECORDS",
    "Backend",
    "BenchConfig",
    "LocalBackend",
    "read_records",
    "run_benchmark",
]
