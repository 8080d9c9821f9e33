"""Issue 13's viewpoint table: DAgger students against the heuristics, paired, per protocol.

Usage:
  python benchmarks/viewpoint_table.py run --data data/red --runs runs/dagger \\
      [--seeds 0 1 2 3 4] [--steps 4000] [--parallel 2] [--protocol paper] [--all-targets]
  python benchmarks/viewpoint_table.py report --data data/red --runs runs/dagger

``run`` trains one ``redsim train viewpoint --policy pointnet-dagger`` run per seed
(``--threads`` torch threads each, default 1, ``--parallel`` at a time; every run resumes where it stopped,
finished runs are skipped). ``report`` plays the same 1,000 seeded test episodes
with every seed's best-validation checkpoint and with the baselines (``initial``,
``random``, ``top-down``, ``oracle-greedy``, ``info-gain``, ``info-gain-blind`` and
the shipped ``pointnet-a2c``), under the run's protocol, and writes

* the mean test success over seeds with a 95 % t interval, mean steps and training
  wall time;
* McNemar's exact test of every seed against each baseline on the same episodes
  (paired; the largest p over the seeds is the claim's p);
* each method under both protocols, with and without the achievable filter;
* info-gain's compute time per step;

to the ``viewpoint_<protocol>`` section of benchmarks/RESULTS.md and
results/viewpoint_<protocol>.json (the commit, the machine and the configs).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BASELINES = (
    "initial",
    "random",
    "top-down",
    "oracle-greedy",
    "oracle-path",
    "info-gain",
    "info-gain-blind",
)
SHIPPED = ("pointnet-a2c", "pointnet-dagger", "pointnet-dagger-a2c")
"""The shipped learned policies, evaluated beside the students (each with its own
grasp-at-cap setting; pointnet-a2c with the run's)."""
SHIPPED_ROWS = tuple(f"{name} (shipped)" for name in SHIPPED)
VARIANTS = {
    "pre": "before fine-tuning (the same seeds)",
    "nocap": "without grasping at the cap (the same checkpoints)",
    "argmax": "without the grasp threshold, argmax (the same checkpoints)",
}
"""Other evaluations of the student, each paired seed with seed against it."""
SETTINGS = (("paper", True), ("paper", False), ("released", True), ("released", False))


def _tag(protocol: str, achievable: bool) -> str:
    return f"{protocol}{'' if achievable else '-all'}"


def _variant(args: argparse.Namespace) -> str:
    """The run-name suffix of the non-default student settings."""
    out = "-path" if args.teacher == "oracle-path" else ""
    out += "-set" if args.labels == "set" else ""
    out += f"-b{args.beta_steps}" if args.beta_steps else ""
    out += f"-n{args.num_points}" if args.num_points else ""
    out += f"-f{args.focus_points}" if args.focus_points else ""
    out += f"-aux{args.aux_visibility:g}" if args.aux_visibility is not None else ""
    out += f"-m{args.goal_margin:g}" if args.goal_margin is not None else ""
    out += f"-l{args.lstm}" if args.lstm else ""
    out += "-ts" if args.target_stats else ""
    out += "-rgb" if args.cnn_inputs == "rgb+mask" else ""
    out += f"-z{args.size}" if args.size != "default" else ""
    out += "-greedy" if args.greedy_expert else ""
    out += f"-t{args.target_rule}" if args.target_rule else ""
    return out + (f"-c{args.crop}" if args.crop else "")


_ZERO_MEANS_SOMETHING = ("--aux-visibility", "--goal-margin")
"""Options whose 0 is a setting (not "off, the default"): passed whenever given."""


def _observation_options(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """The student's observation and network options (its fine-tuning shares them)."""
    return [
        ("--num-points", args.num_points),
        ("--focus-points", args.focus_points),
        ("--crop", args.crop),
        ("--target-stats", args.target_stats),
        ("--cnn-inputs", args.cnn_inputs),
        ("--lstm", args.lstm),
        ("--size", None if args.size == "default" else args.size),
    ]


def _teacher_options(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """The student's own options: its DAgger teacher, or (``--method *-il``) its expert."""
    return [
        ("--teacher", args.teacher),
        ("--labels", args.labels),
        ("--beta-steps", args.beta_steps),
        ("--aux-visibility", args.aux_visibility),
        ("--goal-margin", args.goal_margin),
        ("--expert", args.expert),
        ("--greedy-expert", args.greedy_expert or None),
        ("--eval-every", args.eval_every),
    ]


def _cli(options: list[tuple[str, Any]]) -> list[str]:
    """The given options as arguments (unset ones, and 0 where it means off, left out)."""
    out: list[str] = []
    for flag, value in options:
        if value is True:  # a switch
            out.append(flag)
        elif value is not None and (value != 0 or flag in _ZERO_MEANS_SOMETHING):
            out += [flag, str(value)]
    return out


def _student_flags(args: argparse.Namespace) -> str:
    """The student-variant options of a ``run`` / ``report`` command line, as given."""
    options = [
        *_observation_options(args),
        *_teacher_options(args),
        ("--target-rule", args.target_rule),
        ("--finetune", args.finetune),
    ]
    return "".join(f" {a}" for a in _cli(options))


def run_dir(args: argparse.Namespace, seed: int) -> Path:
    tag = _tag(args.protocol, not args.all_targets)
    return args.runs / f"{args.method}{_variant(args)}-{tag}-s{seed}"


def ft_dir(args: argparse.Namespace, seed: int) -> Path:
    """The run of seed ``seed``'s student fine-tuned by A2C (``--finetune``)."""
    d = run_dir(args, seed)
    return d.with_name(f"{d.name}-ft{args.finetune}")


def student_dir(args: argparse.Namespace, seed: int) -> Path:
    """The run the report scores as the student: the fine-tuned one with ``--finetune``."""
    return ft_dir(args, seed) if args.finetune else run_dir(args, seed)


def _commands(args: argparse.Namespace, s: int) -> list[tuple[Path, list[str]]]:
    """The runs of seed ``s`` still to do, in order: the DAgger student, then its
    fine-tuning (``--finetune`` A2C steps from the student's best checkpoint)."""
    common = [
        sys.executable, "-m", "redsim.cli", "train", "viewpoint", "--data", str(args.data),
        "--seed", str(s), "--threads", str(args.threads), "--quiet", "--protocol", args.protocol,
        "--sampling", args.sampling,
    ]  # fmt: skip
    common += _cli(_observation_options(args))
    if args.all_targets:
        common.append("--all-targets")
    common += _cli([("--target-rule", args.target_rule)])
    student = [*common, "--policy", args.method, "--out", str(run_dir(args, s))]
    if args.steps:
        student += ["--steps", str(args.steps)]
    student += _cli(_teacher_options(args))
    todo = []
    if not (run_dir(args, s) / "summary.json").is_file():
        todo.append((run_dir(args, s), student))
    if args.finetune and not (ft_dir(args, s) / "summary.json").is_file():
        kind = args.method.split("-")[0]
        tune = [
            *common, "--policy", f"{kind}-a2c", "--hparams", "finetune",
            "--init", str(run_dir(args, s) / "best.pt"), "--steps", str(args.finetune),
            "--out", str(ft_dir(args, s)),
        ]  # fmt: skip
        todo.append((ft_dir(args, s), tune))
    return todo


def cmd_run(args: argparse.Namespace) -> None:
    args.runs.mkdir(parents=True, exist_ok=True)
    threads = str(args.threads)
    env = dict(os.environ, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
    queue = {s: _commands(args, s) for s in args.seeds}
    todo = [s for s in args.seeds if queue[s]]
    running: dict[int, subprocess.Popen[bytes]] = {}
    failed = []

    def start(s: int) -> None:
        out, cmd = queue[s].pop(0)
        print(f"{time.strftime('%H:%M:%S')} start seed {s}: {' '.join(cmd[2:])}", flush=True)
        with open(args.runs / f"{out.name}.log", "ab") as log:
            running[s] = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env
            )

    while todo or running:
        for s, proc in list(running.items()):
            if proc.poll() is not None:
                del running[s]
                print(f"{time.strftime('%H:%M:%S')} seed {s}: rc {proc.returncode}", flush=True)
                if proc.returncode:
                    failed.append(s)
                elif queue[s]:  # the seed's next run (its fine-tuning)
                    start(s)
        while todo and len(running) < args.parallel:
            start(todo.pop(0))
        time.sleep(2.0)
    if failed:
        sys.exit(f"failed seeds: {failed}")


def _t_interval(values: list[float]) -> tuple[float, float]:
    import numpy as np
    from scipy import stats

    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return float(v.mean()), float("nan")
    half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return float(v.mean()), float(half)


def cmd_report(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(HERE))
    import numpy as np
    from _common import cached_eval, git_commit, machine, write_section

    from redsim.benchmark.report import mcnemar_exact
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import protocol_rules
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy
    from redsim.policies.learned import SHIPPED as SHIPPED_WEIGHTS
    from redsim.training import checkpoint as ckpt
    from redsim.training.evaluate import EvalConfig, evaluate_network, evaluate_policy

    sims: dict[tuple[int, str, int], EmbodiedSimulator] = {}

    def sim_for(n: int, sampling: str = "window", focus: int = 0) -> EmbodiedSimulator:
        if (n, sampling, focus) not in sims:
            sims[(n, sampling, focus)] = EmbodiedSimulator(
                args.data, ObservationConfig(num_points=n, sampling=sampling, focus_points=focus)
            )
        return sims[(n, sampling, focus)]

    from redsim.training.evaluate import EvalResult

    cache_dir = args.runs / "eval"
    cache_dir.mkdir(parents=True, exist_ok=True)

    def cache_path(tag: str, name: str) -> Path:
        clean = name.replace(" ", "_").replace("(", "").replace(")", "")
        return cache_dir / f"{tag}_{clean}_{args.episodes}_{args.eval_seed}.npz"

    def cached(tag: str, name: str, fn: Any, stamp: float = 0.0) -> EvalResult:
        """Per-episode outcomes, kept in ``runs/eval`` (deterministic: same episodes, same
        weights; a newer checkpoint than the file makes it stale)."""
        return cached_eval(cache_path(tag, name), fn, stamp)  # type: ignore[no-any-return]

    own = (args.protocol, not args.all_targets)
    results: dict[str, dict[str, Any]] = {}  # setting tag -> method -> per-episode outcome
    learned: list[dict[str, Any]] = []
    for s in args.seeds:
        d = student_dir(args, s)
        if (d / "summary.json").is_file():
            run = {"seed": s, "dir": d, **json.loads((d / "summary.json").read_text())}
            if args.finetune:  # the student before fine-tuning, and the time of both runs
                pre = json.loads((run_dir(args, s) / "summary.json").read_text())
                run["pre_dir"], run["pre_wall_s"] = run_dir(args, s), pre["wall_s"]
                run["pre_steps"] = pre["steps"]  # the student's (--steps), not the tuning's
            learned.append(run)
    ig_ms: dict[str, float] = {}
    for protocol, achievable in SETTINGS:
        tag = _tag(protocol, achievable)
        if args.own_only and (protocol, achievable) != own:
            continue
        cfg = EvalConfig(
            split="test",
            episodes=args.episodes,
            seed=args.eval_seed,
            episode=protocol_rules(protocol, achievable_only=achievable),
        )
        out: dict[str, Any] = {}
        gac, thr = args.grasp_at_cap, args.grasp_threshold
        sfx = "-gac" if gac else ""
        tsfx = f"-g{thr:g}" if thr is not None else ""
        for run in learned if not args.only else []:

            def learned_eval(
                best: Path, cfg: Any = cfg, rule: bool = gac, thr: float | None = thr
            ) -> EvalResult:
                payload = ckpt.load(best)
                net = ckpt.network_from_payload(payload)
                obs = payload["observation"]
                sim = sim_for(
                    int(obs["num_points"]),
                    obs.get("sampling", "window"),
                    int(obs.get("focus_points", 0)),
                )
                return evaluate_network(net, sim, cfg, grasp_at_cap=rule, grasp_threshold=thr)

            seed, best = run["seed"], run["dir"] / "best.pt"
            stamp = best.stat().st_mtime
            out[f"seed{seed}"] = cached(
                tag, f"{run['dir'].name}{sfx}{tsfx}", lambda b=best: learned_eval(b), stamp
            )
            if thr is not None:  # the same checkpoint, argmax
                out[f"argmax{seed}"] = cached(
                    tag, f"{run['dir'].name}{sfx}", lambda b=best: learned_eval(b, thr=None), stamp
                )
            if "pre_dir" in run:  # the student before fine-tuning
                pre = run["pre_dir"] / "best.pt"
                out[f"pre{seed}"] = cached(
                    tag, f"{run['pre_dir'].name}{sfx}{tsfx}", lambda b=pre: learned_eval(b),
                    pre.stat().st_mtime,
                )  # fmt: skip
            if gac:  # the same checkpoint without the rule
                out[f"nocap{seed}"] = cached(
                    tag, f"{run['dir'].name}{tsfx}", lambda b=best: learned_eval(b, rule=False),
                    stamp,
                )  # fmt: skip
        for name in SHIPPED if not args.only else ():
            shipped = make_policy(name)
            # pointnet-a2c follows the run's cap rule; the DAgger policies carry their own
            rule = gac if name == "pointnet-a2c" else bool(shipped.grasp_at_cap)
            g = shipped.grasp_threshold
            out[f"{name} (shipped)"] = cached(
                tag,
                f"{name}-shipped{'-gac' if rule else ''}{f'-g{g:g}' if g is not None else ''}",
                lambda cfg=cfg, shipped=shipped, rule=rule, g=g: evaluate_network(
                    shipped.net, sim_for(shipped.observation_config.num_points), cfg,
                    grasp_at_cap=rule, grasp_threshold=g,
                ),
                stamp=SHIPPED_WEIGHTS[name].stat().st_mtime,
            )  # fmt: skip
        for b in BASELINES:
            if args.only and b not in args.only:
                continue
            if (
                b.startswith("info-gain")
                and (protocol, achievable) != own
                and not args.only
                and not cache_path(tag, b).is_file()
            ):
                continue  # ~7 min per 1,000 episodes: the run's own setting (or --only) only
            pols: list[Any] = []

            privileged = ("oracle-greedy", "oracle-path", "info-gain")
            kw = {"delta": cfg.episode.delta} if b in privileged else {}

            def make(i: int, b: str = b, kw: dict[str, Any] = kw, pols: list[Any] = pols) -> Any:
                p = make_policy(b, seed=i, **kw)
                pols.append(p)
                return p

            t0 = time.perf_counter()
            n_pts = 1024 if b.startswith("info-gain") else 256
            out[b] = cached(
                tag,
                b,
                lambda make=make, n_pts=n_pts, cfg=cfg: evaluate_policy(make, sim_for(n_pts), cfg),
            )
            if b.startswith("info-gain"):
                timing = cache_dir / f"{tag}_{b}_ms_per_step.json"
                if pols:
                    steps = sum(p.steps for p in pols)
                    ms = 1000 * sum(p.seconds for p in pols) / max(steps, 1)
                    timing.write_text(json.dumps({"ms_per_step": ms, "steps": steps}))
                if timing.is_file():
                    ig_ms[f"{tag}/{b}"] = json.loads(timing.read_text())["ms_per_step"]
            print(
                f"{tag} {b}: {out[b].success_rate:.3f} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        results[tag] = out
        for k, v in out.items():
            print(
                f"{tag} {k}: success {v.success_rate:.3f}, steps {v.steps.mean():.2f}", flush=True
            )

    if args.only:
        return  # filled the cache only
    lines = [
        f"## Viewpoint policies: DAgger students, protocol `{_tag(*own)}` (`benchmarks/viewpoint_table.py`)",
        "",
        f"Commit `{git_commit()}`, {machine()['cpu']}, {machine()['cores']} cores, {machine()['date']}. "
        f"Data `{args.data}`; the same {args.episodes} seeded test episodes (seed {args.eval_seed}) for "
        "every row; learned rows: each seed's best-validation checkpoint, greedy.",
        "",
    ]
    summary: dict[str, Any] = {}
    for tag, out in results.items():
        seeds = [k for k in out if k.startswith("seed")]
        rates = [out[k].success_rate for k in seeds]
        row: dict[str, Any] = {}
        if seeds:
            mean, half = _t_interval(rates)
            row["dagger"] = {
                "mean": mean,
                "ci95_half": half,
                "per_seed": dict(zip(seeds, rates, strict=True)),
                "mean_steps": float(np.mean([out[k].steps.mean() for k in seeds])),
            }
            row["paired"] = {}
            for b in (*BASELINES, *SHIPPED_ROWS):
                if b not in out:
                    continue
                ps, wins = [], []
                for k in seeds:
                    a, c = out[k].success, out[b].success
                    ps.append(mcnemar_exact(int((a & ~c).sum()), int((c & ~a).sum())))
                    wins.append((int((a & ~c).sum()), int((c & ~a).sum())))
                row["paired"][b] = {"max_p": max(ps), "p": ps, "only_student_only_baseline": wins}
            row["variants"] = {}
            for prefix in VARIANTS:
                keys = [f"{prefix}{k[4:]}" for k in seeds if f"{prefix}{k[4:]}" in out]
                if not keys:
                    continue
                vm, vh = _t_interval([out[k].success_rate for k in keys])
                ps, wins = [], []
                for k in seeds:
                    a, c = out[k].success, out[f"{prefix}{k[4:]}"].success
                    wins.append((int((a & ~c).sum()), int((c & ~a).sum())))
                    ps.append(mcnemar_exact(*wins[-1]))
                row["variants"][prefix] = {
                    "mean": vm, "ci95_half": vh,
                    "per_seed": {k: out[k].success_rate for k in keys},
                    "mean_steps": float(np.mean([out[k].steps.mean() for k in keys])),
                    "paired": {"max_p": max(ps), "p": ps, "only_student_only_baseline": wins},
                }  # fmt: skip
        row["baselines"] = {
            b: {"success": out[b].success_rate, "ci95_half": out[b].summary()["success_ci95"],
                "mean_steps": float(out[b].steps.mean())}
            for b in out if not b.startswith(("seed", *VARIANTS))
        }  # fmt: skip
        summary[tag] = row
    if _tag(*own) in summary:
        row = summary[_tag(*own)]
        lines += [
            "| policy | test success | mean steps | paired vs the student (McNemar, max p over seeds; only student / only baseline, summed) |",
            "|---|---|---:|---|",
        ]
        if "dagger" in row:
            d = row["dagger"]
            per = ", ".join(f"{v:.3f}" for v in d["per_seed"].values())
            wall = np.mean([r["wall_s"] + r.get("pre_wall_s", 0.0) for r in learned]) / 60
            name = (
                f"{args.method}{_variant(args)}"
                + (f" + A2C fine-tuning ({args.finetune} steps)" if args.finetune else "")
                + (", grasping at the cap" if args.grasp_at_cap else "")
                + (
                    f", grasp threshold {args.grasp_threshold:g}"
                    if args.grasp_threshold is not None
                    else ""
                )
            )
            lines.append(
                f"| {name} ({len(d['per_seed'])} seeds; {wall:.1f} min wall of training each, one torch thread) | "
                f"**{d['mean']:.3f}** +- {d['ci95_half']:.3f} (95 % t; seeds {per}) | {d['mean_steps']:.2f} | - |"
            )
        for prefix, b in row.get("variants", {}).items():
            per = ", ".join(f"{v:.3f}" for v in b["per_seed"].values())
            w = b["paired"]["only_student_only_baseline"]
            lines.append(
                f"| {args.method}{_variant(args)}, {VARIANTS[prefix]} | "
                f"{b['mean']:.3f} +- {b['ci95_half']:.3f} (95 % t; seeds {per}) | {b['mean_steps']:.2f} | "
                f"p <= {b['paired']['max_p']:.2g} ({sum(x[0] for x in w)} / {sum(x[1] for x in w)}; seed with seed) |"
            )
        for b, v in row["baselines"].items():
            pair = row.get("paired", {}).get(b)
            ptxt = "-"
            if pair:
                a_only = sum(w[0] for w in pair["only_student_only_baseline"])
                b_only = sum(w[1] for w in pair["only_student_only_baseline"])
                ptxt = f"p <= {pair['max_p']:.2g} ({a_only} / {b_only})"
            lines.append(
                f"| {b} | {v['success']:.3f} +- {v['ci95_half']:.3f} (95 % Wilson) | {v['mean_steps']:.2f} | {ptxt} |"
            )
    if len(summary) > 1:
        lines += [
            "",
            "Every method under both protocols, with and without the achievable filter "
            f"(the students were trained under `{_tag(*own)}`):",
            "",
            "| setting | "
            + " | ".join(["student (mean over seeds)", *BASELINES, *SHIPPED_ROWS])
            + " |",
            "|---|" + "---:|" * (len(BASELINES) + 1 + len(SHIPPED_ROWS)),
        ]
        for tag, row in summary.items():
            cells = [f"{row['dagger']['mean']:.3f}" if "dagger" in row else "-"]
            cells += [
                f"{row['baselines'][b]['success']:.3f}" if b in row["baselines"] else "-"
                for b in (*BASELINES, *SHIPPED_ROWS)
            ]
            lines.append(f"| {tag} | " + " | ".join(cells) + " |")
    if ig_ms:
        lines += ["", "info-gain compute per step (map update and gains, one core): "
                  + ", ".join(f"{k} {v:.0f} ms" for k, v in ig_ms.items()) + "."]  # fmt: skip
    lines += [
        "",
        "```bash",
        f"python benchmarks/viewpoint_table.py run --data {args.data} --runs {args.runs} "
        f"--seeds {' '.join(map(str, args.seeds))} --protocol {args.protocol}"
        + (" --all-targets" if args.all_targets else "")
        + _student_flags(args)
        + (
            f" --steps {steps}"
            if (
                steps := args.steps
                or (learned[0].get("pre_steps", learned[0]["steps"]) if learned else 0)
            )
            else ""
        ),
        f"python benchmarks/viewpoint_table.py report --data {args.data} --runs {args.runs} "
        f"--protocol {args.protocol}"
        + (" --all-targets" if args.all_targets else "")
        + (" --grasp-at-cap" if args.grasp_at_cap else "")
        + (
            f" --grasp-threshold {args.grasp_threshold:g}"
            if args.grasp_threshold is not None
            else ""
        )
        + _student_flags(args),
        "```",
    ]
    payload = {
        "commit": git_commit(),
        "machine": machine(),
        "data": str(args.data),
        "episodes": args.episodes,
        "eval_seed": args.eval_seed,
        "summary": summary,
        "info_gain_ms_per_step": ig_ms,
        "runs": [{k: v for k, v in r.items() if k not in ("dir", "pre_dir")} for r in learned],
    }
    ft = f"-ft{args.finetune}" if args.finetune else ""
    ft += "-gac" if args.grasp_at_cap else ""
    ft += f"-g{args.grasp_threshold:g}" if args.grasp_threshold is not None else ""
    write_section(f"viewpoint_{_tag(*own)}{_variant(args)}{ft}", "\n".join(lines), payload)
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "report"):
        p = sub.add_parser(name)
        p.add_argument("--data", type=Path, required=True)
        p.add_argument("--runs", type=Path, default=ROOT / "runs" / "dagger")
        p.add_argument("--method", default="pointnet-dagger")
        p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
        p.add_argument("--steps", type=int, default=None)
        p.add_argument("--parallel", type=int, default=2)
        p.add_argument(
            "--threads", type=int, default=1,
            help="torch threads per run (--parallel 1 --threads 2: one run on both cores)",
        )  # fmt: skip
        p.add_argument("--protocol", default="paper", choices=("paper", "released"))
        p.add_argument("--all-targets", action="store_true")
        p.add_argument(
            "--target-rule", default=None, choices=("least", "released", "random"),
            help="the students' training target rule, overriding the protocol's (reports "
            "still score under each protocol's own rule)",
        )  # fmt: skip
        p.add_argument("--sampling", default="window", choices=("window", "fresh"))
        p.add_argument(
            "--teacher", default=None, choices=("oracle-greedy", "oracle-path"),
            help="DAgger teacher (default: the trainer's, oracle-greedy)",
        )  # fmt: skip
        p.add_argument("--num-points", type=int, default=None, help="student points per view")
        p.add_argument("--labels", default=None, choices=("one", "set"), help="DAgger labels")
        p.add_argument("--lstm", type=int, default=0, help="the student's LSTM units (0: none)")
        p.add_argument(
            "--size", default="default", choices=("default", "paper", "released"),
            help="the student's network size (run-name suffix -z<size> unless default)",
        )  # fmt: skip
        p.add_argument("--beta-steps", type=int, default=None, help="DAgger beta schedule")
        p.add_argument("--crop", type=int, default=0, help="the student's target crop (0: none)")
        p.add_argument(
            "--cnn-inputs",
            default=None,
            choices=("depth+mask", "rgb+mask"),
            help="--method cnn-dagger: the images the CNN reads (default depth+mask)",
        )
        p.add_argument("--focus-points", type=int, default=0, help="the student's focus points")
        p.add_argument(
            "--target-stats", action="store_true", help="the student reads the target statistics"
        )
        p.add_argument(
            "--aux-visibility", type=float, default=None, help="DAgger's auxiliary psi loss weight"
        )
        p.add_argument(
            "--goal-margin", type=float, default=None, help="DAgger oracle-path goal margin"
        )
        p.add_argument(
            "--expert", type=Path, default=None,
            help="--method *-il: the RL checkpoint to imitate (e.g. the shipped weights' file)",
        )  # fmt: skip
        p.add_argument(
            "--greedy-expert", action="store_true",
            help="--method *-il: the expert acts greedily, with its checkpoint's grasp settings",
        )  # fmt: skip
        p.add_argument(
            "--eval-every", type=int, default=None,
            help="gradient steps between validations (the learning curve's resolution)",
        )  # fmt: skip
        p.add_argument(
            "--grasp-at-cap", action="store_true",
            help="report: the learned policies grasp with their last allowed action",
        )  # fmt: skip
        p.add_argument(
            "--grasp-threshold", type=float, default=None,
            help="report: the students grasp only above this grasp probability "
            "(else their most probable move); the argmax rule is reported beside it",
        )  # fmt: skip
        p.add_argument(
            "--finetune", type=int, default=0,
            help="A2C steps of RL fine-tuning after each student (0: none); the report "
            "scores the fine-tuned runs",
        )  # fmt: skip
        p.add_argument("--episodes", type=int, default=1000)
        p.add_argument("--eval-seed", type=int, default=2020)
        p.add_argument("--own-only", action="store_true", help="report: the run's protocol only")
        p.add_argument(
            "--only",
            nargs="+",
            default=[],
            help="report: evaluate these baselines into the cache only",
        )
    args = parser.parse_args()
    cmd_run(args) if args.command == "run" else cmd_report(args)


if __name__ == "__main__":
    main()
