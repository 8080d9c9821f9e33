"""GPD planning time for one 480 x 640 view with 500 sampled points, on one core.

Usage: python benchmarks/bench_gpd.py [--repeats 5] [--seed 7] [--weights FILE] [--no-write]
       [--baseline-src DIR [--rounds 4]]

The view is the render benchmark's 8-object clutter (scene seed 7, elevation 50,
azimuth 120) at 480 x 640; the target is the object with the most visible pixels.
The process is pinned to one CPU (``os.sched_setaffinity``) and torch to one
thread. In the same process, a straightforward unvectorised implementation of the
same planner (below: per-point normals, per-sample frames, per-hand placement,
deepening, images and LeNet forward passes, NumPy only inside one hand) is timed
as the baseline, and its candidates are compared with the vectorised ones. The
issue-5 goal is at most 100 ms per view; GPD's C++ takes about 0.35 s for 100
samples in a public log. Both wall and CPU time are reported: other jobs share
the machine, and CPU time is what one core spends.

``--baseline-src DIR`` (a checkout of an earlier commit, e.g. ``git worktree add``)
times the default planner of both trees on the same view in separate processes,
alternating, ``--rounds`` times each (this machine's speed drifts by tens of per cent
from minute to minute, so only interleaved rounds compare), and checks that both
return the same grasps, poses and scores to the bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _pin() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ["OMP_NUM_THREADS"] = "1"


# --------------------------------------------------------------------------- baseline


def plan_unvectorised(request: Any, planner: Any) -> tuple[list[Any], dict[str, Any]]:
    """The GPD planner written plainly: loops over points, samples and hands.

    Same definitions as the vectorised pipeline (redsim.grasping), same seed use;
    float64 throughout.
    """
    import torch
    from scipy.spatial import cKDTree

    from redsim import geometry as geo
    from redsim.grasping.base import Grasp
    from redsim.grasping.candidates import orientation_angles

    cfg_c, cfg_k = planner.config.cloud, planner.config.candidates
    hand, clf = planner.hand, planner.classifier
    dcfg = clf.descriptor
    rng = np.random.default_rng(request.seed)
    pose = np.asarray(request.world_T_cam, dtype=np.float64)
    pts = np.asarray(request.points_cam, dtype=np.float64)
    roi = np.asarray(request.roi)

    # ---- preprocess: crop, voxelise (np.unique), normals one voxel at a time
    finite = np.isfinite(pts).all(axis=1)
    roi_pts = pts[finite & roi]
    lo = roi_pts.min(0) - cfg_c.workspace_margin_m
    hi = roi_pts.max(0) + cfg_c.workspace_margin_m
    keep = finite & np.all((pts >= lo) & (pts <= hi), axis=1)
    sub, sub_roi = pts[keep], roi[keep]

    def voxel_centroids(p: np.ndarray, r: np.ndarray, size: float) -> tuple[np.ndarray, ...]:
        cells = ((p - p.min(0)) * (1.0 / size)).astype(np.int64)
        uniq, inv = np.unique(cells, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        cen = np.zeros((len(uniq), 3))
        cnt = np.zeros(len(uniq))
        rc = np.zeros(len(uniq))
        np.add.at(cen, inv, p)
        np.add.at(cnt, inv, 1.0)
        np.add.at(rc, inv, r.astype(float))
        return cen / cnt[:, None], rc * 2 >= cnt, uniq

    vox, vox_roi, cells = voxel_centroids(sub, sub_roi, cfg_c.voxel_size_m)
    coarse, _, _ = voxel_centroids(vox, vox_roi, cfg_c.collision_voxel_size_m)
    index = {tuple(c): i for i, c in enumerate(cells)}
    normals_cam = np.zeros_like(vox)
    for i, c in enumerate(cells):
        nb = [
            index[k]
            for k in (
                (c[0] + a, c[1] + b, c[2] + d)
                for a in (-1, 0, 1)
                for b in (-1, 0, 1)
                for d in (-1, 0, 1)
            )
            if k in index
        ]
        q = vox[nb]
        _, v = np.linalg.eigh(np.cov(q.T, bias=True) if len(q) > 1 else np.eye(3))
        n = v[:, 0]
        normals_cam[i] = n if n @ (-vox[i]) >= 0 else -n
    points = geo.transform_points(pose, vox)
    normals = normals_cam @ pose[:3, :3].T
    coll = geo.transform_points(pose, coarse)
    cam = pose[:3, 3]

    # ---- candidates, one sample and one hand at a time
    roi_idx = np.flatnonzero(vox_roi)
    samples = (
        roi_idx
        if len(roi_idx) <= cfg_k.num_samples
        else np.sort(rng.choice(roi_idx, size=cfg_k.num_samples, replace=False))
    )
    tree = cKDTree(points)
    ap, fw, hd = hand.max_aperture_m, hand.finger_width_m, hand.hand_depth_m
    hx = hand.hand_height_m / 2.0
    palm = hand.palm_box(cfg_k.palm_depth_m)
    d0 = cfg_k.init_bite_m
    nfp = cfg_k.num_finger_placements
    step = ap / nfp
    offsets = -ap / 2.0 + (np.arange(nfp) + 0.5) * step
    reach_y = max(ap + fw, ap / 2.0 + max(abs(palm.lo[1]), abs(palm.hi[1])))
    reach_z = max(d0 + cfg_k.max_deepen_m + cfg_k.deepen_clearance_m, hd + cfg_k.palm_depth_m - d0)
    x_lo, x_hi = min(palm.lo[0], -hx), max(palm.hi[0], hx)
    up_limit = math.sin(math.radians(cfg_k.max_approach_up_deg))
    hands: list[tuple[np.ndarray, int, int, int]] = []
    for s in samples:
        p = points[s]
        dist, idx = tree.query(p, k=min(cfg_k.frame_neighbours, len(points)))
        nb = normals[idx[dist <= cfg_k.frame_radius_m]]
        _, vecs = np.linalg.eigh(nb.T @ nb)
        normal, axis = vecs[:, 2], vecs[:, 0]
        if normal @ normals[s] < 0:
            normal = -normal
        binormal = np.cross(axis, normal)
        rel = coll - p
        a, b, x = rel @ normal, rel @ binormal, rel @ axis
        near = (x >= x_lo) & (x <= x_hi) & (a * a + b * b <= reach_y**2 + reach_z**2)
        a, b, x = a[near], b[near], x[near]
        for j, ang in enumerate(orientation_angles(cfg_k.num_orientations)):
            approach = -(math.cos(ang) * normal + math.sin(ang) * binormal)
            closing = math.cos(ang) * binormal - math.sin(ang) * normal
            if approach[2] > up_limit:
                continue
            z = -(math.cos(ang) * a + math.sin(ang) * b)
            y = math.cos(ang) * b - math.sin(ang) * a
            fingers_x = np.abs(x) <= hx
            palm_x = (x >= palm.lo[0]) & (x <= palm.hi[0])
            free = []
            for c in offsets:
                yc = y - c
                fwin = fingers_x & (z >= d0 - hd) & (z <= d0)
                finger = fwin & (
                    ((yc >= ap / 2) & (yc <= ap / 2 + fw))
                    | ((yc <= -ap / 2) & (yc >= -ap / 2 - fw))
                )
                pwin = palm_x & (z >= d0 - hd - cfg_k.palm_depth_m) & (z < d0 - hd)
                palm_hit = pwin & (yc >= palm.lo[1]) & (yc <= palm.hi[1])
                free.append(not finger.any() and not palm_hit.any())
            best_len, best_end, run = 0, 0, 0
            for k, f in enumerate(free):
                run = run + 1 if f else 0
                if run > best_len:
                    best_len, best_end = run, k
            if best_len == 0:
                continue
            centre = offsets[best_end] - (best_len - 1) * step / 2.0
            yc = y - centre
            limit = d0 + cfg_k.max_deepen_m + cfg_k.deepen_clearance_m
            ahead_f = (
                fingers_x
                & (
                    ((yc >= ap / 2) & (yc <= ap / 2 + fw))
                    | ((yc <= -ap / 2) & (yc >= -ap / 2 - fw))
                )
                & (z > d0)
            )
            if ahead_f.any():
                limit = min(limit, float(z[ahead_f].min()))
            ahead_p = palm_x & (yc >= palm.lo[1]) & (yc <= palm.hi[1]) & (z + hd > d0)
            if ahead_p.any():
                limit = min(limit, float((z[ahead_p] + hd).min()))
            depth = max(limit - cfg_k.deepen_clearance_m, d0)
            inside = fingers_x & (np.abs(yc) < ap / 2) & (z <= depth) & (z >= depth - hd)
            if inside.sum() < cfg_k.min_points:
                continue
            rot = np.stack([axis, closing, approach], axis=1)
            tcp = p + centre * closing + (depth - hand.fingertip_z_m) * approach
            hands.append((geo.make_transform(rot, tcp), int(s), j, int(inside.sum())))

    # ---- images and scores, one hand at a time
    size = dcfg.image_size
    half_w = hand.outer_diameter_m / 2
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    vol_r = float(np.linalg.norm([hx, half_w, (z1 - z0) / 2]))
    steps = np.arange(1, dcfg.shadow_samples + 1) * (dcfg.shadow_length_m / dcfg.shadow_samples)
    scores = []
    for tcp_pose, *_ in hands:
        r, t = tcp_pose[:3, :3], tcp_pose[:3, 3]
        idx = tree.query_ball_point(t + r[:, 2] * (z0 + z1) / 2, vol_r)
        local = (points[idx] - t) @ r
        nrm = normals[idx] @ r
        ok = (np.abs(local[:, 0]) <= hx) & (np.abs(local[:, 1]) <= half_w)
        ok &= (local[:, 2] >= z0) & (local[:, 2] <= z1)
        local, nrm = local[ok], nrm[ok]
        uvw = np.stack(
            [
                (local[:, 0] + hx) / (2 * hx),
                (local[:, 1] + half_w) / (2 * half_w),
                (local[:, 2] - z0) / (z1 - z0),
            ],
            1,
        )
        pix = np.clip((uvw * size).astype(int), 0, size - 1)
        ray = r.T @ ((t - cam) / np.linalg.norm(t - cam))
        shadow = (local[:, None, :] + steps[None, :, None] * ray).reshape(-1, 3)
        sok = (np.abs(shadow[:, 0]) <= hx) & (np.abs(shadow[:, 1]) <= half_w)
        sok &= (shadow[:, 2] >= z0) & (shadow[:, 2] <= z1)
        shadow = shadow[sok]
        spix = np.clip(
            (
                np.stack(
                    [
                        (shadow[:, 0] + hx) / (2 * hx),
                        (shadow[:, 1] + half_w) / (2 * half_w),
                        (shadow[:, 2] - z0) / (z1 - z0),
                    ],
                    1,
                )
                * size
            ).astype(int),
            0,
            size - 1,
        )
        img = np.zeros((dcfg.channels, size, size), dtype=np.float32)
        for proj, (ri, ci, di) in enumerate(((2, 1, 0), (2, 0, 1), (0, 1, 2))):
            cnt = np.zeros((size, size))
            acc = np.zeros((4, size, size))
            np.add.at(cnt, (pix[:, ri], pix[:, ci]), 1.0)
            for ch in range(3):
                np.add.at(acc[ch], (pix[:, ri], pix[:, ci]), nrm[:, ch])
            np.add.at(acc[3], (pix[:, ri], pix[:, ci]), uvw[:, di])
            occ = cnt > 0
            den = np.where(occ, cnt, 1.0)
            base = proj * (dcfg.channels // 3)
            img[base : base + 3] = acc[:3] / den
            img[base + 3] = np.where(occ, 1 - 0.75 * acc[3] / den, 0.0)
            if dcfg.occlusion:
                img[base + 4][spix[:, ri], spix[:, ci]] = 1.0
        with torch.inference_mode():
            logits = clf.net(torch.from_numpy(img[None]))
            scores.append(float(torch.softmax(logits.double(), 1)[0, 1]))

    # ---- rank; final check against the full cloud, one hand at a time
    grasps = []
    boxes = (*hand.finger_boxes(), palm)
    for i in sorted(range(len(hands)), key=lambda i: -scores[i]):
        tcp_pose = hands[i][0]
        local = (points - tcp_pose[:3, 3]) @ tcp_pose[:3, :3]
        if any(np.all((local >= b.lo) & (local <= b.hi), axis=1).any() for b in boxes):
            continue
        grasps.append(Grasp(tcp_pose, hand.max_aperture_m, scores[i]))
        if len(grasps) == planner.config.max_grasps:
            break
    return grasps, {"candidates": len(hands), "hands": hands, "scores": scores}


# --------------------------------------------------------------------------- classifier record


def classifier_section(meta: dict[str, Any], weights: str) -> str:
    """RESULTS.md section of the shipped LeNet: its data and held-out metrics (from its record)."""
    tr, ev, cfg = meta["train"], meta["evaluation"], meta["config"]
    sec = meta["seconds"]
    d = cfg["descriptor"]
    lines = [
        "## GPD classifier (`redsim train gpd`, recorded in the checkpoint)",
        "",
        f"Weights `{weights}`, trained by `{meta.get('command') or 'redsim train gpd'}` at commit "
        f"`{meta['git_commit']}` (seed {cfg['seed']}, torch {meta['torch']}). Descriptor: "
        f"{3 * (5 if d['occlusion'] else 4)} channels x {d['image_size']} x {d['image_size']}.",
        f"Training data: {tr['scenes']} scenes ({', '.join(meta['train_objects'])}), {tr['target_views']} target "
        f"views, {tr['candidates']} labelled candidates ({100 * tr['positive_rate']:.1f} % antipodal, "
        f"{100 * tr['collision_rate']:.1f} % colliding with a full mesh). Held-out objects: "
        f"{', '.join(meta['test_objects'])}.",
        f"Time: data {sec['train_data']:.0f} s + training {sec['training']:.0f} s = "
        f"{sec['train_data'] + sec['training']:.0f} s; held-out evaluation {sec['test_data_and_eval']:.0f} s "
        f"({meta['machine']['cpu_count']} cores, shared).",
        "",
        "| held-out split | scenes | target views | candidates | accuracy | precision | recall | "
        "top-1 precision | top-5 precision | baseline top-1 | baseline top-5 |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    names = {
        "test_views": "new views and layouts, training objects",
        "test_objects": "held-out objects",
    }
    for split, m in ev.items():
        lines.append(
            f"| {names.get(split, split)} | {m['scenes']} | {m['target_views']} | {m['n']} | "
            f"{m['accuracy']:.3f} | {m['precision']:.3f} | {m['recall']:.3f} | "
            f"{m['gpd_top1_precision']:.3f} | {m['gpd_top5_precision']:.3f} | "
            f"{m['baseline_top1_precision']:.3f} | {m['baseline_top5_precision']:.3f} |"
        )
    lines += [
        "",
        "Accuracy, precision and recall: the LeNet at 0.5 on a uniform subset of each target view's "
        "candidates; top-k precision: share of antipodal grasps (full-mesh test) among the planner's "
        "k best over all candidates of the view (500 samples), averaged over target views; the "
        "baseline is the geometric `baseline` planner on the same views.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main


def _timed(fn: Any, repeats: int) -> dict[str, float]:
    walls, cpus = [], []
    out = None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return {
        "wall_median_s": statistics.median(walls),
        "wall_min_s": min(walls),
        "cpu_median_s": statistics.median(cpus),
        "repeats": repeats,
        "result": out,
    }


def _view(seed: int) -> tuple[Any, ...]:
    """The benchmark's view: (scene, points, request, per-object point counts, target)."""
    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.grasping.base import PlanRequest

    sc = scene.sample_scene(seed, num_objects=8)
    sm = scene.build_model(sc, with_robot=False)
    data = sm.make_data()
    with render.SceneRenderer(sm, 480, 640) as r:
        view = r.render_viewpoint(data, geo.Viewpoint(50.0, 120.0), rgb=False, amodal=False)
    assert view.depth_m is not None and view.modal is not None
    pts, rc = geo.unproject_depth(view.depth_m, view.intrinsics)
    ids = view.modal[rc[:, 0], rc[:, 1]]
    counts = np.bincount(ids, minlength=len(sc.objects) + 1)
    target = int(np.argmax(counts[1:])) + 1
    return sc, pts, PlanRequest(pts, view.world_T_cam, ids == target, seed=seed), counts, target


