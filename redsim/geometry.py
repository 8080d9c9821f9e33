"""Frames, the RED viewpoint grid, camera intrinsics and depth unprojection.

Conventions (docs/architecture.md):

* Transforms are 4x4 homogeneous matrices named ``a_T_b`` (maps points in frame
  ``b`` to frame ``a``). Quaternions are ``wxyz`` (MuJoCo's order). Units are SI.
* Camera frames are **optical** (OpenCV): x right, y down, z forward. A MuJoCo
  camera looks along its -z with +y up; :func:`mujoco_camera_quat` converts.
* Pixels are indexed (row v, column u) and the centre of pixel (u, v) is at the
  continuous image coordinate (u, v) (OpenCV convention).
* A hemisphere viewpoint (elevation, azimuth) places the camera at
  ``center + r * (cos(el) cos(az), cos(el) sin(az), sin(el))`` in the turntable
  frame, looking at ``center``. Azimuth is measured counter-clockwise about +z
  from the turntable's +x axis. The image's "up" is world +z projected onto the
  image plane, so the turntable is never upside down and there is no roll.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from redsim.errors import InvalidValueError

FloatArray = NDArray[np.float64]

# RED's grid (docs/paper.md): 5 elevations x 36 azimuths on a 0.5 m hemisphere.
ELEVATIONS_DEG: tuple[int, ...] = (30, 40, 50, 60, 70)
AZIMUTHS_DEG: tuple[int, ...] = tuple(range(0, 360, 10))
NUM_VIEWPOINTS = len(ELEVATIONS_DEG) * len(AZIMUTHS_DEG)
VIEW_RADIUS_M = 0.5
# Continuous viewpoints accepted by the renderer (degrees, exclusive of the pole).
ELEVATION_RANGE_DEG = (0.0, 89.0)


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of ``height`` x ``width``."""

    fx: float
    """Focal length along columns [px]."""
    fy: float
    """Focal length along rows [px]."""
    cx: float
    """Principal point column [px], pixel-centre convention."""
    cy: float
    """Principal point row [px], pixel-centre convention."""
    width: int
    """Image columns [px]."""
    height: int
    """Image rows [px]."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InvalidValueError(f"image size must be positive, got {self.height}x{self.width}")
        if not (self.fx > 0 and self.fy > 0):
            raise InvalidValueError(f"focal lengths must be positive, got {self.fx}, {self.fy}")

    @property
    def matrix(self) -> FloatArray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, height: int, width: int) -> Intrinsics:
        """The same lens at another resolution (same field of view)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=width,
            height=height,
        )

    def project(self, points_cam: ArrayLike) -> FloatArray:
        """Project optical-frame points (N, 3) to pixel coordinates (N, 2) as (u, v)."""
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], -1)

    def to_dict(self) -> dict[str, float | int]:
        return dataclasses.asdict(self)


# Intel RealSense D435 colour intrinsics of RED (docs/paper.md), 480 x 640.
D435 = Intrinsics(fx=615.747, fy=616.041, cx=317.017, cy=241.722, width=640, height=480)
DEPTH_SCALE = 1000.0  # depth on disk: uint16 millimetres


def parse_resolution(text: str) -> tuple[int, int]:
    """Parse ``"480x640"`` (rows x columns) into (height, width)."""
    try:
        rows, cols = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InvalidValueError(
            f"resolution {text!r} is not ROWSxCOLUMNS, e.g. 480x640 or 120x160"
        ) from None
    if rows <= 0 or cols <= 0 or rows * 4 != cols * 3:
        raise InvalidValueError(
            f"resolution {text!r} must be positive with the D435 aspect 3:4 (e.g. 480x640, 240x320, 120x160)"
        )
    return rows, cols


# --------------------------------------------------------------------------- viewpoints


