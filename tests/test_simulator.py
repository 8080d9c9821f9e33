"""The Real Embodied Simulator: observations equal a direct computation from the dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from redsim import geometry as geo
from redsim.dataset.readers import open_dataset
from redsim.envs.simulator import EmbodiedSimulator, NoiseConfig
from redsim.errors import InvalidValueError
from redsim.observation import ObservationConfig


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(dataset_dir, cache_dir=tmp_path_factory.mktemp("cache"))


def _reference_cloud(
    dataset_dir: Path, sid: str, view: int, stride: int
) -> dict[tuple[int, int], tuple]:
    """What the released code does: read the view, unproject every stride-th pixel, drop zero depth."""
    rec = open_dataset(dataset_dir).view(sid, view)
    assert rec.depth_m is not None and rec.modal is not None
    out = {}
    k = rec.intrinsics
    for r in range(0, k.height, stride):
        for c in range(0, k.width, stride):
            z = float(rec.depth_m[r, c])
            if z > 0:
                out[(r, c)] = (
                    (c - k.cx) * z / k.fx,
                    (r - k.cy) * z / k.fy,
                    z,
                    int(rec.modal[r, c]),
                )
    return out


def test_points_are_the_unprojected_valid_pixels(sim: EmbodiedSimulator, dataset_dir: Path) -> None:
    """Every observed point is a stride-3 pixel of the view unprojected with the intrinsics, its flag
    is +1 exactly on the target's pixels, and the N points are distinct (no replacement)."""
    sid = sim.scene_ids[0]
    ref = _reference_cloud(dataset_dir, sid, 40, 3)
    target = int(sim.instance_ids[0][0])
    obs = sim.observe(sid, 40, target, np.random.default_rng(0))
    assert obs.points.shape == (1024, 4) and obs.points.dtype == np.float32
    k = sim.reader.intrinsics
    pixels = set()
    for x, y, z, flag in obs.points.astype(np.float64):
        rc = (round(y / z * k.fy + k.cy), round(x / z * k.fx + k.cx))
        assert rc in ref
        pixels.add(rc)
        np.testing.assert_allclose((x, y, z), ref[rc][:3], atol=1e-5)
        assert flag == (1.0 if ref[rc][3] == target else -1.0)
    assert len(pixels) == min(1024, len(ref))
    assert obs.psi == pytest.approx(open_dataset(dataset_dir).view(sid, 40).visibility[0])


def test_same_seed_same_observation_and_batch_matches_single(sim: EmbodiedSimulator) -> None:
    """A seeded generator gives the same points; the batched path returns what single calls do."""
    sid = sim.scene_ids[1]
    t = int(sim.instance_ids[1][0])
    a = sim.observe(sid, 7, t, np.random.default_rng(3)).points
    b = sim.observe(sid, 7, t, np.random.default_rng(3)).points
    assert np.array_equal(a, b)
    batch = sim.observe_batch(
        np.array([1, 1]), np.array([7, 8]), np.array([t, t]), np.random.default_rng(3)
    )
    assert batch["points"].shape == (2, 1024, 4)
    assert np.array_equal(batch["points"][0], a)


def test_pose_snaps_to_the_nearest_grid_view(sim: EmbodiedSimulator) -> None:
    """Any camera pose is answered by the grid viewpoint nearest to it."""
    center = sim.reader.world_T_center
    pose = geo.hemisphere_pose(geo.Viewpoint(43.0, 127.0), 0.55, center)
    assert sim.snap(pose) == geo.viewpoint_index(40, 130)
    obs = sim.observe(sim.scene_ids[0], pose, int(sim.instance_ids[0][0]), np.random.default_rng(0))
    assert obs.view == geo.viewpoint_index(40, 130)


def test_normalised_and_paper_sized_observations(dataset_dir: Path, tmp_path: Path) -> None:
    """The paper's 3000 points work, and normalised clouds are centred with unit max norm."""
    sim = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=3000, normalize=True), cache_dir=tmp_path
    )
    obs = sim.observe(sim.scene_ids[0], 100, int(sim.instance_ids[0][0]), np.random.default_rng(0))
    xyz = obs.points[:, :3]
    assert obs.points.shape == (3000, 4)
    np.testing.assert_allclose(xyz.mean(axis=0), 0.0, atol=1e-5)
    assert np.linalg.norm(xyz, axis=1).max() == pytest.approx(1.0, abs=1e-5)


def test_noise_is_seeded_and_does_what_it_says(dataset_dir: Path, sim: EmbodiedSimulator) -> None:
    """Depth noise moves points along their rays, erosion shrinks and dilation grows the target
    mask, pose jitter moves the returned pose; all reproducible from the seed."""
    sid, view = sim.scene_ids[0], 60
    target = int(sim.instance_ids[0][np.argmax(sim.visibility[0, view])])
    clean = sim.observe(sid, view, target, np.random.default_rng(1), images=True)
    noisy_sim = EmbodiedSimulator(
        dataset_dir,
        noise=NoiseConfig(depth_sigma_at_1m=0.01, pose_jitter_m=0.002, pose_jitter_deg=0.5),
        cache_dir=sim.cache_dir.parent,
    )
    n1 = noisy_sim.observe(sid, view, target, np.random.default_rng(1))
    n2 = noisy_sim.observe(sid, view, target, np.random.default_rng(1))
    assert np.array_equal(n1.points, n2.points) and np.array_equal(n1.world_T_cam, n2.world_T_cam)
    assert not np.allclose(n1.points[:, 2], clean.points[:, 2])
    ratio = n1.points[:, :2] / n1.points[:, 2:3] - clean.points[:, :2] / clean.points[:, 2:3]
    assert np.abs(ratio).max() < 1e-5  # along the ray
    assert 0 < np.linalg.norm(n1.world_T_cam[:3, 3] - clean.world_T_cam[:3, 3]) < 0.02
    sizes = []
    for k in (2, 0, -2):
        morph = EmbodiedSimulator(
            dataset_dir, noise=NoiseConfig(mask_morph_px=k), cache_dir=sim.cache_dir.parent
        )
        o = morph.observe(sid, view, target, np.random.default_rng(1), images=True)
        assert o.target_mask is not None
        sizes.append(int(o.target_mask.sum()))
    assert sizes[0] < sizes[1] < sizes[2]
    assert clean.target_mask is not None and sizes[1] == int(clean.target_mask.sum())


def test_bad_queries_raise(sim: EmbodiedSimulator) -> None:
    """Unknown instances and out-of-range views raise errors that list what is valid."""
    with pytest.raises(InvalidValueError, match="valid"):
        sim.observe(sim.scene_ids[0], 0, 99, np.random.default_rng(0))
    with pytest.raises(InvalidValueError, match=r"0\.\.179"):
        sim.observe(sim.scene_ids[0], 180, int(sim.instance_ids[0][0]), np.random.default_rng(0))
    with pytest.raises(InvalidValueError, match="cache_points"):
        ObservationConfig(num_points=5000, cache_points=4096)
