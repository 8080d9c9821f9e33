"""`redsim train viewpoint`: one training run in a folder, resumable, with logs.

A run folder holds:

* ``config.json``: the :class:`TrainConfig`, the git commit, library versions;
* ``checkpoint.pt``: the latest state (written atomically at every evaluation and
  every ``checkpoint_every_s`` seconds); a run started again on the same folder
  resumes from it and continues exactly as if it had not stopped;
* ``best.pt``: the weights with the best validation success so far (model selection;
  between equal success rates, the higher mean return: on a small validation set many
  evaluations tie, often all at 0 early on, and the first of them is the untrained net);
* ``final.pt``: the weights at the end;
* ``train.csv`` (training statistics), ``eval.csv`` (periodic validation), both
  rewritten atomically, and ``summary.json`` at the end.

Methods: ``pointnet-a2c`` and ``cnn-a2c`` (A2C, ``steps`` = environment steps),
``pointnet-il`` and ``cnn-il`` (behaviour cloning on successful trajectories of an
``expert`` checkpoint, ``steps`` = gradient steps; see :mod:`redsim.training.imitation`),
``pointnet-dagger`` and ``cnn-dagger`` (DAgger with a privileged teacher,
``oracle-greedy`` or ``oracle-path``, ``steps`` = gradient steps; see
:mod:`redsim.training.dagger`).
"""

from __future__ import annotations

import csv
import dataclasses
import io as _io
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from redsim import io, provenance
from redsim.envs.simulator import EmbodiedSimulator
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointTaskConfig
from redsim.episode.rules import EpisodeRules, protocol_rules
from redsim.errors import InvalidValueError, UnknownNameError
from redsim.observation import ObservationConfig
from redsim.policies.networks import ActorCritic, NetworkConfig, build_network, network_config
from redsim.training import checkpoint as ckpt
from redsim.training.a2c import CPU_RECIPE, HPARAMS, A2CConfig, A2CLearner
from redsim.training.dagger import DAggerConfig, DAggerLearner
from redsim.training.evaluate import EvalConfig, evaluate_network
from redsim.training.imitation import BCLearner, ILConfig

METHODS = (
    "pointnet-a2c",
    "cnn-a2c",
    "pointnet-il",
    "cnn-il",
    "pointnet-dagger",
    "cnn-dagger",
)


