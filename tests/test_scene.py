"""Clutter scenes: sampling, settling, determinism, serialisation and rebuilding."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from redsim import geometry as geo
from redsim import scene
from redsim.assets import catalog, robot
from redsim.errors import InvalidValueError, SceneError, UnknownNameError
from redsim.scene import sampling
from tests.conftest import assert_no_warnings

SEED = 3


@pytest.fixture(scope="module")
def sampled() -> scene.Scene:
    return scene.sample_scene(SEED)


def _model_bytes(model: mujoco.MjModel) -> bytes:
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def test_scene_has_red_object_count(sampled: scene.Scene) -> None:
    """A sampled scene holds 3 to 8 distinct classes with instance ids 1..N and RED class ids."""
    assert 3 <= len(sampled.objects) <= 8
    assert len(set(sampled.names)) == len(sampled.names)
    for i, obj in enumerate(sampled.objects, start=1):
        assert obj.instance_id == i
        assert obj.class_id == catalog.spec(obj.name).class_id


def test_same_seed_same_scene_bit_for_bit(sampled: scene.Scene) -> None:
    """Sampling twice with one seed gives identical poses to the last bit; another seed differs."""
    again = scene.sample_scene(SEED)
    assert again.to_json() == sampled.to_json()
    assert scene.sample_scene(SEED + 2).to_json() != sampled.to_json()


def test_settled_scene_stays_at_rest_on_the_turntable(sampled: scene.Scene) -> None:
    """Rebuilt with the robot, the settled objects stay put (< 1 mm, < 1 deg in 1 s) on the turntable."""
    sm = scene.build_model(sampled, with_robot=True)
    m, data = sm.model, sm.make_data()
    start = sm.object_poses_world(data)
    arm_q = np.array([m.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
    arm_v = np.array([m.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
    act = np.array([m.actuator(a).id for a in robot.ARM_ACTUATORS])
    q_home = data.qpos[arm_q].copy()
    for _ in range(round(1.0 / m.opt.timestep)):
        data.ctrl[act] = (
            data.qfrc_bias[arm_v] + 400 * (q_home - data.qpos[arm_q]) - 40 * data.qvel[arm_v]
        )
        mujoco.mj_step(m, data)
    assert_no_warnings(data)
    end = sm.object_poses_world(data)
    moved = np.linalg.norm(end[:, :3, 3] - start[:, :3, 3], axis=1)
    assert moved.max() < 1e-3, moved
    for a, b in zip(start, end, strict=True):
        cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 1.0
    ok, reason = sampling._supported_on_turntable(sm, data)
    assert ok, reason
    # every object is above the platter and within its radius
    tt = geo.invert_transform(sm.turntable_pose(data))
    for pose in end:
        local = geo.transform_points(tt, pose[:3, 3][None])[0]
        assert local[2] > 0 and np.hypot(local[0], local[1]) < 0.2


def test_a_scene_is_at_rest_or_refused(sampled: scene.Scene) -> None:
    """Sampling checks the finished scene: rebuilt from its saved poses and simulated 3 s, no
    object moves more than 2 mm on the turntable (the drift is recorded in its info, and an
    independent rerun of the check agrees); a scene held to a stricter bound is refused with
    a SceneError that says it is not at rest."""
    assert sampled.info["drift_m"] <= 0.002
    assert sampling.scene_drift(sampled, 3.0) == pytest.approx(sampled.info["drift_m"], abs=1e-6)
    strict = sampling.SettleConfig(max_drift_m=1e-12)
    with pytest.raises(SceneError, match="not at rest"):
        scene.sample_scene(SEED, config=strict)


def test_rebuild_gives_the_identical_model(sampled: scene.Scene) -> None:
    """The JSON round trip rebuilds a byte-identical MuJoCo model."""
    again = scene.Scene.from_dict(json.loads(sampled.to_json()))
    assert again == sampled
    a = scene.build_model(sampled, with_robot=True).model
    b = scene.build_model(again, with_robot=True).model
    assert _model_bytes(a) == _model_bytes(b)


def test_save_load_roundtrip(tmp_path, sampled: scene.Scene) -> None:  # type: ignore[no-untyped-def]
    """Scene.save writes JSON atomically and Scene.load reads the same scene back."""
    path = sampled.save(tmp_path / "deep" / "scene.json")
    assert scene.Scene.load(path) == sampled
    assert not list(path.parent.glob(".*.tmp"))


def test_unknown_object_name_lists_valid_names() -> None:
    """An unknown object class raises UnknownNameError naming all 17 valid classes."""
    with pytest.raises(UnknownNameError, match=r"valid: .*cola"):
        scene.sample_scene(0, names=["cola", "teapot"])


@pytest.mark.parametrize(
    "kwargs", [{"num_objects": 0}, {"num_objects": 18}, {"names": ["cola", "cola"]}]
)
def test_bad_sampling_arguments_raise(kwargs: dict) -> None:
    """Out-of-range object counts and duplicate names raise InvalidValueError."""
    with pytest.raises(InvalidValueError):
        scene.sample_scene(0, **kwargs)


def test_two_of_a_kind_is_allowed_when_asked() -> None:
    """With allow_repeats a class may appear twice: two instances, own ids and bodies, both
    seen in a render's instance mask."""
    from redsim import render

    names = ["cup", "orange", "cup"]
    with pytest.raises(InvalidValueError, match="allow_repeats"):
        scene.sample_scene(5, names=names)
    sc = scene.sample_scene(5, names=names, allow_repeats=True)
    assert [o.name for o in sc.objects] == names and [o.instance_id for o in sc.objects] == [
        1,
        2,
        3,
    ]
    sm = scene.build_model(sc, with_robot=False)
    assert len(set(sm.object_body_ids.tolist())) == 3
    data = sm.make_data()
    with render.SceneRenderer(sm, 120, 160) as r:
        view = r.render_viewpoint(data, geo.Viewpoint(60.0, 30.0), rgb=False, amodal=False)
    assert {1, 3} <= set(np.unique(view.need("modal")).tolist())