@dataclasses.dataclass(frozen=True, order=True)
class Viewpoint:
    """A camera position on the viewing hemisphere, in degrees."""

    elevation_deg: float
    azimuth_deg: float

    def __post_init__(self) -> None:
        el, az = self.elevation_deg, self.azimuth_deg
        lo, hi = ELEVATION_RANGE_DEG
        if not (math.isfinite(el) and lo < el <= hi):
            raise InvalidValueError(
                f"elevation {el!r} deg is out of range; valid: ({lo:g}, {hi:g}] deg "
                f"(RED grid: {', '.join(map(str, ELEVATIONS_DEG))})"
            )
        if not math.isfinite(az):
            raise InvalidValueError(
                f"azimuth {az!r} deg is not finite; valid: any real, wrapped to [0, 360)"
            )

    @property
    def azimuth_wrapped_deg(self) -> float:
        return self.azimuth_deg % 360.0

    @property
    def on_grid(self) -> bool:
        return self.elevation_deg in ELEVATIONS_DEG and self.azimuth_wrapped_deg in AZIMUTHS_DEG

    @property
    def index(self) -> int:
        """Grid index ``elevation_index * 36 + azimuth_index``; raises off the grid."""
        return viewpoint_index(self.elevation_deg, self.azimuth_deg)


def viewpoint_index(elevation_deg: float, azimuth_deg: float) -> int:
    """Index of a grid viewpoint: ``ELEVATIONS_DEG.index(el) * 36 + az // 10``."""
    az = float(azimuth_deg) % 360.0
    if elevation_deg not in ELEVATIONS_DEG or az not in AZIMUTHS_DEG:
        raise InvalidValueError(
            f"viewpoint (elevation {elevation_deg}, azimuth {azimuth_deg}) is not on the RED grid; "
            f"valid elevations {list(ELEVATIONS_DEG)}, azimuths 0..350 step 10"
        )
    return ELEVATIONS_DEG.index(int(elevation_deg)) * len(AZIMUTHS_DEG) + AZIMUTHS_DEG.index(
        int(az)
    )


def viewpoint_from_index(index: int) -> Viewpoint:
    """The grid viewpoint with this index (0..179)."""
    if not (isinstance(index, int | np.integer) and 0 <= index < NUM_VIEWPOINTS):
        raise InvalidValueError(
            f"viewpoint index {index!r} is out of range; valid: 0..{NUM_VIEWPOINTS - 1}"
        )
    e, a = divmod(int(index), len(AZIMUTHS_DEG))
    return Viewpoint(float(ELEVATIONS_DEG[e]), float(AZIMUTHS_DEG[a]))


def grid_viewpoints() -> Iterator[Viewpoint]:
    """All 180 RED viewpoints in index order."""
    for i in range(NUM_VIEWPOINTS):
        yield viewpoint_from_index(i)


def snap_to_grid(elevation_deg: float, azimuth_deg: float) -> Viewpoint:
    """The nearest grid viewpoint (elevation clamped to 30..70, azimuth wrapped)."""
    els = np.asarray(ELEVATIONS_DEG, dtype=float)
    el = float(els[np.argmin(np.abs(els - elevation_deg))])
    az = float(round((azimuth_deg % 360.0) / 10.0) * 10 % 360)
    return Viewpoint(el, az)


# --------------------------------------------------------------------------- SE(3)


