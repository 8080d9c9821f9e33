"""The ``redsim`` console script: parse arguments, call the library, print.

Every command exits 0 on success and 2 with one line ``redsim: error: ...`` on
bad input (a :class:`~redsim.errors.RedsimError`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from redsim.errors import InvalidValueError, RedsimError

DEMO_VIEWPOINTS = ((30.0, 0.0), (50.0, 120.0), (70.0, 240.0))


def _parse_view(text: str) -> tuple[float, float]:
    try:
        el, az = (float(x) for x in text.split(","))
    except ValueError:
        raise InvalidValueError(
            f"view {text!r} is not ELEVATION,AZIMUTH in degrees, e.g. 40,120"
        ) from None
    return el, az


# --------------------------------------------------------------------------- commands


def _cmd_assets_build(args: argparse.Namespace) -> int:
    from redsim.assets import build, robot

    names = args.objects.split(",") if args.objects else None
    t0 = time.perf_counter()
    written = build.build_objects(args.out, names, coacd_seed=args.coacd_seed)
    print(
        f"built {len(written)} objects in {time.perf_counter() - t0:.1f} s -> {Path(written[0]).parent.parent}"
    )
    if args.out is None:  # the viewer scene belongs to the shipped assets only
        print(f"wrote {robot.write_scene_xml()}")
    return 0


def _cmd_assets_add(args: argparse.Namespace) -> int:
    from redsim.assets import custom

    rec = custom.add_object(
        args.name,
        args.mesh,
        scale=args.scale,
        height_m=args.height,
        mass_kg=args.mass,
        density=args.density,
        friction=args.friction,
        objects_dir=args.objects_dir,
        replace=args.replace,
    )
    dims = " x ".join(f"{d * 1000:.0f}" for d in rec["dimensions_m"])
    print(
        f"added {rec['name']} (class {rec['class_id']}): {dims} mm, {rec['mass_kg'] * 1000:.0f} g, "
        f"{rec['num_collision_parts']} collision part(s) ({rec['collision']}); repair merged "
        f"{rec['repair']['merged_vertices']} vertices and dropped {rec['repair']['dropped_faces']} "
        f"faces. Try: redsim bench --task single_object --objects {rec['name']} --planner oracle"
    )
    return 0


def _cmd_assets_remove(args: argparse.Namespace) -> int:
    from redsim.assets import custom

    custom.remove_object(args.name, args.objects_dir)
    print(f"removed {args.name}")
    return 0


def _cmd_scene_sample(args: argparse.Namespace) -> int:
    from redsim import scene

    names = args.objects.split(",") if args.objects else None
    t0 = time.perf_counter()
    sc = scene.sample_scene(args.seed, num_objects=args.num_objects, names=names)
    path = sc.save(args.out)
    print(
        f"scene seed {args.seed}: {len(sc.objects)} objects ({', '.join(sc.names)}), "
        f"{sc.info['drops']} drop(s), {time.perf_counter() - t0:.1f} s -> {path}"
    )
    return 0


def _render_views(
    scene_path: Path | None,
    seed: int,
    views: Sequence[tuple[float, float]],
    out: Path,
    resolution: str,
    with_robot: bool,
) -> list[Path]:
    from redsim import geometry, render, scene, viz

    height, width = geometry.parse_resolution(resolution)
    if scene_path is not None:
        sc = scene.Scene.load(scene_path)
    else:
        sc = scene.sample_scene(seed)
    sm = scene.build_model(sc, with_robot=True)
    data = sm.make_data()
    labels = {o.instance_id: o.name for o in sc.objects}
    written = []
    with render.SceneRenderer(sm, height, width, hide_robot=not with_robot) as renderer:
        for el, az in views:
            vp = geometry.Viewpoint(el, az)
            view = renderer.render_viewpoint(data, vp)
            target = out
            if len(views) > 1 or out.suffix.lower() != ".png":
                target = out / f"view_el{el:g}_az{az:g}.png"
            written.append(viz.save_png(target, viz.view_panels(view, labels)))
    return written


def _cmd_render(args: argparse.Namespace) -> int:
    views = [_parse_view(v) for v in args.view] if args.view else [(args.elevation, args.azimuth)]
    if args.scene is None and args.seed is None:
        raise InvalidValueError("give --scene FILE.json or --seed N")
    paths = _render_views(
        args.scene,
        args.seed if args.seed is not None else 0,
        views,
        args.out,
        args.resolution,
        args.with_robot,
    )
    for p in paths:
        print(f"wrote {p} (RGB | depth | modal | amodal with visibility)")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from redsim import scene

    out: Path = args.out
    t0 = time.perf_counter()
    sc = scene.sample_scene(args.seed)
    scene_path = sc.save(out / "scene.json")
    print(f"sampled scene seed {args.seed}: {', '.join(sc.names)} -> {scene_path}")
    paths = _render_views(scene_path, args.seed, DEMO_VIEWPOINTS, out, args.resolution, False)
    for (el, az), p in zip(DEMO_VIEWPOINTS, paths, strict=True):
        print(f"  elevation {el:g}, azimuth {az:g}: {p}")
    print(
        f"done in {time.perf_counter() - t0:.1f} s; images (RGB | depth | modal | amodal) are in {out}/"
    )
    return 0


def _split_fractions(text: str) -> tuple[float, float, float]:
    """``--split TRAIN,VAL,TEST`` as three fractions (one clear error otherwise)."""
    try:
        train, val, test = (float(x) for x in text.split(","))
    except ValueError:
        raise InvalidValueError(
            f"--split takes three fractions TRAIN,VAL,TEST (e.g. 0.7,0.15,0.15), got {text!r}"
        ) from None
    return train, val, test


def _cmd_dataset_generate(args: argparse.Namespace) -> int:
    from redsim import geometry
    from redsim.dataset import generate as gen

    height, width = geometry.parse_resolution(args.resolution)
    from redsim.randomization import Randomization

    config = gen.GenerateConfig(
        scenes=args.scenes,
        seed=args.seed,
        height=height,
        width=width,
        split=_split_fractions(args.split),
        randomization=Randomization(enabled=args.randomize),
    )
    from redsim.parallel import make_backend

    report = gen.generate(
        args.out,
        config,
        workers=args.workers,
        progress=not args.quiet,
        repair=args.repair,
        backend=make_backend(args.backend, args.workers, args.address),
    )
    print(
        f"{report.root}: {report.scenes_total} scenes ({report.scenes_written} written now, "
        f"{report.views_written} views) in {report.seconds:.1f} s"
    )
    return 0


def _cmd_dataset_verify(args: argparse.Namespace) -> int:
    from redsim.dataset import inspect

    report = inspect.verify(args.dir, decode=not args.fast, progress=not args.quiet)
    for line in report.problems[: args.max_problems]:
        print(line)
    if len(report.problems) > args.max_problems:
        print(f"... and {len(report.problems) - args.max_problems} more problems")
    status = "OK" if report.ok else f"{len(report.problems)} problem(s)"
    print(f"{report.root}: {report.scenes} scenes, {report.views_checked} views checked: {status}")
    return 0 if report.ok else 1


def _cmd_dataset_info(args: argparse.Namespace) -> int:
    import json

    from redsim.dataset import inspect

    data = inspect.info(args.dir)
    print(json.dumps(data, indent=2) if args.json else inspect.format_info(data))
    return 0


def _cmd_dataset_export(args: argparse.Namespace) -> int:
    from redsim.dataset import export

    groups = export.export(args.dir, args.out, layout=args.layout, progress=not args.quiet)
    print(f"exported {len(groups)} scenes in the {args.layout} layout to {args.out}")
    return 0


def _cmd_train_gpd(args: argparse.Namespace) -> int:
    from redsim.grasping.descriptors import DescriptorConfig
    from redsim.training.gpd import TrainConfig, tqdm_progress, train_gpd

    config = TrainConfig(
        seed=args.seed,
        workers=args.workers,
        threads=args.threads,
        descriptor=DescriptorConfig(occlusion=args.occlusion),
        **{
            k: getattr(args, k)
            for k in ("clutter_scenes", "single_scenes", "epochs")
            if getattr(args, k) is not None
        },
    )
    meta = train_gpd(
        args.out,
        config,
        None if args.quiet else tqdm_progress,
        command="redsim " + " ".join(sys.argv[1:]),
        save_data=args.save_data,
    )
    tr, ev, sec = meta["train"], meta["evaluation"], meta["seconds"]
    print(
        f"trained on {tr['candidates']} candidates ({tr['positive_rate']:.0%} good) from "
        f"{tr['target_views']} target views in {sec['total']:.0f} s -> {args.out}"
    )
    for split, m in ev.items():
        print(
            f"  {split}: accuracy {m['accuracy']:.3f}, precision {m['precision']:.3f}, recall "
            f"{m['recall']:.3f}, top-1 {m['gpd_top1_precision']:.3f}, top-5 {m['gpd_top5_precision']:.3f}"
        )
    return 0


def _cmd_train_detector(args: argparse.Namespace) -> int:
    from redsim import geometry
    from redsim.training.detector import DetectorTrainConfig, train_detector

    config = DetectorTrainConfig(
        model=args.model,
        fusion=args.depth,
        seed=args.seed,
        steps=args.steps,
        batch=args.batch,
        resolution=geometry.parse_resolution(args.resolution),
        crop=geometry.parse_resolution(args.crop),
        lr=args.lr,
        eval_every=args.eval_every,
        val_stride=args.val_stride,
        class_weights=args.class_weights,
        loss=args.loss,
        point_pos_weight=args.point_pos_weight,
        point_dice=not args.no_point_dice,
        threads=args.threads,
        fine=args.fine,
        init=str(args.init) if args.init is not None else "",
        ema=args.ema,
        rare_crops=args.rare_crops,
        rare_temperature=args.rare_temperature,
    )
    summary = train_detector(args.data, args.out, config, progress=not args.quiet)
    name = args.model if args.model != "deeplabv3" else f"deeplab-{args.depth}"
    print(
        f"{name}: {summary['steps_done']} steps, best validation {summary['val_score']} "
        f"{summary['best_val_score']:.4f} -> {args.out}/best.pt"
    )
    return 0


def _cmd_eval_detector(args: argparse.Namespace) -> int:
    from redsim.training.detector import evaluate_detector

    if (args.data is None) == (args.scenes is None):
        raise InvalidValueError("give either --data DIR or --scenes N (fresh randomised scenes)")
    result = evaluate_detector(
        args.detector,
        args.out,
        data=args.data,
        split=args.split,
        scenes=args.scenes,
        seed=args.seed,
        weights=args.weights,
        view_stride=args.view_stride,
        progress=not args.quiet,
        two_of_a_kind=args.two_of_a_kind,
    )
    if "metrics" in result:
        m, ci = result["metrics"], result["intervals_95"]
        for k in ("pixel_acc", "mean_acc", "mean_iu", "fw_iu"):
            print(f"  {k}: {100 * m[k]:.2f} % (95 % CI {100 * ci[k][0]:.2f}-{100 * ci[k][1]:.2f})")
    if "ap" in result:
        print(
            f"  mask AP {100 * result['ap']:.2f}, AP50 {100 * result['ap50']:.2f}, AP75 "
            f"{100 * result['ap75']:.2f} ({result['instance_source']})"
        )
    lo, hi = result["target_iou_95"]
    print(
        f"  target mask IoU: {100 * result['target_iou']:.2f} % (95 % CI {100 * lo:.2f}-"
        f"{100 * hi:.2f}), misses (IoU < 0.5): {100 * result['target_miss']:.1f} %"
    )
    print(
        f"{result['images']} views, {result['ms_per_view']:.1f} ms per view -> "
        f"{args.out}/metrics.json"
    )
    return 0


def _cmd_train_viewpoint(args: argparse.Namespace) -> int:
    from redsim.training.run import make_config, train

    config = make_config(
        args.policy,
        data=str(args.data),
        seed=args.seed,
        steps=args.steps,
        size=args.size,
        hparams=args.hparams,
        lstm=args.lstm,
        crop=args.crop,
        target_stats=args.target_stats,
        cnn_inputs=args.cnn_inputs,
        num_points=args.num_points,
        delta=args.delta,
        num_envs=args.envs,
        lr=args.lr,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        expert=str(args.expert) if args.expert else "",
        trajectories=args.trajectories,
        greedy_expert=args.greedy_expert,
        threads=args.threads,
        protocol=args.protocol,
        achievable_only=not args.all_targets,
        target_rule=args.target_rule,
        sampling=args.sampling,
        focus_points=args.focus_points,
        teacher=args.teacher,
        labels=args.labels,
        beta_steps=args.beta_steps,
        aux_visibility=args.aux_visibility,
        move_cost=args.move_cost,
        goal_margin=args.goal_margin,
        init=str(args.init) if args.init else "",
    )
    result = train(config, args.out, progress=not args.quiet, log=print)
    best, last = result.summary["best_val"], result.summary["final_val"]
    print(
        f"{config.method} seed {config.seed}: {result.summary['steps']} steps in "
        f"{result.summary['wall_s']:.0f} s; val success {last['val_success']:.3f} at the end, "
        f"best {best['val_success']:.3f} at step {best['step']} -> {args.out}/best.pt"
    )
    return 0


def _split(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _cmd_bench(args: argparse.Namespace) -> int:
    from redsim import geometry
    from redsim.benchmark import report
    from redsim.benchmark.runner import BenchConfig, run_benchmark

    height, width = geometry.parse_resolution(args.resolution)
    planner = args.planner or _default_planner()
    config = BenchConfig(
        task=args.task,
        policies=_split(args.policy or _default_policies()),
        detectors=_split(args.detector),
        planners=_split(planner),
        trials=args.trials,
        height=height,
        width=width,
        data=str(args.data) if args.data else None,
        objects=_split(args.objects) if args.objects else None,
    )
    from redsim.parallel import make_backend

    t0 = time.perf_counter()
    summary = run_benchmark(
        config,
        args.out,
        workers=args.workers,
        backend=make_backend(args.backend, args.workers, args.address),
        progress=not args.quiet,
        cache=args.cache if args.cache is not None else not args.no_cache,
        video=args.video,
    )
    print(report.markdown_table(summary))
    print(
        f"done in {time.perf_counter() - t0:.0f} s; records {args.out}/trials.jsonl, summary "
        f"{args.out}/summary.json and summary.md, chart {args.out}/success.png"
    )
    errors = summary.get("errors") or []
    if errors:
        first = errors[0]["error"].splitlines()[0] if errors[0]["error"] else "?"
        print(
            f"redsim: error: {len(errors)} trial(s) did not run to an outcome (not counted as "
            f"grasp failures; they run again on resume); first: {errors[0]['key']}: {first}",
            file=sys.stderr,
        )
        return 1
    return 0


def _default_policies() -> str:
    """The learned policy, no viewpoint change and the privileged upper bound; the random
    walk instead of the learned one when its weights are not shipped."""
    from redsim.policies.learned import SHIPPED

    if SHIPPED["pointnet-a2c"].is_file():
        return "pointnet-a2c,initial,oracle-greedy"
    return "oracle-greedy,initial,random"


def _default_planner() -> str:
    """gpd when its trained weights are present, else the geometric baseline."""
    try:
        from redsim.grasping import make_planner

        make_planner("gpd")
        return "gpd"
    except Exception:
        return "baseline"


# --------------------------------------------------------------------------- parser


def _add_assets(sub: Any) -> None:
    """`redsim assets build`."""
    assets = sub.add_parser("assets", help="build the object assets").add_subparsers(
        dest="assets_command", required=True, metavar="SUBCOMMAND"
    )
    p = assets.add_parser(
        "build", help="rebuild the 17 RED objects (meshes, CoACD parts, object.xml)"
    )
    p.add_argument("--objects", help="comma-separated subset (default: all 17)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: assets/objects)")
    p.add_argument("--coacd-seed", type=int, default=0, help="CoACD's seed (default 0)")
    p.set_defaults(func=_cmd_assets_build)
    p = assets.add_parser(
        "add", help="add an object from a mesh file (repaired, scaled, collision parts, catalog)"
    )
    p.add_argument("name", help="the new class name (lower case, digits, _)")
    p.add_argument("--mesh", type=Path, required=True, help="OBJ, STL, PLY, GLB, OFF ... file")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--scale", type=float, default=None, help="multiply the mesh units by this")
    size.add_argument("--height", type=float, default=None, help="scale to this z extent [m]")
    weight = p.add_mutually_exclusive_group()
    weight.add_argument("--mass", type=float, default=None, help="[kg]")
    weight.add_argument("--density", type=float, default=None, help="[kg/m^3] (default 400)")
    p.add_argument("--friction", type=float, default=0.5, help="sliding friction (default 0.5)")
    p.add_argument("--replace", action="store_true", help="replace a user object of this name")
    p.add_argument("--objects-dir", type=Path, default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=_cmd_assets_add)
    p = assets.add_parser("remove", help="remove a user object (the RED ones stay)")
    p.add_argument("name")
    p.add_argument("--objects-dir", type=Path, default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=_cmd_assets_remove)


def _add_scene_and_render(sub: Any) -> None:
    """`redsim scene sample` and `redsim render`."""
    scene_cmd = sub.add_parser("scene", help="clutter scenes").add_subparsers(
        dest="scene_command", required=True, metavar="SUBCOMMAND"
    )
    p = scene_cmd.add_parser("sample", help="sample and settle a clutter scene")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument(
        "--num-objects", type=int, default=None, help="3..8 (default: drawn from the seed)"
    )
    p.add_argument("--objects", help="comma-separated object classes to use")
    p.add_argument("--out", type=Path, default=Path("scene.json"))
    p.set_defaults(func=_cmd_scene_sample)

    p = sub.add_parser("render", help="render a scene from hemisphere viewpoints")
    p.add_argument("--scene", type=Path, default=None, help="scene JSON from `redsim scene sample`")
    p.add_argument("--seed", type=int, default=None, help="sample a scene from this seed instead")
    p.add_argument("--elevation", type=float, default=50.0, help="[deg] (RED: 30..70)")
    p.add_argument("--azimuth", type=float, default=0.0, help="[deg] measured on the turntable")
    p.add_argument("--view", action="append", help="ELEVATION,AZIMUTH; repeat for several views")
    p.add_argument("--resolution", default="480x640", help="ROWSxCOLUMNS (default 480x640)")
    p.add_argument(
        "--with-robot", action="store_true", help="draw the robot (hidden in dataset views)"
    )
    p.add_argument(
        "--out", type=Path, default=Path("view.png"), help="PNG file, or a folder for several views"
    )
    p.set_defaults(func=_cmd_render)


def _add_dataset(sub: Any) -> None:
    """`redsim dataset generate|verify|info|export`."""
    dataset = sub.add_parser("dataset", help="RED-format datasets").add_subparsers(
        dest="dataset_command", required=True, metavar="SUBCOMMAND"
    )
    p = dataset.add_parser("generate", help="render a RED-format dataset (resumable, parallel)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (resumes if it exists)")
    p.add_argument("--scenes", type=int, default=173, help="number of scenes (RED: 173)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="parallel processes"
    )
    p.add_argument("--resolution", default="480x640", help="ROWSxCOLUMNS (default 480x640)")
    p.add_argument(
        "--split",
        default="0.7,0.15,0.15",
        help="train, validation and test fractions by scene (default 0.7,0.15,0.15); "
        "1,0,0 makes a training-only dataset, e.g. extra scenes for `train detector --data`",
    )
    p.add_argument(
        "--randomize",
        action="store_true",
        help="domain randomisation: lights, object colours, table textures, camera noise "
        "and a D435-like depth model (docs/detection.md); recorded in dataset.json",
    )
    p.add_argument(
        "--repair",
        action="store_true",
        help="check finished scenes against their checksums and redo the views that differ",
    )
    _add_backend_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_dataset_generate)
    p = dataset.add_parser("verify", help="check completeness, checksums and mask consistency")
    p.add_argument("dir", type=Path)
    p.add_argument("--fast", action="store_true", help="checksums only; do not decode the masks")
    p.add_argument("--max-problems", type=int, default=50)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_dataset_verify)
    p = dataset.add_parser("info", help="scenes, objects, visibility histogram, size on disk")
    p.add_argument("dir", type=Path)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_dataset_info)
    p = dataset.add_parser("export", help="write a dataset in another layout")
    p.add_argument("dir", type=Path)
    p.add_argument("--layout", default="red-original", help="target layout (red-original)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_dataset_export)


def _add_bench(sub: Any) -> None:
    """`redsim bench`."""
    p = sub.add_parser(
        "bench", help="the end-to-end benchmark (with no arguments: a small default run)"
    )
    p.add_argument("--task", default="red_clutter", help="task name (tasks/*.toml) or a spec file")
    p.add_argument(
        "--policy",
        default=None,
        help="comma-separated policies (default: pointnet-a2c,initial,oracle-greedy with the "
        "shipped weights, else oracle-greedy,initial,random)",
    )
    p.add_argument("--detector", default="oracle", help="comma-separated detectors")
    p.add_argument(
        "--objects",
        default=None,
        help="comma-separated object classes to use instead of the task's (any in the catalog, "
        "user objects included)",
    )
    p.add_argument(
        "--planner",
        default=None,
        help="comma-separated planners (default: gpd, else baseline); none: viewpoint-only "
        "trials, no grasp planned or executed",
    )
    p.add_argument("--trials", type=int, default=10, help="trials per policy x detector x planner")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)))
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help="dataset folder for the views (default: live render)",
    )
    p.add_argument("--resolution", default="480x640", help="ROWSxCOLUMNS of live renders")
    p.add_argument(
        "--out", type=Path, default=Path("results/default"), help="output folder (resumes)"
    )
    p.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="scene cache folder (default: the shared cache, $REDSIM_CACHE or the user cache "
        "dir; `redsim cache info`)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="sample every scene anew and keep nothing (the records are the same)",
    )
    p.add_argument(
        "--video",
        default="none",
        choices=("none", "failures", "all"),
        help="an MP4 per trial (failed ones or all) in OUT/videos, linked from summary.md",
    )
    _add_backend_args(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser(
        "declutter", help="declutter rounds (VGN/GIGA protocol): grasp success and declutter rates"
    )
    p.add_argument("--task", default="declutter_pile", help="declutter_packed or declutter_pile")
    p.add_argument("--planner", default="gpd,baseline,oracle", help="comma-separated planners")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--rounds", type=int, default=10, help="rounds per seed and planner")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)))
    p.add_argument("--out", type=Path, default=Path("results/declutter"), help="output (resumes)")
    _add_backend_args(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_declutter)

    p = sub.add_parser("replay", help="run one trial of a finished bench again, with its video")
    p.add_argument("results", type=Path, help="the --out folder of `redsim bench`")
    p.add_argument("--trial", required=True, help="a record key, a unique part of one, or an index")
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default RESULTS/replays/TRIAL)"
    )
    p.set_defaults(func=_cmd_replay)


def _cmd_declutter(args: argparse.Namespace) -> int:
    from redsim.benchmark.declutter import markdown_table, run_declutter
    from redsim.parallel import make_backend

    summary = run_declutter(
        args.task,
        _split(args.planner),
        args.seeds,
        args.rounds,
        args.out,
        workers=args.workers,
        backend=make_backend(args.backend, args.workers, args.address),
        progress=not args.quiet,
    )
    print(markdown_table(summary))
    print(f"rounds {args.out}/rounds.jsonl, summary {args.out}/summary.json and summary.md")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from redsim.benchmark.replay import replay

    r = replay(args.results, args.trial, args.out)
    rec = r.record
    outcome = "success" if rec["physical_success"] else rec["failure"]
    print(
        f"{r.key}: {outcome}; views {rec['visited']}; video {r.video} "
        f"({len(r.frames)} frames in {r.frames[0].parent})"
    )
    if not r.reproduced:
        was = "success" if r.recorded["physical_success"] else r.recorded["failure"]
        print(
            f"redsim: warning: the replay differs from the record (recorded: {was}); records "
            "repeat exactly only on the same kind of CPU and commit",
            file=sys.stderr,
        )
    return 0


def _add_backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help='where the work runs: a local process pool (default) or Ray (pip install "redsim[ray]")',
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (ray://HOST:10001, auto); default: a local Ray with --workers CPUs",
    )


def _cmd_cache(args: argparse.Namespace) -> int:
    from redsim import cache

    if args.cache_command == "info":
        report = cache.info()
        if args.json:
            print(json.dumps(report, indent=2))
            return 0
        if not report["enabled"]:
            print("the cache is off (REDSIM_CACHE=off)")
            return 0
        print(f"{report['root']} (this code reads version {report['current']})")
        if not report["versions"]:
            print("  empty")
        for v in report["versions"]:
            mark = "current" if v["current"] else "stale: `redsim cache clear --stale`"
            print(
                f"  scenes/{v['version']}: {v['scenes']} scenes, {v['feasibility']} feasibility "
                f"answers, {v['bytes'] / 1e6:.1f} MB ({mark})"
            )
        return 0
    removed = cache.clear(stale_only=args.stale)
    print(f"removed {removed} files from {cache.cache_root()}")
    return 0


def _add_cache(sub: Any) -> None:
    """`redsim cache info|clear`."""
    cache_cmd = sub.add_parser(
        "cache", help="the shared cache of live scenes and visibility tables"
    ).add_subparsers(dest="cache_command", required=True, metavar="SUBCOMMAND")
    p = cache_cmd.add_parser("info", help="where the cache is, its versions, entries and size")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_cache)
    p = cache_cmd.add_parser("clear", help="remove the cached scenes")
    p.add_argument(
        "--stale", action="store_true", help="only the versions this code no longer reads"
    )
    p.set_defaults(func=_cmd_cache)


def _add_train(sub: Any) -> None:
    """`redsim train gpd|viewpoint`."""
    train_cmd = sub.add_parser("train", help="train learned components").add_subparsers(
        dest="train_command", required=True, metavar="SUBCOMMAND"
    )
    p = train_cmd.add_parser(
        "gpd", help="generate labelled grasps, train and evaluate the GPD LeNet"
    )
    p.add_argument(
        "--out", type=Path, default=Path("checkpoints/gpd_lenet.pt"), help="checkpoint file"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers", type=int, default=2, help="data processes (results do not depend on it)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads for training")
    p.add_argument(
        "--occlusion",
        action="store_true",
        help="GPD's 15-channel descriptor (with occlusion); default: the 12-channel one",
    )
    p.add_argument(
        "--clutter-scenes",
        type=int,
        default=None,
        help="training clutters of 2-4 objects (default 144)",
    )
    p.add_argument(
        "--single-scenes",
        type=int,
        default=None,
        help="single-object training scenes per object (default 6)",
    )
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default 12)")
    p.add_argument(
        "--save-data", type=Path, default=None, help="also write the labelled images here (npz)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_train_gpd)
    p = train_cmd.add_parser(
        "viewpoint", help="train a viewpoint policy (A2C or imitation; resumes in --out)"
    )
    p.add_argument(
        "--policy",
        required=True,
        help="pointnet-a2c, cnn-a2c, pointnet-il, cnn-il, pointnet-dagger or cnn-dagger",
    )
    p.add_argument("--data", type=Path, required=True, help="RED-format dataset folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--steps", type=int, default=None, help="A2C: env steps; IL, DAgger: gradient steps"
    )
    p.add_argument(
        "--protocol",
        default="paper",
        choices=("paper", "released"),
        help="episode rules: paper (its reward, delta 0.9, least visible target) or "
        "released (the released reward and cap penalty, delta 0.85, 1st or 2nd least visible)",
    )
    p.add_argument(
        "--all-targets",
        action="store_true",
        help="no achievable filter: targets may be objects no view shows with psi > delta",
    )
    p.add_argument(
        "--target-rule",
        default=None,
        choices=("least", "released", "random"),
        help="the episodes' target, overriding the protocol's: the least visible at the "
        "start view, the 1st or 2nd least visible at random, or any candidate at random",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="run folder (resumes if it has a checkpoint)"
    )
    p.add_argument(
        "--size",
        default="default",
        help="network size: default (CPU), paper, or released (PointNet with the input "
        "transform net, 64-128-1024; add --lstm 1024 for the released LSTM. The released "
        "CNN: the paper's layers with strides 3, 2, 2, 2 on RGB + target mask)",
    )
    p.add_argument(
        "--cnn-inputs",
        default="",
        help="CNN: the images it reads, depth+mask or rgb+mask (default: rgb+mask for "
        "--size released, else depth+mask)",
    )
    p.add_argument(
        "--hparams",
        default="default",
        help="A2C settings: default (CPU recipe), paper (released) or finetune (with --init: "
        "lr 1e-4, entropy 0.01, a 50k-step critic warm-up)",
    )
    p.add_argument("--lstm", type=int, default=0, help="LSTM units (0: none; released code 1024)")
    p.add_argument(
        "--crop",
        type=int,
        default=0,
        help="PointNet: side of a crop of the depth and target mask around the target, seen "
        "by a small CNN beside the points (0: none)",
    )
    p.add_argument(
        "--target-stats",
        action="store_true",
        help="PointNet: also read statistics of the target mask's outline in the images (its "
        "area; the share of the outline at the image edge, at missing depth, or in front of "
        "a nearer surface)",
    )
    p.add_argument("--num-points", type=int, default=None, help="points per observation")
    p.add_argument(
        "--sampling",
        default="window",
        choices=("window", "fresh"),
        help="points per step: a window of a cached permutation (fast) or drawn anew from "
        "all valid pixels (the released code)",
    )
    p.add_argument(
        "--goal-margin",
        type=float,
        default=None,
        help="DAgger, oracle-path: the teacher's goal views need psi > delta + this margin "
        "(where the target has one), so the student learns to grasp inside the success region",
    )
    p.add_argument(
        "--aux-visibility",
        type=float,
        default=None,
        help="A2C, DAgger: weight of the auxiliary loss regressing the target's psi here and "
        "after each move (A2C's CPU recipe: 10; DAgger: 0)",
    )
    p.add_argument(
        "--move-cost",
        type=float,
        default=None,
        help="A2C: subtracted from the reward of every move while training, a push toward "
        "fewer views (default 0)",
    )
    p.add_argument(
        "--focus-points",
        type=int,
        default=0,
        help="how many of the points are drawn from the box around the target's mask, grown "
        "by half its size on each side (0: none, the released observation)",
    )
    p.add_argument(
        "--delta", type=float, default=None, help="success threshold on psi (the protocol's)"
    )
    p.add_argument("--envs", type=int, default=None, help="A2C, DAgger: parallel environments")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate")
    p.add_argument("--eval-every", type=int, default=None, help="steps between validations")
    p.add_argument("--eval-episodes", type=int, default=None, help="validation episodes")
    p.add_argument("--expert", type=Path, default=None, help="IL: the RL checkpoint to imitate")
    p.add_argument("--trajectories", type=int, default=None, help="IL: successful demos (1000)")
    p.add_argument(
        "--greedy-expert",
        action="store_true",
        default=None,
        help="IL: the expert acts greedily, with its checkpoint's grasp settings (the released "
        "imitation script's expert), instead of sampling its policy as during RL",
    )
    p.add_argument(
        "--teacher",
        default=None,
        choices=("oracle-greedy", "oracle-path"),
        help="DAgger: the privileged teacher (default oracle-greedy; oracle-path walks the "
        "shortest path to a view with psi > delta)",
    )
    p.add_argument(
        "--labels",
        default=None,
        choices=("one", "set"),
        help="DAgger: learn the teacher's action (one, the default) or the set of all the "
        "actions it counts as optimal (set)",
    )
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from this checkpoint's network weights (e.g. a *-dagger run's best.pt, "
        "fine-tuned by --policy pointnet-a2c --hparams finetune)",
    )
    p.add_argument(
        "--beta-steps",
        type=int,
        default=None,
        help="DAgger: gradient steps over which the teacher's share of the actions falls "
        "from 1 to 0 (1000)",
    )
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_viewpoint)
    p = train_cmd.add_parser("detector", help="train a segmentation detector (resumes in --out)")
    p.add_argument(
        "--model",
        default="deeplabv3",
        choices=("deeplabv3", "pointnet-seg", "panoptic"),
        help="deeplabv3 (semantic segmentation of the image), pointnet-seg (target / "
        "other per point of the view cloud) or panoptic (DeepLabV3+ with Panoptic-DeepLab's "
        "instance heads)",
    )
    p.add_argument(
        "--depth",
        default="none",
        choices=("none", "pixel", "feature"),
        help="depth fusion: none (RGB), pixel (RGB-D input) or feature (a depth encoder)",
    )
    p.add_argument(
        "--data",
        type=Path,
        required=True,
        action="append",
        help="RED-format dataset folder; repeat it to train on the train splits of several "
        "(and validate on their val splits), e.g. extra scenes made with "
        "`dataset generate --split 1,0,0`",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="run folder (resumes if it has a checkpoint)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=3000, help="gradient steps")
    p.add_argument("--batch", type=int, default=8, help="crops per step")
    p.add_argument("--resolution", default="240x320", help="network input ROWSxCOLUMNS")
    p.add_argument("--crop", default="120x160", help="training crop ROWSxCOLUMNS")
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--eval-every", type=int, default=250, help="steps between validations")
    p.add_argument(
        "--val-stride", type=int, default=9, help="validate on every k-th view of each scene"
    )
    p.add_argument(
        "--class-weights",
        default="none",
        choices=("none", "sqrt"),
        help="cross-entropy class weights (sqrt: 1/sqrt(pixel frequency))",
    )
    p.add_argument(
        "--loss",
        default="ce",
        choices=("ce", "ce+dice", "ohem"),
        help="deeplabv3/panoptic: cross-entropy, plus soft Dice per class, or on the hard "
        "pixels only",
    )
    p.add_argument(
        "--point-pos-weight",
        type=float,
        default=4.0,
        help="pointnet-seg: weight of the target's points in the cross-entropy",
    )
    p.add_argument("--no-point-dice", action="store_true", help="pointnet-seg: cross-entropy only")
    p.add_argument(
        "--fine",
        type=int,
        default=0,
        help="deeplabv3: channels of a stride-2 decoder skip for thin objects (0: none)",
    )
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from these detector weights (e.g. a deeplabv3 best.pt for a panoptic run)",
    )
    p.add_argument(
        "--rare-crops",
        type=float,
        default=0.0,
        help="fraction of each batch's crops placed on a pixel of a rare class, drawn by "
        "rare class sampling (0: all crops uniform)",
    )
    p.add_argument(
        "--rare-temperature",
        type=float,
        default=0.01,
        help="temperature of the rare class sampling (lower: the rarest classes more often)",
    )
    p.add_argument(
        "--ema",
        type=float,
        default=0.0,
        help="decay of a moving average of the weights that validation scores and best.pt "
        "keeps (e.g. 0.999; 0: none)",
    )
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_detector)


def _add_eval(sub: Any) -> None:
    """`redsim eval detector`."""
    eval_cmd = sub.add_parser("eval", help="evaluate learned components").add_subparsers(
        dest="eval_command", required=True, metavar="SUBCOMMAND"
    )
    p = eval_cmd.add_parser(
        "detector", help="segmentation metrics of a detector on a dataset split or fresh scenes"
    )
    p.add_argument("--detector", required=True, help="a registered detector, e.g. learned")
    p.add_argument("--weights", type=Path, default=None, help="weights file (default: shipped)")
    p.add_argument("--data", type=Path, default=None, help="RED-format dataset folder")
    p.add_argument("--split", default="test", help="split of --data (train, val, test, all)")
    p.add_argument(
        "--scenes", type=int, default=None, help="instead of --data: render N fresh scenes"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the fresh scenes")
    p.add_argument(
        "--two-of-a-kind",
        action="store_true",
        help="with --scenes: each fresh scene holds one class twice (RED never does)",
    )
    p.add_argument("--view-stride", type=int, default=1, help="every k-th of the 180 views")
    p.add_argument("--out", type=Path, required=True, help="folder for metrics.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval_detector)


def _add_demo(sub: Any) -> None:
    """`redsim demo`."""
    p = sub.add_parser("demo", help="sample the default scene and render it from three viewpoints")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resolution", default="480x640")
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.set_defaults(func=_cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="redsim",
        description="Active grasping in clutter on MuJoCo (RED data, viewpoint MDP, GPD, UR5e).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (
        _add_assets,
        _add_scene_and_render,
        _add_dataset,
        _add_bench,
        _add_cache,
        _add_train,
        _add_eval,
        _add_demo,
    ):
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except RedsimError as exc:
        print(f"redsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("redsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