def _worker(out: Path, seed: int, repeats: int, weights: str | None) -> None:
    """Time the default planner of whichever redsim is on the path; write JSON to ``out``."""
    import torch

    torch.set_num_threads(1)
    from redsim.grasping.gpd import GPDPlanner

    request = _view(seed)[2]
    planner = GPDPlanner(weights=weights)
    planner.plan(request)  # warm: weights, caches
    cpus, grasps = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        result = planner.plan(request)
        cpus.append(time.process_time() - c0)
        grasps = [[g.world_T_tcp.tolist(), g.score] for g in result.grasps]
    import redsim

    out.write_text(json.dumps({"cpu_s": cpus, "grasps": grasps, "redsim": redsim.__file__}))


def against_baseline(args: Any) -> dict[str, Any]:
    """The default planner here and in ``args.baseline_src``, interleaved (see module doc)."""
    trees = {
        "this": Path(__file__).resolve().parent.parent,
        "baseline": args.baseline_src.resolve(),
    }
    proc = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=trees["baseline"],
                          capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0 or not (trees["baseline"] / "redsim" / "__init__.py").is_file():
        raise SystemExit(f"--baseline-src {trees['baseline']}: not a git checkout of redsim")
    weights = ["--weights", str(Path(args.weights).resolve())] if args.weights else []
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = list(trees) if r % 2 == 0 else list(reversed(trees))
            for name in order:
                out = Path(tmp) / f"{name}-{r}.json"
                cmd = [sys.executable, __file__, "--worker", str(out), "--seed", str(args.seed),
                       "--repeats", str(args.repeats), *weights]  # fmt: skip
                path = os.pathsep.join(
                    p for p in (str(trees[name]), os.environ.get("PYTHONPATH")) if p
                )
                subprocess.run(
                    cmd, check=True, env=dict(os.environ, PYTHONPATH=path), cwd=trees[name]
                )
                run = json.loads(out.read_text())
                if not Path(run["redsim"]).resolve().is_relative_to(trees[name]):
                    raise SystemExit(f"the {name} run imported {run['redsim']}, not {trees[name]}")
                runs[name].append(run)
    med = {n: [statistics.median(run["cpu_s"]) for run in rs] for n, rs in runs.items()}
    ratios = [b / t for b, t in zip(med["baseline"], med["this"], strict=True)]
    same = all(
        a["grasps"] == b["grasps"] for a, b in zip(runs["this"], runs["baseline"], strict=True)
    )
    return {
        "baseline_commit": proc.stdout.strip(),
        "cpu_median_ms": {n: [1000 * v for v in vs] for n, vs in med.items()},
        "ratios": ratios,
        "same_grasps": same,
        "grasps": len(runs["this"][0]["grasps"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline-repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--weights", default=None, help="GPD checkpoint (default: the shipped one)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--baseline-src", type=Path, default=None)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--worker", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    _pin()
    if args.worker is not None:
        _worker(args.worker, args.seed, args.repeats, args.weights)
        return
    versus = against_baseline(args) if args.baseline_src else None

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import torch
    from _common import git_commit, machine, write_section

    torch.set_num_threads(1)
    from redsim.grasping import candidates as cd
    from redsim.grasping import descriptors as ds
    from redsim.grasping.cloud import preprocess
    from redsim.grasping.corridor import CorridorConfig
    from redsim.grasping.gpd import GPDPlanner, rank_candidates

    sc, pts, request, counts, target = _view(args.seed)
    planner = GPDPlanner(weights=args.weights)
    cfg = planner.config
    # GPD's own pipeline, as the unvectorised baseline implements it: no neighbour rule,
    # no way-in test (the default planner adds both; timed separately)
    core_cfg = dataclasses.replace(
        cfg, max_other_points=None, corridor=CorridorConfig(approach_m=0, rise_m=0, support=False)
    )
    core = GPDPlanner(config=core_cfg, classifier=planner.classifier)

    full = _timed(lambda: planner.plan(request), args.repeats)
    full.pop("result")
    fast = _timed(lambda: core.plan(request), args.repeats)
    result = fast.pop("result")
    # stage breakdown (CPU time, median of the repeats)
    stages: dict[str, list[float]] = {
        k: [] for k in ("preprocess", "candidates", "descriptors", "classifier", "rank")
    }
    for _ in range(args.repeats):
        c0 = time.process_time()
        cloud = preprocess(request.points_cam, request.world_T_cam, request.roi, cfg.cloud)
        c1 = time.process_time()
        cands = cd.generate_candidates(
            cloud, planner.hand, np.random.default_rng(request.seed), cfg.candidates
        )
        c2 = time.process_time()
        images = ds.grasp_images(
            cloud, cands.world_T_tcp, planner.hand, planner.classifier.descriptor
        )
        c3 = time.process_time()
        sc_ = planner.classifier.score(images)
        c4 = time.process_time()
        rank_candidates(
            cloud, cands, sc_, planner.hand, cfg.max_grasps, cfg.candidates.palm_depth_m
        )
        c5 = time.process_time()
        for k, v in zip(stages, (c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4), strict=True):
            stages[k].append(v)
    slow = _timed(lambda: plan_unvectorised(request, planner), args.baseline_repeats)
    slow_grasps, slow_info = slow.pop("result")

    # agreement: same hands (pose to 1e-6 m / rad), same scores, same ranking
    fast_keys = {tuple(np.round(p, 6).ravel()) for p in cands.world_T_tcp}
    slow_keys = {tuple(np.round(h[0], 6).ravel()) for h in slow_info["hands"]}
    common = len(fast_keys & slow_keys)
    same_top = sum(
        np.allclose(a.world_T_tcp, b.world_T_tcp, atol=1e-6)
        for a, b in zip(result.grasps[:10], slow_grasps[:10], strict=False)
    )
    top_score_diff = max(
        (
            abs(a.score - b.score)
            for a, b in zip(result.grasps[:10], slow_grasps[:10], strict=False)
        ),
        default=float("nan"),
    )

    info = machine()
    commit = git_commit()
    load = os.getloadavg()
    ms = {k: 1000 * statistics.median(v) for k, v in stages.items()}
    goal = "reached" if full["wall_median_s"] <= 0.1 else "not reached"
    ratio_wall = slow["wall_median_s"] / fast["wall_median_s"]
    ratio_cpu = slow["cpu_median_s"] / fast["cpu_median_s"]
    lines = [
        "## GPD planning time (`benchmarks/bench_gpd.py`)",
        "",
        f"Machine: {info['cpu']}, 1 of {info['cores']} cores pinned, torch {torch.__version__} with 1 thread; "
        f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min: other jobs share the machine); "
        f"commit `{commit}`, {info['date']}.",
        f"View: scene seed {args.seed} ({len(sc.objects)} objects), 480 x 640, elevation 50, azimuth 120; target "
        f"`{sc.objects[target - 1].name}` ({int(counts[target])} of {len(pts)} points). {cfg.candidates.num_samples} samples, "
        f"{cfg.candidates.num_orientations} orientations, {len(cands)} candidates, descriptor "
        f"{planner.classifier.descriptor.channels} x {planner.classifier.descriptor.image_size} x "
        f"{planner.classifier.descriptor.image_size}.",
        "",
        "| implementation | wall median [ms] | wall min [ms] | CPU median [ms] | ratio (wall / CPU) |",
        "|---|---:|---:|---:|---:|",
        f"| redsim `gpd`, default (with the neighbour rule and the way-in test) | {1000 * full['wall_median_s']:.0f} | "
        f"{1000 * full['wall_min_s']:.0f} | {1000 * full['cpu_median_s']:.0f} | - |",
        f"| redsim `gpd`, GPD's pipeline only (vectorised) | {1000 * fast['wall_median_s']:.0f} | {1000 * fast['wall_min_s']:.0f} | "
        f"{1000 * fast['cpu_median_s']:.0f} | 1 |",
        f"| unvectorised baseline (in this script) | {1000 * slow['wall_median_s']:.0f} | {1000 * slow['wall_min_s']:.0f} | "
        f"{1000 * slow['cpu_median_s']:.0f} | {ratio_wall:.1f}x / {ratio_cpu:.1f}x |",
        "",
        "Stages of GPD's pipeline (CPU median [ms]): "
        + ", ".join(f"{k} {v:.0f}" for k, v in ms.items())
        + f"; per candidate {1000 * fast['cpu_median_s'] / max(1, len(cands)):.3f} ms.",
        f"Agreement: {common} of {len(fast_keys)} vectorised candidates are among the baseline's {len(slow_keys)} "
        f"(float32 vs float64 at interval edges); {same_top} of the top 10 grasps identical, top-10 scores within "
        f"{top_score_diff:.1e}.",
        f"Goals: issue 5, <= 100 ms per view on one core: **{goal}** ({1000 * full['wall_median_s']:.0f} ms wall, default "
        f"planner); issue 15, <= 250 ms of CPU: **{'reached' if full['cpu_median_s'] <= 0.25 else 'not reached'}** "
        f"({1000 * full['cpu_median_s']:.0f} ms). For scale: GPD's C++ takes about 0.35 s for 100 samples in a public log.",
    ]
    if versus is not None:
        r = versus["ratios"]
        lines += [
            "",
            f"Against commit `{versus['baseline_commit']}` (`--baseline-src`), the default planner of each tree in its own "
            f"process, {args.rounds} alternating rounds of {args.repeats} plans (CPU median per round [ms]): this "
            + ", ".join(f"{v:.0f}" for v in versus["cpu_median_ms"]["this"])
            + "; baseline "
            + ", ".join(f"{v:.0f}" for v in versus["cpu_median_ms"]["baseline"])
            + f". Baseline / this per round: {', '.join(f'{x:.2f}' for x in r)} (median {statistics.median(r):.2f}x). "
            f"Same {versus['grasps']} grasps, poses and scores to the bit: **{'yes' if versus['same_grasps'] else 'NO'}**.",
        ]
    markdown = "\n".join(lines)
    print(markdown)
    weights_name = args.weights or "redsim/grasping/weights/gpd_lenet.pt"
    clf_md = classifier_section(planner.classifier.meta, weights_name)
    print(clf_md)
    if not args.no_write:
        write_section(
            "gpd_classifier", clf_md, {"weights": weights_name, "record": planner.classifier.meta}
        )
        write_section(
            "gpd_planning",
            markdown,
            {
                "machine": info,
                "load_average": load,
                "commit": commit,
                "config": {
                    **{k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
                    "planner": cfg.to_dict(),
                    "descriptor": planner.classifier.descriptor.__dict__,
                },
                "vectorised": fast,
                "default_planner": full,
                "unvectorised": slow,
                "against_baseline": versus,
                "stages_cpu_ms": ms,
                "candidates": len(cands),
                "agreement": {
                    "common": common,
                    "vectorised": len(fast_keys),
                    "baseline": len(slow_keys),
                    "top10_same": same_top,
                },
            },
        )


if __name__ == "__main__":
    main()