def test_corrupt_scene_file_names_the_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A missing, non-JSON or malformed scene file raises a RedsimError that names it."""
    missing = tmp_path / "missing.json"
    with pytest.raises(SceneError, match=r"missing\.json"):
        scene.Scene.load(missing)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SceneError, match=r"bad\.json"):
        scene.Scene.load(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"format_version": 1, "objects": [{"name": "cola"}]}))
    with pytest.raises(InvalidValueError, match=r"wrong\.json"):
        scene.Scene.load(wrong)


def test_masks_of_a_sampled_scene(sampled: scene.Scene) -> None:
    """Rendered views of a real scene: every amodal mask contains its modal mask, psi is in [0, 1],
    the cropped amodal passes equal full-frame ones, and every object appears in some view."""
    from redsim import render

    sm = scene.build_model(sampled, with_robot=True)
    data = sm.make_data()
    seen = np.zeros(len(sampled.objects), dtype=bool)
    with render.SceneRenderer(sm, 120, 160) as r:
        assert r.instance_ids == tuple(range(1, len(sampled.objects) + 1))
        for index in (0, 40, 75, 110, 150, 179):
            view = r.render_viewpoint(data, geo.viewpoint_from_index(index), rgb=False)
            assert view.modal is not None and view.amodal is not None
            for row, iid in enumerate(view.instance_ids):
                assert not np.any((view.modal == iid) & ~view.amodal[row]), (index, iid)
            psi = view.visibility
            assert np.all((psi >= 0) & (psi <= 1))
            seen |= view.amodal.any(axis=(1, 2))
            # cropped passes match full-frame ones up to pixels whose centre lies on an edge
            differ = int((view.amodal != r.render_amodal_full_frame(data)).sum())
            assert differ <= max(2, view.amodal.sum() // 2000), (index, differ)
            assert view.amodal_fixup_pixels <= 2
    assert seen.all()