def method_kind(method: str) -> tuple[str, str]:
    """(network kind, algorithm) of a method name, e.g. ``("pointnet", "a2c")``."""
    if method not in METHODS:
        raise UnknownNameError("training method", method, METHODS)
    kind, algo = method.split("-")
    return kind, algo


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (stored in ``config.json``)."""

    method: str = "pointnet-a2c"
    """One of :data:`METHODS`."""
    data: str = ""
    """Dataset folder (RED format)."""
    seed: int = 0
    steps: int = 400_000
    """A2C: environment steps; IL and DAgger: gradient steps."""
    size: str = "default"
    """Network size: ``default`` (CPU) or ``paper``."""
    lstm: int = 0
    """LSTM units after the global feature (0: none; the released code: 1024)."""
    crop: int = 0
    """Side of the target crop a PointNet also sees (0: none;
    :attr:`redsim.policies.networks.PointNetConfig.crop_size`)."""
    target_stats: bool = False
    """A PointNet also reads the statistics of the target mask's outline
    (:attr:`redsim.policies.networks.PointNetConfig.target_stats`)."""
    cnn_inputs: str = ""
    """The images a CNN reads (:data:`redsim.policies.networks.CNN_INPUTS`); empty: its
    size's (``rgb+mask`` for ``released``, else ``depth+mask``)."""
    num_points: int = 256
    """Points per observation (paper: 3000)."""
    sampling: str = "window"
    """How the simulator draws them: ``window`` (a window of a cached permutation) or
    ``fresh`` (anew from all valid pixels each step, as the released code)."""
    focus_points: int = 0
    """How many of the points are drawn from the target's neighbourhood
    (:attr:`redsim.observation.ObservationConfig.focus_points`; 0: none)."""
    episode: EpisodeRules = dataclasses.field(default_factory=EpisodeRules)
    """Start view, target, delta and step cap of the training and validation episodes."""
    a2c: A2CConfig = dataclasses.field(default_factory=lambda: CPU_RECIPE)
    """A2C settings: the CPU recipe by default, ``HPARAMS["paper"]`` the released code's."""
    il: ILConfig = dataclasses.field(default_factory=ILConfig)
    dagger: DAggerConfig = dataclasses.field(default_factory=DAggerConfig)
    eval_every: int = 25_000
    """Validation every this many steps (env steps for A2C, gradient steps for IL)."""
    eval_episodes: int = 200
    eval_seed: int = 2020
    checkpoint_every_s: float = 120.0
    """Also checkpoint when this much wall time passed since the last one [s]."""
    threads: int = 0
    """torch threads (0: leave torch's default)."""
    init: str = ""
    """A checkpoint whose network weights start the run (same network and observation
    settings; e.g. a DAgger student fine-tuned by A2C); empty: a fresh network."""

    def __post_init__(self) -> None:
        method_kind(self.method)
        if self.steps < 1 or self.eval_every < 1:
            raise InvalidValueError("steps and eval_every must be >= 1")
        if self.threads < 0:
            raise InvalidValueError("threads must be >= 0")
        self.network()  # validates size, lstm and crop

    @property
    def kind(self) -> str:
        return method_kind(self.method)[0]

    def network(self) -> NetworkConfig:
        return network_config(
            self.kind, self.size, self.lstm, self.crop, self.target_stats, self.cnn_inputs
        )

    @property
    def algorithm(self) -> str:
        return method_kind(self.method)[1]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        data = dict(data)
        a2c = A2CConfig(**data.pop("a2c", {}))
        il = ILConfig(**data.pop("il", {}))
        dagger = DAggerConfig(**data.pop("dagger", {}))
        episode = dict(data.pop("episode", {}))
        for key in ("delta", "achievable_only"):  # runs saved before EpisodeRules
            if key in data:
                episode[key] = data.pop(key)
        return cls(a2c=a2c, il=il, dagger=dagger, episode=EpisodeRules(**episode), **data)

    def observation(self) -> ObservationConfig:
        return ObservationConfig(
            num_points=self.num_points, sampling=self.sampling, focus_points=self.focus_points
        )

    def task(self, split: str = "train") -> ViewpointTaskConfig:
        return ViewpointTaskConfig(
            split=split, episode=self.episode, **self.network().simulator_inputs
        )

    def eval_config(self, split: str = "val", episodes: int | None = None) -> EvalConfig:
        return EvalConfig(
            split=split,
            episodes=episodes or self.eval_episodes,
            seed=self.eval_seed,
            episode=self.episode,
        )


# Defaults per algorithm where they differ from TrainConfig's (A2C: env steps; IL, DAgger:
# gradient steps).
_ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    "a2c": {},
    "il": {"steps": 250, "eval_every": 250},
    "dagger": {"steps": 4000, "eval_every": 250},
}


