"""Soak test (issue 16): many scenes, env episodes and live trials in one process.

Usage: python benchmarks/soak.py [--scenes 1000] [--episodes 10000] [--trials 500]
           [--parts scenes,episodes,trials] [--seed 7001] [--out out/soak] [--resume]
           [--no-write]

Everything runs in this one process on one core (no worker pool), in three parts:

1. scenes: ``--scenes`` red_clutter-like scenes (the red_clutter task's objects and
   3..8 objects per scene, scene seed ``--seed``, slots 0..N-1: distinct seeds)
   through the real sampler, :func:`redsim.scene.sampling.sample_scene_with_retries`
   (its settling, support, penetration and 3 s drift checks, and its resampling with
   derived seeds). Counted: scenes that could not be brought to rest (the sampler gave
   up: ``SceneError``), slots that needed a second placement seed, placement seeds
   rejected in all, drops redone inside a placement, the time per scene.
   Goal: 0 unstable scenes.
2. episodes: ``--episodes`` episodes of the dataset-driven ``ViewpointEnv`` (a small
   generated 120 x 160 dataset, ``--env-policy`` random by default) one after another.
3. trials: ``--trials`` live trials through ``redsim.benchmark.runner.run_benchmark``
   with one worker (in this process): ``--trial-task`` single_object, policy
   ``initial``, detector and planner ``oracle``, live rendering at 120 x 160. A
   trial that raises is a ``trial_error`` record (the runner catches it); an
   exception outside a trial is recorded too and ends only that part.

During each part the process's RSS (VmRSS), peak RSS (VmHWM), open fds, Python
threads and OS threads (/proc/self/status) are sampled every ``--sample-every``
items. RSS growth = (RSS at the end - RSS after warm-up) / RSS after warm-up, the
warm-up being the first ``--warmup`` share (10 %) of a part's items.
Goal: RSS grows < 10 % after warm-up over the env episodes and the live trials.

The result JSON (``OUT/soak.json``) is written atomically after every part and every
``--checkpoint`` scenes; ``--resume`` keeps the finished parts and scenes of a
previous run with the same settings (the trials resume from ``OUT/trials``).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import statistics
import sys
import threading
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

PARTS = ("scenes", "episodes", "trials")
WARMUP_DEFAULT = 0.10


# --------------------------------------------------------------------------- resources


def resources() -> dict[str, Any]:
    """RSS, peak RSS [MiB], open fds, Python and OS threads of this process, now."""
    status: dict[str, str] = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key, _, value = line.partition(":")
            status[key] = value.strip()

    def mib(key: str) -> float:
        return round(int(status[key].split()[0]) / 1024.0, 2)  # kB -> MiB

    return {
        "t": round(time.time(), 2),
        "rss_mib": mib("VmRSS"),
        "hwm_mib": mib("VmHWM"),
        "fds": len(os.listdir("/proc/self/fd")),
        "py_threads": threading.active_count(),
        "os_threads": int(status["Threads"]),
        "loadavg_1min": round(os.getloadavg()[0], 2),
    }


class ResourceLog:
    """Resource samples of one part, each tagged with the number of items done."""

    def __init__(self, total: int, every: int, warmup: float) -> None:
        self.total, self.every = total, max(1, every)
        self.warmup_items = max(1, math.ceil(warmup * total)) if total > 1 else 0
        self.samples: list[dict[str, Any]] = []

    def sample(self, done: int, force: bool = False) -> None:
        if force or done % self.every == 0 or done == self.warmup_items:
            if not self.samples or self.samples[-1]["done"] != done:
                self.samples.append({"done": done, **resources()})

    def summary(self) -> dict[str, Any]:
        """Start, warm-up and end figures and the RSS growth after warm-up."""
        if not self.samples:
            return {}
        start, end = self.samples[0], self.samples[-1]
        after = [s for s in self.samples if s["done"] >= self.warmup_items]
        warm = after[0] if after else end
        growth = 100.0 * (end["rss_mib"] - warm["rss_mib"]) / warm["rss_mib"]
        tail = [s for s in after if s["done"] >= warm["done"]]
        slope = None
        if len(tail) >= 3 and tail[-1]["done"] > tail[0]["done"]:
            xs = [s["done"] for s in tail]
            ys = [s["rss_mib"] for s in tail]
            mx, my = statistics.fmean(xs), statistics.fmean(ys)
            den = sum((x - mx) ** 2 for x in xs)
            slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / den
        keys = ("rss_mib", "fds", "py_threads", "os_threads")
        return {
            "warmup_items": self.warmup_items,
            "start": {k: start[k] for k in ("done", *keys)},
            "warm": {k: warm[k] for k in ("done", *keys)},
            "end": {k: end[k] for k in ("done", *keys)},
            "max_rss_mib": max(s["rss_mib"] for s in self.samples),
            "peak_hwm_mib": end["hwm_mib"],
            "rss_growth_pct": round(growth, 2),
            "rss_slope_mib_per_1000": None if slope is None else round(1000 * slope, 3),
            "max_fds": max(s["fds"] for s in self.samples),
            "max_os_threads": max(s["os_threads"] for s in self.samples),
        }


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}"


# --------------------------------------------------------------------------- parts


def run_scenes(args: argparse.Namespace, state: dict[str, Any], save: Any) -> dict[str, Any]:
    """Part 1: sample ``args.scenes`` red_clutter-like scenes through the real sampler."""
    from redsim.episode import scenes
    from redsim.episode.tasks import load_task
    from redsim.errors import SceneError
    from redsim.scene.sampling import SCENE_ATTEMPTS, sample_scene, sample_scene_with_retries

    base = load_task("red_clutter")
    task = dataclasses.replace(
        base, scenes=dataclasses.replace(base.scenes, seed=args.seed, count=args.scenes)
    )
    part = state.setdefault("scenes", {"rows": [], "complete": False})
    rows: list[dict[str, Any]] = part["rows"]
    log = ResourceLog(args.scenes, args.sample_every_scenes, args.warmup)
    log.sample(len(rows), force=True)
    explained = sum(1 for r in rows if r.get("first_seed_reason"))
    t_part = time.perf_counter()
    for slot in range(len(rows), args.scenes):
        seed, names = scenes.scene_seed(task, slot), scenes.scene_objects(task, slot)
        row: dict[str, Any] = {"slot": slot, "seed": seed, "objects": len(names)}
        t0 = time.perf_counter()
        try:
            sc = sample_scene_with_retries(seed, names=names)
        except SceneError as exc:
            row.update(ok=False, error=str(exc))
        except Exception as exc:  # a bug is recorded, the soak goes on
            row.update(ok=False, error=_error(exc), unexpected=True)
        else:
            info = sc.info
            row.update(
                ok=True,
                placement_attempt=int(info["placement_attempt"]),
                drops=int(info["drops"]),
                redrops=len(info["rejected"]),
                drift_mm=round(1000 * float(info["drift_m"]), 4),
                settle_sim_s=float(info["settle_sim_s"]),
            )
        row["seconds"] = round(time.perf_counter() - t0, 3)
        if row.get("placement_attempt", 0) > 0 and explained < args.explain_resamples:
            # why the slot's own seed was rejected: the sampler drops that message
            try:
                sample_scene(seed, names=names)
                row["first_seed_reason"] = "(accepted when rerun)"
            except SceneError as exc:
                row["first_seed_reason"] = str(exc)
            explained += 1
        rows.append(row)
        done = len(rows)
        log.sample(done)
        if done % args.checkpoint == 0:
            part["resources_last_run"] = log.samples
            save()
        if not args.quiet and done % args.sample_every_scenes == 0:
            print(
                f"[scenes] {done}/{args.scenes} failed={sum(not r['ok'] for r in rows)} "
                f"resampled={sum(r.get('placement_attempt', 0) > 0 for r in rows)} "
                f"last={row['seconds']:.1f}s rss={log.samples[-1]['rss_mib']:.0f}MiB",
                flush=True,
            )
    log.sample(len(rows), force=True)
    ok = [r for r in rows if r["ok"]]
    secs = [r["seconds"] for r in rows]
    part.update(
        complete=True,
        wall_s_last_run=round(time.perf_counter() - t_part, 1),
        resources_last_run=log.samples,
        summary={
            "scenes": len(rows),
            "unstable": len(rows) - len(ok),
            "unexpected_errors": sum(bool(r.get("unexpected")) for r in rows),
            "second_placement": sum(r["placement_attempt"] > 0 for r in ok),
            "placement_seeds_rejected": sum(r["placement_attempt"] for r in ok),
            "max_placement_attempt": max((r["placement_attempt"] for r in ok), default=0),
            "sampler_seed_limit": SCENE_ATTEMPTS,
            "redrops": sum(r["redrops"] for r in ok),
            "scenes_with_redrops": sum(r["redrops"] > 0 for r in ok),
            "seconds_mean": round(statistics.fmean(secs), 3) if secs else None,
            "seconds_median": round(statistics.median(secs), 3) if secs else None,
            "seconds_max": max(secs, default=None),
            "drift_mm_max": max((r["drift_mm"] for r in ok), default=None),
            "drift_mm_median": round(statistics.median([r["drift_mm"] for r in ok]), 4)
            if ok
            else None,
            "objects_mean": round(statistics.fmean([r["objects"] for r in rows]), 2)
            if rows
            else None,
            "resources": log.summary(),
        },
    )
    return part


def _dataset(args: argparse.Namespace) -> Path:
    from redsim.dataset import generate as gen

    root = args.out / "dataset"
    config = gen.GenerateConfig(scenes=args.dataset_scenes, seed=args.seed, height=120, width=160)
    gen.generate(root, config, workers=1, progress=False)
    return root


def run_episodes(args: argparse.Namespace, state: dict[str, Any], save: Any) -> dict[str, Any]:
    """Part 2: ``args.episodes`` episodes of the dataset-driven ViewpointEnv."""
    from redsim.envs import ViewpointEnv, ViewpointTaskConfig
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy

    part: dict[str, Any] = {"complete": False}
    state["episodes"] = part
    t0 = time.perf_counter()
    root = _dataset(args)
    part["dataset"] = {"path": str(root), "scenes": args.dataset_scenes, "resolution": "120x160"}
    part["dataset_s"] = round(time.perf_counter() - t0, 1)
    log = ResourceLog(args.episodes, args.sample_every_episodes, args.warmup)
    log.sample(0, force=True)
    sim = EmbodiedSimulator(root, ObservationConfig(num_points=1024))
    env = ViewpointEnv(sim, ViewpointTaskConfig(split="all"), seed=args.seed)
    policy = make_policy(args.env_policy, seed=args.seed)
    steps = successes = truncated = 0
    errors: list[dict[str, Any]] = []
    t_part = time.perf_counter()
    for ep in range(args.episodes):
        try:
            ts = env.reset()
            policy.reset(ts.observation, env)
            while not ts.last():
                ts = env.step(policy.act(ts.observation))
                steps += 1
            successes += env.success
            truncated += ts.discount == 1.0  # dm_env truncation keeps discount 1
        except Exception as exc:  # recorded; a fresh episode follows
            errors.append({"episode": ep, "error": _error(exc)})
            if len(errors) >= args.max_errors:
                part["aborted"] = f"{len(errors)} errors"
                break
        done = ep + 1
        log.sample(done)
        if not args.quiet and done % (10 * args.sample_every_episodes) == 0:
            print(
                f"[episodes] {done}/{args.episodes} steps={steps} errors={len(errors)} "
                f"rss={log.samples[-1]['rss_mib']:.0f}MiB",
                flush=True,
            )
    wall = time.perf_counter() - t_part
    done = args.episodes if "aborted" not in part else errors[-1]["episode"] + 1
    log.sample(done, force=True)
    part.update(
        complete=True,
        wall_s=round(wall, 1),
        resources=log.samples,
        errors=errors[:20],
        summary={
            "episodes": done,
            "policy": args.env_policy,
            "steps": steps,
            "steps_per_episode": round(steps / max(done, 1), 2),
            "success_rate": round(successes / max(done, 1), 4),
            "truncated": int(truncated),
            "errors": len(errors),
            "episodes_per_s": round(done / wall, 1) if wall > 0 else None,
            "resources": log.summary(),
        },
    )
    return part


def trial_records(out: Path) -> dict[str, dict[str, Any]]:
    """The latest record of each trial in ``out/trials.jsonl`` (a rerun error replaced)."""
    from redsim.benchmark.runner import RECORDS, read_records

    latest: dict[str, dict[str, Any]] = {}
    for rec in read_records(out / RECORDS):
        latest[rec["key"]] = rec
    return latest


def run_trials(args: argparse.Namespace, state: dict[str, Any], save: Any) -> dict[str, Any]:
    """Part 3: ``args.trials`` live trials in this process (run_benchmark, one worker)."""
    from redsim.benchmark.runner import BenchConfig, run_benchmark

    part: dict[str, Any] = {"complete": False}
    state["trials"] = part
    out = args.out / "trials"
    cfg = BenchConfig(
        args.trial_task,
        (args.trial_policy,),
        ("oracle",),
        ("oracle",),
        args.trials,
        height=120,
        width=160,
    )
    part["config"] = dataclasses.asdict(cfg)
    log = ResourceLog(args.trials, args.sample_every_trials, args.warmup)
    log.sample(0, force=True)
    seen = Counter[str]()
    t_part = time.perf_counter()

    def on_record(record: dict[str, Any]) -> None:
        seen["records"] += 1
        seen["ok" if record["physical_success"] else str(record["failure"])] += 1
        log.sample(seen["records"])
        if not args.quiet and seen["records"] % args.sample_every_trials == 0:
            print(
                f"[trials] {seen['records']} this run, rss={log.samples[-1]['rss_mib']:.0f}MiB "
                f"outcomes={dict(seen)}",
                flush=True,
            )

    try:
        summary = run_benchmark(cfg, out, workers=1, progress=False, on_record=on_record)
    except Exception as exc:  # recorded, not a crash of the soak
        part["error"] = _error(exc)
        summary = None
    wall = time.perf_counter() - t_part
    log.sample(seen["records"], force=True)
    latest = trial_records(out)
    outcomes = Counter(
        "success" if r["physical_success"] else str(r["failure"]) for r in latest.values()
    )
    errors = [
        {"key": r["key"], "error": str(r.get("error", ""))[:2000]}
        for r in latest.values()
        if r.get("failure") == "trial_error"
    ]
    totals = [float(r["timing"]["total"]) for r in latest.values() if r["timing"].get("total")]
    part.update(
        complete="error" not in part,
        wall_s_last_run=round(wall, 1),
        resources_last_run=log.samples,
        errors=errors[:20],
        summary={
            "trials": len(latest),
            "run_this_process": seen["records"],
            "outcomes": dict(outcomes.most_common()),
            "trial_errors": len(errors),
            "viewpoint_success": sum(bool(r["viewpoint_success"]) for r in latest.values()),
            "seconds_mean": round(statistics.fmean(totals), 3) if totals else None,
            "seconds_median": round(statistics.median(totals), 3) if totals else None,
            "benchmark_rows": summary["rows"] if summary else None,
            "resources": log.summary(),
        },
    )
    return part


# --------------------------------------------------------------------------- report


def _fmt_res(r: dict[str, Any]) -> tuple[str, str, str]:
    if not r:
        return "-", "-", "-"
    s, w, e = r["start"], r["warm"], r["end"]
    rss = (
        f"{s['rss_mib']:.0f} / {w['rss_mib']:.0f} (after {w['done']}) / {e['rss_mib']:.0f} "
        f"({r['rss_growth_pct']:+.1f} %)"
    )
    fds = f"{s['fds']} / {w['fds']} / {e['fds']}"
    thr = (
        f"{s['os_threads']} / {w['os_threads']} / {e['os_threads']} "
        f"(Python {s['py_threads']} / {e['py_threads']})"
    )
    return rss, fds, thr


def scene_notes(part: dict[str, Any]) -> list[str]:
    """Facts about the hardest slots, the rejected first seeds and the RSS steps."""
    rows = part["rows"]
    out = []
    slow = max(rows, key=lambda r: r["seconds"])
    out.append(
        f"Slowest slot: {slow['slot']} ({slow['objects']} objects), {slow['seconds']:.0f} s"
        + (
            f", accepted at placement seed index {slow['placement_attempt']} "
            f"({slow['drops']} drops in the accepted placement)."
            if slow["ok"]
            else f", not settled: {slow['error'][:200]}"
        )
    )
    reasons = [r for r in rows if r.get("first_seed_reason")]
    if reasons:
        kinds = Counter(
            "an object could not be placed in 12 drops"
            if "could not place" in r["first_seed_reason"]
            else "the settled scene drifted when rebuilt"
            if "drifts" in r["first_seed_reason"]
            else "other"
            for r in reasons
        )
        drifts = [
            r["first_seed_reason"].split("drifts ")[1].split(" in")[0]
            for r in reasons
            if "drifts " in r["first_seed_reason"]
        ]
        out.append(
            f"Why the slot's own seed was rejected, for the first {len(reasons)} resampled "
            "slots (that seed sampled again alone: the sampler keeps no message): "
            + ", ".join(f"{k} ({v})" for k, v in kinds.most_common())
            + (f"; the drifts: {', '.join(drifts)}." if drifts else ".")
        )
    res = part.get("resources_last_run") or []
    steps = []
    for a, b in itertools.pairwise(res):
        seg = rows[a["done"] : b["done"]]
        if seg:
            worst = max(seg, key=lambda r: r["seconds"])
            steps.append((b["rss_mib"] - a["rss_mib"], a["done"], b["done"], worst))
    steps.sort(key=lambda t: -t[0])
    if steps:
        out.append(
            "The sampler's RSS (no goal is set for it) rose in steps; the largest: "
            + "; ".join(
                f"{d:+.0f} MiB over slots {a}-{b - 1} (its slowest: slot {w['slot']}, "
                f"{w['seconds']:.0f} s, {w.get('drops', '-')} drops)"
                for d, a, b, w in steps[:4]
            )
            + "."
        )
    return [" ".join(out)]


def trial_notes(out: Path) -> str:
    """Failed trials by target object, with whether the target was achievable."""
    if not (out / "trials.jsonl").is_file():
        return ""
    fails = Counter(
        (r["target"]["name"], str(r["failure"]), bool(r["target"]["achievable"]))
        for r in trial_records(out).values()
        if not r["physical_success"] and r.get("target")
    )
    if not fails:
        return ""
    return (
        " Failures by target: "
        + ", ".join(
            f"{name} {failure} {n} ({'achievable' if ach else 'not achievable: no oracle grasp'})"
            for (name, failure, ach), n in fails.most_common()
        )
        + "."
    )


def markdown(state: dict[str, Any], args: argparse.Namespace) -> str:
    info, commit = state["machine"], state["commit"]
    note = f" ({args.machine_note})" if args.machine_note else ""
    lines = [
        "## Soak (`benchmarks/soak.py`, issue 16)",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores{note}, "
        f"one process, one worker; commit `{commit}`, {info['date']}. "
        f"Scene seed {args.seed}; total wall time {state.get('wall_s', 0) / 60:.0f} min.",
        "",
    ]
    asked = {"scenes": 1000, "episodes": 10000, "trials": 500}
    ran = {"scenes": args.scenes, "episodes": args.episodes, "trials": args.trials}
    reduced = [
        f"{p} {ran[p]} of {asked[p]}" for p in PARTS if p in args.parts and ran[p] < asked[p]
    ]
    skipped = [p for p in PARTS if p not in args.parts]
    if reduced or skipped:
        lines += [
            "Reduced from the issue's sizes: "
            + "; ".join(reduced + [f"{p} not run" for p in skipped])
            + ".",
            "",
        ]
    sc = state.get("scenes", {}).get("summary")
    if sc:
        lines += [
            f"**Scenes** ({sc['scenes']} red_clutter-like slots, 3..8 of the 17 objects, through "
            "`sample_scene_with_retries`: settling, support, penetration and the 3 s / 2 mm drift "
            f"check, up to {sc['sampler_seed_limit']} placement seeds per slot):",
            "",
            "| scenes | unstable (sampler gave up) | needed a 2nd placement seed | placement seeds "
            "rejected | max seed index | drops redone (in scenes) | s/scene mean / median / max "
            "| drift of the accepted scenes, median / max [mm] |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|",
            f"| {sc['scenes']} | {sc['unstable']} | {sc['second_placement']} | "
            f"{sc['placement_seeds_rejected']} | {sc['max_placement_attempt']} | "
            f"{sc['redrops']} ({sc['scenes_with_redrops']}) | {sc['seconds_mean']:.2f} / "
            f"{sc['seconds_median']:.2f} / {sc['seconds_max']:.1f} | "
            f"{sc['drift_mm_median']:.3f} / {sc['drift_mm_max']:.3f} |",
            "",
        ]
    lines += [
        "**Resources** (start / after warm-up (first "
        f"{100 * args.warmup:.0f} % of the part's items) / end of each part; RSS in MiB):",
        "",
        "| part | items | wall [min] | RSS start / warm / end (growth after warm-up) | "
        "RSS slope after warm-up [MiB per 1000] | open fds | OS threads | errors |",
        "|---|---:|---:|---|---:|---|---|---:|",
    ]
    for name in PARTS:
        p = state.get(name, {})
        s = p.get("summary")
        if not s:
            continue
        res = s["resources"]
        rss, fds, thr = _fmt_res(res)
        items = s.get(name, s.get("trials"))
        wall = p.get("wall_s", p.get("wall_s_last_run", 0)) / 60
        errs = s.get("errors", s.get("trial_errors", s.get("unexpected_errors", 0)))
        slope = res.get("rss_slope_mib_per_1000")
        lines.append(
            f"| {name} | {items} | {wall:.1f} | {rss} | "
            f"{'-' if slope is None else f'{slope:+.2f}'} | {fds} | {thr} | {errs} |"
        )
    ep = state.get("episodes", {}).get("summary")
    tr = state.get("trials", {}).get("summary")
    if sc:
        lines += ["", *scene_notes(state["scenes"])]
    if ep:
        lines += [
            "",
            f"Episodes: `ViewpointEnv` over a generated {state['episodes']['dataset']['scenes']}-"
            f"scene 120 x 160 dataset, policy `{ep['policy']}`, {ep['steps']} steps "
            f"({ep['steps_per_episode']:.1f} per episode, {ep['episodes_per_s']:.0f} episodes/s), "
            f"success {100 * ep['success_rate']:.1f} %, {ep['errors']} errors.",
        ]
    if tr:
        cfgt = state["trials"]["config"]
        outcomes = ", ".join(f"{k} {v}" for k, v in tr["outcomes"].items())
        lines += [
            "",
            f"Trials: `{cfgt['task']}`, policy `{cfgt['policies'][0]}`, detector and planner "
            f"`oracle`, live rendering {cfgt['height']} x {cfgt['width']}, through "
            f"`run_benchmark` with one worker (in this process); {tr['seconds_mean']:.1f} s "
            f"per trial (mean). Outcomes: {outcomes}; trial errors {tr['trial_errors']}."
            + trial_notes(args.out / "trials"),
        ]
    lines += ["", "Goals:"]
    if sc:
        verdict = "**reached**" if sc["unstable"] == 0 else "**not reached**"
        lines.append(
            f"- 0 unstable scenes of {sc['scenes']}: {verdict}, {sc['unstable']} could not be "
            f"brought to rest; {sc['second_placement']} needed a second placement seed."
        )
    for name, s in (("episodes", ep), ("trials", tr)):
        if s and s["resources"]:
            g = s["resources"]["rss_growth_pct"]
            verdict = "**reached**" if g < 10 else "**not reached**"
            lines.append(
                f"- RSS grows < 10 % after warm-up over the {name}: {verdict}, {g:+.1f} %."
            )
    combined = state.get("combined")
    if combined:
        g = combined["rss_growth_pct"]
        lines.append(
            f"- For reference, across both parts of the one process: RSS from after the "
            f"episodes' warm-up ({combined['warm_rss_mib']:.0f} MiB) to the end of the trials "
            f"({combined['end_rss_mib']:.0f} MiB) {g:+.1f} % ({'under' if g < 10 else 'over'} "
            "10 %); this includes the trials' own start-up (renderer, GL context, physics), "
            "which the per-part figures leave in the warm-up."
        )
    working = [r for r in state.get("runs", []) if r["parts"]]
    if len(working) > 1:
        lines += [
            "",
            f"The parts ran in {len(working)} processes (resumed): "
            + "; ".join(f"{', '.join(r['parts'])} (pid {r['pid']})" for r in working)
            + ". Each part's resource figures are those of the process that finished it.",
        ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=10000)
    parser.add_argument("--trials", type=int, default=500)
    parser.add_argument("--parts", default=",".join(PARTS), help="comma-separated subset")
    parser.add_argument("--seed", type=int, default=7001, help="scene seed (red_clutter's)")
    parser.add_argument("--out", type=Path, default=Path("out/soak"))
    parser.add_argument("--resume", action="store_true", help="keep finished parts in OUT")
    parser.add_argument("--env-policy", default="random")
    parser.add_argument("--dataset-scenes", type=int, default=3)
    parser.add_argument("--trial-task", default="single_object")
    parser.add_argument("--trial-policy", default="initial")
    parser.add_argument("--warmup", type=float, default=WARMUP_DEFAULT)
    parser.add_argument("--sample-every-scenes", type=int, default=10)
    parser.add_argument("--sample-every-episodes", type=int, default=100)
    parser.add_argument("--sample-every-trials", type=int, default=10)
    parser.add_argument("--checkpoint", type=int, default=10, help="save every N scenes")
    parser.add_argument("--explain-resamples", type=int, default=10)
    parser.add_argument("--max-errors", type=int, default=100)
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--machine-note", default="", help="e.g. other work sharing the cores")
    parser.add_argument("--no-write", action="store_true", help="leave RESULTS.md alone")
    args = parser.parse_args()
    args.parts = tuple(p for p in args.parts.split(",") if p)
    if unknown := set(args.parts) - set(PARTS):
        parser.error(f"unknown parts {sorted(unknown)}; valid: {', '.join(PARTS)}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim import io

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "soak.json"
    config = {
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in vars(args).items()
        if k not in ("resume", "quiet", "no_write", "machine_note")
    }
    state: dict[str, Any] = {}
    if args.resume and path.is_file():
        previous = json.loads(path.read_text())
        if previous.get("config") != json.loads(json.dumps(config)):
            raise SystemExit(f"{path} holds a soak with other settings; use another --out")
        state = previous
        if "runs" not in state:  # a file of the first version: one run of every part in it
            state["runs"] = [
                {
                    "pid": state.get("pid"),
                    "commit": state.get("commit"),
                    "started": state.get("started"),
                    "wall_s": state.get("wall_s", 0.0),
                    "parts": [p for p in PARTS if state.get(p, {}).get("complete")],
                }
            ]
        for name in PARTS:  # an unfinished part starts again (scenes keep their rows)
            if name in state and not state[name].get("complete") and name != "scenes":
                del state[name]
    run: dict[str, Any] = {
        "pid": os.getpid(),
        "commit": git_commit(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "wall_s": 0.0,
        "parts": [],
    }
    state.setdefault("runs", []).append(run)
    state.update(config=config, machine=state.get("machine") or machine())
    state.setdefault("started", run["started"])

    def save() -> None:
        io.atomic_write_json(path, state)

    t0 = time.perf_counter()
    runners = {"scenes": run_scenes, "episodes": run_episodes, "trials": run_trials}
    for name in args.parts:
        if state.get(name, {}).get("complete"):
            print(f"[{name}] already complete in {path}", flush=True)
            continue
        print(f"[{name}] start {time.strftime('%H:%M:%S')}", flush=True)
        run["parts"].append(name)
        try:
            runners[name](args, state, save)
        except Exception as exc:  # one broken part does not lose the others
            state.setdefault(name, {})["error"] = _error(exc)
            print(f"[{name}] failed: {exc}", flush=True)
        run["wall_s"] = round(time.perf_counter() - t0, 1)
        save()
        print(f"[{name}] done {time.strftime('%H:%M:%S')}", flush=True)
    ep, tr = state.get("episodes", {}), state.get("trials", {})
    ep_res = ep.get("resources") or []
    tr_res = tr.get("resources_last_run") or []
    ep_warm_items = ep.get("summary", {}).get("resources", {}).get("warmup_items", 0)
    warm = next((s for s in ep_res if s["done"] >= ep_warm_items), None)
    if {"episodes", "trials"} <= set(run["parts"]):  # else an earlier run's figure stays
        state.pop("combined", None)
        if warm and tr_res:
            end = tr_res[-1]
            state["combined"] = {
                "warm_rss_mib": warm["rss_mib"],
                "end_rss_mib": end["rss_mib"],
                "rss_growth_pct": round(
                    100 * (end["rss_mib"] - warm["rss_mib"]) / warm["rss_mib"], 2
                ),
            }
    run["wall_s"] = round(time.perf_counter() - t0, 1)
    state["wall_s"] = round(sum(r["wall_s"] for r in state["runs"]), 1)
    state["commit"] = ", ".join(dict.fromkeys(r["commit"] for r in state["runs"] if r["parts"]))
    state["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    save()
    md = markdown(state, args)
    print(md, flush=True)
    if not args.no_write:
        compact = {
            k: v for k, v in state.items() if k not in PARTS
        }  # the per-scene rows stay in OUT/soak.json
        for name in PARTS:
            if name in state:
                compact[name] = {k: v for k, v in state[name].items() if k != "rows"}
        write_section("soak", md, compact)


if __name__ == "__main__":
    main()
