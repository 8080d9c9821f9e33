"""Frames, the viewpoint grid and intrinsics (redsim.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from redsim import geometry as geo
from redsim.errors import InvalidValueError, RedsimError


def test_grid_has_red_layout() -> None:
    """The grid is RED's: 5 elevations x 36 azimuths, index = elevation_index * 36 + azimuth / 10."""
    vps = list(geo.grid_viewpoints())
    assert len(vps) == geo.NUM_VIEWPOINTS == 180
    assert {v.elevation_deg for v in vps} == {30, 40, 50, 60, 70}
    assert geo.viewpoint_index(50, 120) == 2 * 36 + 12
    for i, v in enumerate(vps):
        assert v.index == i
        assert geo.viewpoint_from_index(i) == v


def test_azimuth_wraps_and_snaps() -> None:
    """Azimuths wrap modulo 360 and arbitrary poses snap to the nearest grid viewpoint."""
    assert geo.viewpoint_index(30, 370) == geo.viewpoint_index(30, 10)
    assert geo.snap_to_grid(33.0, 356.0) == geo.Viewpoint(30.0, 0.0)
    assert geo.snap_to_grid(88.0, 124.0) == geo.Viewpoint(70.0, 120.0)


@pytest.mark.parametrize(
    "bad", [(90.0, 0.0), (-5.0, 0.0), (float("nan"), 0.0), (40.0, float("inf"))]
)
def test_invalid_viewpoint_raises_with_range(bad: tuple[float, float]) -> None:
    """An invalid viewpoint raises a RedsimError that states the valid range."""
    with pytest.raises(RedsimError, match="valid"):
        geo.Viewpoint(*bad)


def test_off_grid_index_and_bad_index_raise() -> None:
    """Off-grid viewpoints have no index; out-of-range indices name 0..179."""
    with pytest.raises(InvalidValueError, match="valid elevations"):
        geo.viewpoint_index(45, 0)
    with pytest.raises(InvalidValueError, match=r"0\.\.179"):
        geo.viewpoint_from_index(180)


def test_hemisphere_pose_looks_at_center_with_world_up(rng: np.random.Generator) -> None:
    """A viewpoint's camera sits at radius 0.5 m at its elevation, looks at the centre, and has no roll."""
    for _ in range(20):
        vp = geo.Viewpoint(float(rng.uniform(5, 85)), float(rng.uniform(0, 360)))
        pose = geo.hemisphere_pose(vp)
        eye, rot = pose[:3, 3], pose[:3, :3]
        assert np.linalg.norm(eye) == pytest.approx(0.5)
        assert math.degrees(math.asin(eye[2] / 0.5)) == pytest.approx(vp.elevation_deg)
        assert math.degrees(math.atan2(eye[1], eye[0])) % 360 == pytest.approx(vp.azimuth_deg % 360)
        np.testing.assert_allclose(rot[:, 2], -eye / np.linalg.norm(eye), atol=1e-12)  # forward
        assert abs(rot[2, 0]) < 1e-12  # image x axis is horizontal: no roll
        assert rot[2, 1] < 0  # image y (down) points down in the world
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)


def test_quaternion_roundtrip(rng: np.random.Generator) -> None:
    """matrix_to_quat inverts quat_to_matrix (wxyz, w >= 0)."""
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(geo.matrix_to_quat(geo.quat_to_matrix(q)), q, atol=1e-10)


def test_transform_inverse(rng: np.random.Generator) -> None:
    """invert_transform(T) @ T is the identity and transform_points agrees with matrix products."""
    q = rng.normal(size=4)
    t = geo.make_transform(geo.quat_to_matrix(q), rng.normal(size=3))
    np.testing.assert_allclose(geo.invert_transform(t) @ t, np.eye(4), atol=1e-12)
    p = rng.normal(size=(5, 3))
    np.testing.assert_allclose(geo.transform_points(t, p), (t[:3, :3] @ p.T).T + t[:3, 3])


def test_intrinsics_scale_and_unproject_roundtrip(rng: np.random.Generator) -> None:
    """Scaled intrinsics keep the field of view; unprojecting depth inverts the projection."""
    k = geo.D435.scaled(120, 160)
    assert k.fx == pytest.approx(geo.D435.fx / 4)
    assert (k.cx + 0.5) * 4 - 0.5 == pytest.approx(geo.D435.cx)
    depth = rng.uniform(0.3, 1.0, size=(k.height, k.width)).astype(np.float32)
    depth[0, 0] = 0.0  # invalid depth is dropped
    pts, rc = geo.unproject_depth(depth, k, stride=1)
    assert len(pts) == depth.size - 1
    uv = k.project(pts)
    np.testing.assert_allclose(uv[:, 0], rc[:, 1], atol=1e-4)
    np.testing.assert_allclose(uv[:, 1], rc[:, 0], atol=1e-4)
    with pytest.raises(InvalidValueError):
        geo.unproject_depth(depth[:10], k)


@pytest.mark.parametrize("text", ["480x641", "abc", "0x0", "480"])
def test_bad_resolution_raises(text: str) -> None:
    """Resolutions must be ROWSxCOLUMNS with the D435 aspect."""
    with pytest.raises(InvalidValueError, match=r"e\.g\."):
        geo.parse_resolution(text)