def make_config(
    method: str,
    *,
    data: str,
    seed: int = 0,
    steps: int | None = None,
    size: str = "default",
    hparams: str = "default",
    lstm: int = 0,
    crop: int = 0,
    target_stats: bool = False,
    cnn_inputs: str = "",
    num_points: int | None = None,
    delta: float | None = None,
    num_envs: int | None = None,
    lr: float | None = None,
    eval_every: int | None = None,
    eval_episodes: int | None = None,
    expert: str = "",
    trajectories: int | None = None,
    greedy_expert: bool | None = None,
    threads: int = 0,
    protocol: str = "paper",
    achievable_only: bool = True,
    target_rule: str | None = None,
    sampling: str = "window",
    focus_points: int = 0,
    teacher: str | None = None,
    labels: str | None = None,
    beta_steps: int | None = None,
    aux_visibility: float | None = None,
    move_cost: float | None = None,
    goal_margin: float | None = None,
    init: str = "",
) -> TrainConfig:
    """A :class:`TrainConfig` from the CLI's options (``None``: the method's default).

    ``protocol`` (``paper`` or ``released``) and ``achievable_only`` set the episode
    rules (:func:`redsim.episode.rules.protocol_rules`); ``delta`` and ``target_rule``
    (``least``, ``released`` or ``random``) override the protocol's."""
    _, algo = method_kind(method)
    base = TrainConfig(
        method=method,
        data=data,
        seed=seed,
        size=size,
        lstm=lstm,
        crop=crop,
        target_stats=target_stats,
        cnn_inputs=cnn_inputs,
        threads=threads,
        episode=protocol_rules(protocol, achievable_only=achievable_only, target_rule=target_rule),
        sampling=sampling,
        focus_points=focus_points,
        init=init,
    )
    over: dict[str, Any] = dict(_ALGO_DEFAULTS[algo])
    for key, value in (
        ("steps", steps),
        ("num_points", num_points),
        ("eval_every", eval_every),
        ("eval_episodes", eval_episodes),
    ):
        if value is not None:
            over[key] = value
    if delta is not None:
        over["episode"] = dataclasses.replace(base.episode, delta=delta)
    if hparams not in HPARAMS:
        raise UnknownNameError("A2C hyper-parameter set", hparams, HPARAMS)
    a2c, il, dagger = HPARAMS[hparams], base.il, base.dagger
    if algo != "dagger" and (teacher, labels, beta_steps, goal_margin) != (None,) * 4:
        raise InvalidValueError(
            "--teacher, --labels, --beta-steps and --goal-margin are for the DAgger methods "
            "(*-dagger)"
        )
    if algo != "a2c" and move_cost is not None:
        raise InvalidValueError("--move-cost is for the A2C methods (*-a2c)")
    if algo != "il" and (expert or trajectories is not None or greedy_expert is not None):
        raise InvalidValueError(
            "--expert, --trajectories and --greedy-expert are for the imitation methods (*-il)"
        )
    if algo == "dagger":
        dagger_over: dict[str, Any] = {
            "num_envs": num_envs,
            "lr": lr,
            "teacher": teacher,
            "labels": labels,
            "beta_steps": beta_steps,
            "aux_visibility_coef": aux_visibility,
            "goal_margin": goal_margin,
        }
        dagger = dataclasses.replace(
            dagger, **{k: v for k, v in dagger_over.items() if v is not None}
        )
    elif algo == "a2c":
        a2c_over: dict[str, Any] = {
            "num_envs": num_envs,
            "lr": lr,
            "aux_visibility_coef": aux_visibility,
            "move_cost": move_cost,
        }
        a2c = dataclasses.replace(a2c, **{k: v for k, v in a2c_over.items() if v is not None})
    else:
        if num_envs is not None or aux_visibility is not None:
            raise InvalidValueError(
                "--envs and --aux-visibility are for the A2C and DAgger methods"
            )
        if not expert:
            raise InvalidValueError(
                f"{method} imitates an RL policy: pass --expert CHECKPOINT (a *-a2c run's best.pt)"
            )
        il_over: dict[str, Any] = {
            "expert": expert,
            "trajectories": trajectories,
            "lr": lr,
            "deterministic_expert": greedy_expert,
        }
        il = dataclasses.replace(il, **{k: v for k, v in il_over.items() if v is not None})
    return dataclasses.replace(base, a2c=a2c, il=il, dagger=dagger, **over)


def _resume_key(config: TrainConfig) -> dict[str, Any]:
    """The settings a resumed run must share with the saved one (``steps`` may grow)."""
    d = config.to_dict()
    for k in ("steps", "checkpoint_every_s", "threads", "data"):
        d.pop(k)
    return d


def _rank(row: dict[str, Any]) -> tuple[float, float]:
    """Model selection's order of validation rows: success rate, then mean return."""
    return (float(row["val_success"]), float(row["val_mean_return"]))


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    buf = _io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(path, buf.getvalue())


@dataclasses.dataclass
class RunResult:
    out: Path
    config: TrainConfig
    summary: dict[str, Any]
    resumed: bool