def check_transform(pose: ArrayLike, what: str, *, rigid: bool = False) -> FloatArray:
    """``pose`` as a float64 4x4, or an :class:`InvalidValueError` naming ``what``.

    Always: finite and 4x4. With ``rigid`` also a proper rotation (orthonormal, det +1,
    to 1e-6) and a last row 0 0 0 1.
    """
    arr = np.asarray(pose, dtype=np.float64)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise InvalidValueError(f"{what} must be a finite 4x4 transform")
    if rigid:
        rot = arr[:3, :3]
        if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-6 or np.linalg.det(rot) < 0:
            raise InvalidValueError(f"{what} must have a proper rotation")
        if np.abs(arr[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9:
            raise InvalidValueError(f"{what} must have a last row 0 0 0 1")
    return arr


def make_transform(rotation: ArrayLike, translation: ArrayLike) -> FloatArray:
    """4x4 transform from a 3x3 rotation and a 3-vector."""
    t = np.eye(4)
    t[:3, :3] = np.asarray(rotation, dtype=np.float64)
    t[:3, 3] = np.asarray(translation, dtype=np.float64)
    return t


def invert_transform(a_T_b: ArrayLike) -> FloatArray:
    """``b_T_a`` from ``a_T_b`` (rigid transforms only)."""
    t = np.asarray(a_T_b, dtype=np.float64)
    r = t[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


def transform_points(a_T_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Apply ``a_T_b`` to points (N, 3)."""
    p = np.asarray(points_b, dtype=np.float64)
    t = np.asarray(a_T_b, dtype=np.float64)
    return p @ t[:3, :3].T + t[:3, 3]


def quat_to_matrix(quat_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix of a unit quaternion (wxyz)."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rotation: ArrayLike) -> FloatArray:
    """Unit quaternion (wxyz, w >= 0) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(
            [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        )
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(
            [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(
            [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rotation_z(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> FloatArray:
    """``world_T_cam`` (optical frame) of a camera at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise InvalidValueError("look_at: viewing direction is parallel to the up vector")
    right /= norm
    down = np.cross(forward, right)
    return make_transform(np.stack([right, down, forward], axis=1), eye)


def hemisphere_pose(
    viewpoint: Viewpoint,
    radius_m: float = VIEW_RADIUS_M,
    center_T: FloatArray | None = None,
) -> FloatArray:
    """``world_T_cam`` (optical frame) of a hemisphere viewpoint.

    ``center_T`` is the world pose of the hemisphere centre (the turntable top at
    angle 0); azimuth is measured in its frame. Identity when None.
    """
    if not (math.isfinite(radius_m) and radius_m > 0):
        raise InvalidValueError(f"radius {radius_m!r} m must be positive")
    el = math.radians(viewpoint.elevation_deg)
    az = math.radians(viewpoint.azimuth_deg)
    eye = radius_m * np.array(
        [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    )
    local = look_at(eye, np.zeros(3))
    return local if center_T is None else center_T @ local


# optical (x right, y down, z forward) -> MuJoCo camera (x right, y up, z back)
OPTICAL_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])


def mujoco_camera_quat(world_R_optical: ArrayLike) -> FloatArray:
    """MuJoCo camera quaternion (wxyz) for an optical-frame orientation."""
    return matrix_to_quat(np.asarray(world_R_optical) @ OPTICAL_TO_MUJOCO)


def optical_from_mujoco(world_R_mjcam: ArrayLike) -> FloatArray:
    """Optical-frame rotation of a MuJoCo camera's frame rotation."""
    return np.asarray(world_R_mjcam) @ OPTICAL_TO_MUJOCO


# --------------------------------------------------------------------------- depth


def unproject_depth(
    depth_m: NDArray[np.floating], intrinsics: Intrinsics, stride: int = 1
) -> tuple[FloatArray, NDArray[np.intp]]:
    """Back-project a z-depth image to optical-frame points.

    Pixels with depth 0 or non-finite are dropped. Returns ``(points (N, 3),
    pixel_rc (N, 2))`` with the (row, column) of each point.
    """
    if depth_m.shape != (intrinsics.height, intrinsics.width):
        raise InvalidValueError(
            f"depth image is {depth_m.shape}, intrinsics are for {(intrinsics.height, intrinsics.width)}"
        )
    if stride < 1:
        raise InvalidValueError(f"stride must be >= 1, got {stride}")
    d = depth_m[::stride, ::stride].astype(np.float64)
    rows = np.arange(0, intrinsics.height, stride)
    cols = np.arange(0, intrinsics.width, stride)
    vv, uu = np.meshgrid(rows, cols, indexing="ij")
    valid = np.isfinite(d) & (d > 0)
    z = d[valid]
    u = uu[valid].astype(np.float64)
    v = vv[valid].astype(np.float64)
    pts = np.stack(
        [(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], -1
    )
    return pts, np.stack([vv[valid], uu[valid]], -1)
