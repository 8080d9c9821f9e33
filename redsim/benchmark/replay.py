"""Replay one trial of a finished run, with its video: ``redsim replay RESULTS --trial ID``.

A trial depends only on its spec (task, index, policy, detector, planner, views), so
running it again from its record gives the same trial: the same scene, start view,
target, views, grasps and physics, on the same kind of machine and commit (the
replay says whether the outcome matched the record). The replay writes
``<dest>/<trial>.mp4``, the frames as PNGs in ``<dest>/frames/`` and the replayed
record as ``<dest>/record.json``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from redsim import io
from redsim.benchmark.trial import TrialSpec, run_trial
from redsim.benchmark.video import TrialRecorder, video_name
from redsim.cache import scene_cache_dir
from redsim.episode.tasks import load_task
from redsim.errors import RedsimError


@dataclasses.dataclass(frozen=True)
class Replay:
    """What a replay produced."""

    key: str
    video: Path
    frames: list[Path]
    record: dict[str, Any]
    recorded: dict[str, Any]
    reproduced: bool
    """Whether the replay's outcome (views, psi, planner, execution) equals the record's."""


def find_record(results: Path, trial: str) -> dict[str, Any]:
    """The record of ``trial`` in ``results/trials.jsonl``: its key, a unique part of the
    key (``oracle-greedy/oracle/gpd/00012``), or its position in key order."""
    from redsim.benchmark.runner import RECORDS, read_records

    path = Path(results) / RECORDS
    if not path.is_file():
        raise RedsimError(f"{results} holds no {RECORDS}: is it the --out of `redsim bench`?")
    records = sorted(read_records(path), key=lambda r: str(r["key"]))
    if not records:
        raise RedsimError(f"{path} holds no records")
    exact = [r for r in records if r["key"] == trial]
    if exact:
        return exact[0]
    if trial.isdigit() and int(trial) < len(records):
        return records[int(trial)]
    partial = [r for r in records if trial in str(r["key"])]
    if len(partial) == 1:
        return partial[0]
    examples = ", ".join(str(r["key"]) for r in records[:3])
    what = "matches several trials" if partial else "matches no trial"
    raise RedsimError(
        f"--trial {trial!r} {what} of {path}; give a key (e.g. {examples}), a unique part "
        f"of one, or an index 0..{len(records) - 1}"
    )


def _outcome(record: dict[str, Any]) -> dict[str, Any]:
    keep = ("visited", "psi_grasp", "physical_success", "failure", "planner")
    out = {k: record.get(k) for k in keep}
    execution = dict(record.get("execution") or {})
    execution.pop("wall_seconds", None)
    out["execution"] = execution
    return out


def replay(results: str | Path, trial: str, dest: str | Path | None = None) -> Replay:
    """Run ``trial`` of ``results`` again with a recorder (see the module doc)."""
    results = Path(results)
    recorded = find_record(results, trial)
    if recorded.get("failure") == "trial_error":
        raise RedsimError(
            f"{recorded['key']} ended in an error, not an outcome: {recorded.get('error')}"
        )
    config = json.loads((results / "config.json").read_text())
    task = load_task(config["config"]["task"])
    spec = TrialSpec(**recorded["spec"])
    dest = Path(dest) if dest is not None else results / "replays" / video_name(spec.key)[:-4]
    recorder = TrialRecorder()
    record = run_trial(spec, task, scene_cache=scene_cache_dir(), recorder=recorder).to_dict()
    video = recorder.write_mp4(dest / video_name(spec.key))
    frames = recorder.write_frames(dest / "frames")
    io.atomic_write_json(dest / "record.json", record)
    return Replay(spec.key, video, frames, record, recorded, _outcome(record) == _outcome(recorded))