def train(
    config: TrainConfig,
    out: str | Path,
    *,
    progress: bool = True,
    simulator: EmbodiedSimulator | None = None,
    stop_after_s: float | None = None,
    log: Callable[[str], None] | None = None,
) -> RunResult:
    """Run (or resume) training into ``out``; returns the final summary.

    ``stop_after_s`` ends the call early at an update boundary, after a checkpoint
    (for time-boxed jobs; calling again resumes).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    io.remove_stale_temps(out)
    if config.threads:
        torch.set_num_threads(config.threads)
    say = log or (lambda _m: None)
    sim = simulator or EmbodiedSimulator(config.data, config.observation(), progress=progress)
    if _obs_key(dataclasses.asdict(sim.obs_config)) != _obs_key(
        dataclasses.asdict(config.observation())
    ):
        raise InvalidValueError(
            f"the simulator gives {_obs_text(dataclasses.asdict(sim.obs_config))}, "
            f"the config asks {_obs_text(dataclasses.asdict(config.observation()))}"
        )
    ckpt_path = out / "checkpoint.pt"
    saved = ckpt.load(ckpt_path) if ckpt_path.is_file() else None
    if saved is not None:
        old = TrainConfig.from_dict(saved["run"]["config"])
        if _resume_key(old) != _resume_key(config):
            diff = sorted(k for k, v in _resume_key(config).items() if _resume_key(old).get(k) != v)
            raise ckpt.CheckpointError(
                f"{out} holds a run with other settings ({', '.join(diff)} differ); "
                "use another --out folder or the same settings to resume"
            )
    io.atomic_write_json(
        out / "config.json",
        {
            "config": config.to_dict(),
            "git_commit": provenance.git_commit(),
            "versions": {**provenance.versions(), "torch": torch.__version__},
            "command": "redsim train viewpoint",
        },
    )
    torch.manual_seed(config.seed)
    net = build_network(config.network())
    if config.init and saved is None:
        _load_init(net, config)
        say(f"started from the weights of {config.init}")
    trainer: _Trainer
    if config.algorithm == "a2c":
        trainer = _A2CTrainer(config, net, sim)
    elif config.algorithm == "dagger":
        dagger = DAggerLearner(net, sim, config.dagger, config.task("train"), config.seed)
        trainer = _SupervisedTrainer(dagger, net)
    else:
        bc = BCLearner(net, sim, config.il, config.task("train"), out, config.seed, say)
        trainer = _SupervisedTrainer(bc, net)
    logs: dict[str, Any] = {
        "train": [],
        "eval": [],
        "best": None,
        "wall_s": 0.0,
        "next_eval": 0,
        "window": {},
    }
    if saved is not None:
        net.load_state_dict(saved["state_dict"])
        trainer.load_state(saved["train_state"]["trainer"])
        logs = saved["train_state"]["logs"]
        say(f"resumed {out} at step {trainer.step}")
    return _loop(
        config, out, net, sim, trainer, logs, progress, stop_after_s, say, saved is not None
    )


def _load_init(net: ActorCritic, config: TrainConfig) -> None:
    """Load the network weights of ``config.init`` into ``net`` (settings must match)."""
    payload = ckpt.load(config.init)
    source = f"--init {config.init}"
    other = ckpt.network_from_payload(payload, source=source)
    if other.config != net.config:
        raise ckpt.CheckpointError(
            f"{source} holds the network {other.config.to_dict()}, the run builds "
            f"{net.config.to_dict()}: pass the same --size, --lstm, --crop, --target-stats and "
            "--cnn-inputs (and method kind)"
        )
    obs = dict(payload.get("observation") or {})
    mine = dataclasses.asdict(config.observation())
    obs.setdefault("num_points", mine["num_points"])
    if _obs_key(obs) != _obs_key(mine):
        raise ckpt.CheckpointError(
            f"{source} was trained on {_obs_text(obs)}, the run asks {_obs_text(mine)}: "
            "pass the same --num-points, --sampling and --focus-points"
        )
    net.load_state_dict(other.state_dict())


def _obs_key(obs: dict[str, Any]) -> tuple[int, str, int]:
    """The observation settings a network is tied to (older checkpoints lack the later
    keys: their defaults)."""
    return (
        int(obs.get("num_points", 0)),
        str(obs.get("sampling", "window")),
        int(obs.get("focus_points", 0)),
    )


def _obs_text(obs: dict[str, Any]) -> str:
    n, sampling, focus = _obs_key(obs)
    return f"{n} points ({sampling}" + (f", {focus} of them focus points)" if focus else ")")


class _Trainer:
    step: int
    net: ActorCritic

    def advance(self) -> dict[str, Any]:
        raise NotImplementedError

    def state(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError


class _A2CTrainer(_Trainer):
    def __init__(self, config: TrainConfig, net: ActorCritic, sim: EmbodiedSimulator) -> None:
        env = BatchedViewpointEnv(sim, config.task("train"), config.a2c.num_envs, seed=config.seed)
        self.learner = A2CLearner(net, env, config.a2c, seed=config.seed)
        self.net = net
        self._window: dict[str, list[float]] = {}

    @property
    def step(self) -> int:  # type: ignore[override]
        return self.learner.env_steps

    def advance(self) -> dict[str, Any]:
        s = self.learner.update()
        ep = s.pop("episodes")
        return {
            **s,
            "episodes": len(ep["success"]),
            "successes": int(ep["success"].sum()),
            "sum_length": float(ep["length"].sum()),
            "sum_return": float(ep["return"].sum()),
        }

    def state(self) -> dict[str, Any]:
        return self.learner.state()

    def load_state(self, state: dict[str, Any]) -> None:
        self.learner.load_state(state)


class _SupervisedTrainer(_Trainer):
    """Imitation and DAgger: a learner counted in gradient steps (``steps``, ``update``)."""

    def __init__(self, learner: BCLearner | DAggerLearner, net: ActorCritic) -> None:
        self.learner, self.net = learner, net

    @property
    def step(self) -> int:  # type: ignore[override]
        return self.learner.steps

    def advance(self) -> dict[str, Any]:
        return self.learner.update()

    def state(self) -> dict[str, Any]:
        return self.learner.state()

    def load_state(self, state: dict[str, Any]) -> None:
        self.learner.load_state(state)


class _Loop:
    """One training run's loop: advance the trainer, log, validate, checkpoint, finish."""

    def __init__(
        self,
        config: TrainConfig,
        out: Path,
        net: ActorCritic,
        sim: EmbodiedSimulator,
        trainer: _Trainer,
        logs: dict[str, Any],
    ) -> None:
        self.config, self.out, self.net, self.sim = config, out, net, sim
        self.trainer, self.logs = trainer, logs
        self.observation = dataclasses.asdict(sim.obs_config)
        self.task = dataclasses.asdict(config.episode)
        self.run_info = {
            "config": config.to_dict(),
            "data": str(Path(config.data).resolve()) if config.data else "",
        }
        self.t_start = time.perf_counter()
        self.wall0 = float(logs["wall_s"])

    def wall(self) -> float:
        """Wall seconds of the whole run, earlier sessions included."""
        return self.wall0 + time.perf_counter() - self.t_start

    def payload(
        self, train_state: dict[str, Any] | None, metrics: dict[str, Any]
    ) -> dict[str, Any]:
        return ckpt.make_payload(
            self.config.method,
            self.net,
            self.observation,
            self.task,
            train_state=train_state,
            metrics=metrics,
            run=self.run_info,
        )

    def save_checkpoint(self) -> None:
        logs, trainer = self.logs, self.trainer
        logs["wall_s"] = self.wall()
        ckpt.save(
            self.out / "checkpoint.pt",
            self.payload({"trainer": trainer.state(), "logs": logs}, {"step": trainer.step}),
        )
        _write_csv(self.out / "train.csv", logs["train"])
        _write_csv(self.out / "eval.csv", logs["eval"])

    def evaluate(self) -> dict[str, Any]:
        """Validate, log the row, and keep ``best.pt`` when it is the best so far."""
        t0 = time.perf_counter()
        r = evaluate_network(self.net, self.sim, self.config.eval_config("val")).summary()
        row = {
            "step": self.trainer.step,
            "wall_s": round(self.wall(), 2),
            "val_success": r["success_rate"],
            "val_mean_steps": r["mean_steps"],
            "val_mean_return": r["mean_return"],
            "val_grasp_rate": r["grasp_rate"],
            "eval_s": round(time.perf_counter() - t0, 2),
        }
        self.logs["eval"].append(row)
        best = self.logs["best"]
        if best is None or _rank(row) > _rank(best):
            self.logs["best"] = dict(row)
            ckpt.save(
                self.out / "best.pt", self.payload(None, {"val": r, "step": self.trainer.step})
            )
        return row

    def train(self, bar: Any, stop_after_s: float | None) -> bool:
        """Advance to ``config.steps``; False when stopped early by ``stop_after_s``."""
        config, trainer, logs = self.config, self.trainer, self.logs
        last_ckpt = time.perf_counter()
        log_every = max(1, config.eval_every // 10)
        next_log = (trainer.step // log_every + 1) * log_every
        while trainer.step < config.steps:
            if trainer.step >= logs["next_eval"]:
                row = self.evaluate()
                logs["next_eval"] = (trainer.step // config.eval_every + 1) * config.eval_every
                if bar is not None:
                    bar.set_postfix(val=f"{row['val_success']:.3f}")
                self.save_checkpoint()
                last_ckpt = time.perf_counter()
            before = trainer.step
            stats = trainer.advance()
            window = logs["window"]
            for k, v in stats.items():
                window[k] = window.get(k, 0.0) + float(v)
            window["updates"] = window.get("updates", 0.0) + 1
            if bar is not None:
                bar.update(trainer.step - before)
            if trainer.step >= next_log:
                logs["train"].append(_train_row(trainer.step, self.wall(), window))
                logs["window"] = {}
                next_log = (trainer.step // log_every + 1) * log_every
            if time.perf_counter() - last_ckpt > config.checkpoint_every_s:
                self.save_checkpoint()
                last_ckpt = time.perf_counter()
            if stop_after_s is not None and time.perf_counter() - self.t_start > stop_after_s:
                return False
        return True

    def finish(self) -> dict[str, Any]:
        """Final validation and checkpoints; the run's summary (also ``summary.json``)."""
        config, trainer, logs = self.config, self.trainer, self.logs
        if logs["window"]:
            logs["train"].append(_train_row(trainer.step, self.wall(), logs["window"]))
            logs["window"] = {}
        if not logs["eval"] or logs["eval"][-1]["step"] != trainer.step:
            self.evaluate()
        self.save_checkpoint()
        final = self.payload(None, {"step": trainer.step, "val": logs["eval"][-1]})
        ckpt.save(self.out / "final.pt", final)
        summary = {
            "method": config.method,
            "complete": True,
            "steps": trainer.step,
            "wall_s": round(self.wall(), 1),
            "final_val": logs["eval"][-1],
            "best_val": logs["best"],
            "config": config.to_dict(),
            "git_commit": provenance.git_commit(),
            "parameters": int(sum(p.numel() for p in self.net.parameters())),
        }
        io.atomic_write_json(self.out / "summary.json", summary)
        return summary


def _loop(
    config: TrainConfig,
    out: Path,
    net: ActorCritic,
    sim: EmbodiedSimulator,
    trainer: _Trainer,
    logs: dict[str, Any],
    progress: bool,
    stop_after_s: float | None,
    say: Callable[[str], None],
    resumed: bool,
) -> RunResult:
    loop = _Loop(config, out, net, sim, trainer, logs)
    bar = None
    if progress:
        from tqdm import tqdm

        unit = "step" if config.algorithm == "a2c" else "grad"
        bar = tqdm(total=config.steps, initial=trainer.step, unit=unit, desc=config.method)
    complete = loop.train(bar, stop_after_s)
    if not complete:
        loop.save_checkpoint()
        if bar is not None:
            bar.close()
        return RunResult(out, config, {"stopped_at": trainer.step, "complete": False}, resumed)
    summary = loop.finish()
    if bar is not None:
        bar.close()
    return RunResult(out, config, summary, resumed)


def _train_row(step: int, wall_s: float, w: dict[str, float]) -> dict[str, Any]:
    n = max(w.get("updates", 1.0), 1.0)
    row: dict[str, Any] = {"step": step, "wall_s": round(wall_s, 2)}
    if "episodes" in w:  # A2C and DAgger: the episodes played while training
        eps = w["episodes"]
        row.update(
            episodes=int(eps),
            train_success=w["successes"] / eps if eps else math.nan,
            train_mean_length=w["sum_length"] / eps if eps else math.nan,
        )
        if "sum_return" in w:
            row["train_mean_return"] = w["sum_return"] / eps if eps else math.nan
    for k in (
        "policy_loss",
        "value_loss",
        "entropy",
        "grad_norm",
        "loss",
        "accuracy",
        "aux_loss",
        "beta",
    ):
        if k in w:
            row[k] = w[k] / n
    return row


def load_summary(out: str | Path) -> dict[str, Any]:
    return json.loads((Path(out) / "summary.json").read_text())


__all__ = [
    "METHODS",
    "RunResult",
    "TrainConfig",
    "load_summary",
    "make_config",
    "method_kind",
    "train",
]
_ = np  # numpy is used through the learners' states
