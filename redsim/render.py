"""Headless rendering: RGB, z-depth, modal and amodal instance masks, visibility.

One :class:`Renderer` draws one compiled model offscreen, through an OpenGL context
(EGL by default, OSMesa as fallback; see :mod:`redsim._gl`) that every renderer of the
process shares: on llvmpipe a new context compiles its shaders again on first use, which
made each renderer cost about 0.17 s instead of 0.01-0.04 s. It renders from a named
model camera or from any ``world_T_cam`` pose (the dataset camera
``view_camera`` is moved there), always with the D435 intrinsics scaled to the
image size. Shadows, reflections and anti-aliasing are off: they cost a lot on
llvmpipe and a depth camera has none of them.

Masks:

* **modal**: instance id per pixel, 0 for background (table, turntable, floor, sky);
* **amodal**: for each object, the pixels it would cover if it were alone in the
  scene (RED's amodal masks; truncation by the image border is not occlusion);
* **visibility** psi = |modal_i| / |amodal_i| (docs/paper.md), 0 for an object
  outside the image.

The robot can be hidden (dataset views) by listing its geoms in ``hidden_geoms``.
"""

from __future__ import annotations

import atexit
import os
from typing import TypeVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import _gl
from redsim import geometry as geo
from redsim.errors import InvalidValueError, RenderError
from redsim.occlusion import occlusion_from_depth
from redsim.randomization import Randomization, Randomizer, camera_image, d435_depth
from redsim.scene import SceneModel
from redsim.view import View

_R = TypeVar("_R", bound="Renderer")
_FAR_AWAY = 1.0e6  # [m] hidden geoms are moved here, beyond the far clip plane


_SHARED: dict[int, object] = {}
"""The process's shared GL context, by process id (a forked child makes its own)."""


def shared_context():  # type: ignore[no-untyped-def]
    """The GL context shared by this process's renderers, made current (created on first
    use, freed at exit). Offscreen rendering goes to each renderer's own framebuffer, so
    the context's size does not matter."""
    pid = os.getpid()
    ctx = _SHARED.get(pid)
    if ctx is None:
        ctx = _make_context(640, 480)
        _SHARED.clear()  # a context inherited through fork is not usable here
        _SHARED[pid] = ctx
        atexit.register(_free_shared, pid)
    else:
        ctx.make_current()  # type: ignore[attr-defined]
    return ctx


def _free_shared(pid: int) -> None:
    ctx = _SHARED.pop(pid, None)
    if ctx is not None and pid == os.getpid():
        try:
            ctx.free()  # type: ignore[attr-defined]
        except Exception:
            pass


def _make_context(width: int, height: int):  # type: ignore[no-untyped-def]
    """An offscreen GL context: ``MUJOCO_GL`` if set, else EGL, then OSMesa."""
    import os
    import sys

    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in ("egl", "osmesa"):
        backends = [requested]
    elif requested in ("", "enable", "enabled", "on", "true", "1") and sys.platform.startswith(
        "linux"
    ):
        backends = ["egl", "osmesa"]
    else:
        backends = ["glfw"]
    errors = []
    for name in backends:
        try:
            if name == "egl":
                from mujoco.egl import GLContext
            elif name == "osmesa":
                from mujoco.osmesa import GLContext  # type: ignore[no-redef]
            else:
                from mujoco.glfw import GLContext  # type: ignore[no-redef]
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as exc:  # ImportError, RuntimeError from EGL, ...
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise RenderError(
        "cannot create a headless OpenGL context ("
        + "; ".join(errors)
        + "); "
        + _gl.missing_packages_hint()
    )


def _sky_colour(model: mujoco.MjModel) -> NDArray[np.uint8]:
    """The mean colour of the model's skybox texture (redsim's is flat), else black."""
    for t in range(model.ntex):
        if model.tex_type[t] == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            adr, n = (
                model.tex_adr[t],
                model.tex_width[t] * model.tex_height[t] * model.tex_nchannel[t],
            )
            pixels = model.tex_data[adr : adr + n].reshape(-1, model.tex_nchannel[t])[:, :3]
            return pixels.mean(axis=0).round().astype(np.uint8)
    return np.zeros(3, dtype=np.uint8)


class Renderer:
    """Offscreen renderer for one model.

    Args:
      model: the compiled model.
      height, width: image size [px]; 3:4 like the D435 (480 x 640 by default).
      camera: the model camera moved by :meth:`render_view` (``view_camera``).
      instance_of_geom: (ngeom,) instance id of every geom, 0 for non-objects.
      hidden_geoms: geom ids never drawn (e.g. the robot in dataset views).
      own_context: give this renderer a GL context of its own instead of the process's
        shared one (:func:`shared_context`), e.g. to render from another thread.
      randomization: domain randomisation of RGB and depth
        (:class:`redsim.randomization.Randomization`); off by default. When on, draw the
        scene's appearance with :meth:`randomize_scene` and pass each view's generator
        to :meth:`render_view` (``rng``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        height: int = 480,
        width: int = 640,
        *,
        camera: str = "view_camera",
        instance_of_geom: NDArray[np.integer] | None = None,
        hidden_geoms: NDArray[np.integer] | None = None,
        own_context: bool = False,
        randomization: Randomization | None = None,
    ) -> None:
        if height <= 0 or width <= 0 or height * 4 != width * 3:
            raise InvalidValueError(
                f"image size {height}x{width} must be positive with the D435 aspect 3:4 "
                "(e.g. 480x640, 240x320, 120x160)"
            )
        off_w, off_h = model.vis.global_.offwidth, model.vis.global_.offheight
        if width > off_w or height > off_h:
            raise InvalidValueError(
                f"image size {height}x{width} exceeds the model's offscreen buffer {off_h}x{off_w}"
            )
        self.model = model
        self.height, self.width = height, width
        self.intrinsics = geo.D435.scaled(height, width)
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise InvalidValueError(f"camera {camera!r} does not exist; valid: {', '.join(names)}")
        self._view_cam_id = cam_id
        if model.cam_bodyid[cam_id] != 0:
            raise InvalidValueError(
                f"camera {camera!r} must be fixed in the world body to be posed"
            )

        if instance_of_geom is None:
            instance_of_geom = np.zeros(model.ngeom, dtype=np.int64)
        instance_of_geom = np.asarray(instance_of_geom, dtype=np.int64)
        if instance_of_geom.shape != (model.ngeom,):
            raise InvalidValueError(f"instance_of_geom must have shape ({model.ngeom},)")
        if instance_of_geom.max(initial=0) > 255:
            raise InvalidValueError("at most 255 instances per scene")
        self.instance_of_geom = instance_of_geom
        self.instance_ids: tuple[int, ...] = tuple(
            int(i) for i in np.unique(instance_of_geom) if i > 0
        )
        hidden = np.zeros(model.ngeom, dtype=bool)
        if hidden_geoms is not None:
            hidden[np.asarray(hidden_geoms, dtype=np.int64)] = True
        self._hidden = hidden

        self._owns_gl = own_context
        self._gl = _make_context(width, height) if own_context else shared_context()
        # no text is ever drawn: the smallest font costs a quarter of the default's setup
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self._option = mujoco.MjvOption()
        # Groups 0 (world), 1 and 2 (visual meshes); 3 (collision) and 5 (sites) hidden.
        self._option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._option.sitegroup[:] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._depth = np.empty((height, width), dtype=np.float32)
        self._background = _sky_colour(model)
        self.randomizer: Randomizer | None = None
        if randomization is not None and randomization.enabled:
            self.randomizer = Randomizer(model, randomization, instance_of_geom)
        extent = model.stat.extent
        self._znear = np.float32(model.vis.map.znear * extent)
        self._zfar = np.float32(model.vis.map.zfar * extent)

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Free the GL resources (also done at garbage collection)."""
        if getattr(self, "_con", None) is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if getattr(self, "_gl", None) is not None:
            if self._owns_gl:
                self._gl.free()
            self._gl = None

    def __enter__(self: _R) -> _R:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ randomisation

    def randomize_scene(self, rng: np.random.Generator) -> None:
        """Draw the scene's appearance (object colours, table and turntable textures)."""
        if self.randomizer is None:
            raise InvalidValueError("this renderer was built without randomization")
        self._upload_textures(self.randomizer.randomize_scene(rng))

    def restore_appearance(self) -> None:
        """Undo :meth:`randomize_scene` and the view lighting (the model's own look)."""
        if self.randomizer is not None:
            self._upload_textures(self.randomizer.restore())

    def _upload_textures(self, texture_ids: list[int]) -> None:
        if texture_ids:
            self._gl.make_current()
            for tid in texture_ids:
                mujoco.mjr_uploadTexture(self.model, self._con, tid)

    # ------------------------------------------------------------------ camera

    def set_view_pose(self, data: mujoco.MjData, world_T_cam: NDArray[np.float64]) -> None:
        """Move the view camera to ``world_T_cam`` (optical frame)."""
        world_T_cam = geo.check_transform(world_T_cam, "world_T_cam")
        cid = self._view_cam_id
        self.model.cam_pos[cid] = world_T_cam[:3, 3]
        self.model.cam_quat[cid] = geo.mujoco_camera_quat(world_T_cam[:3, :3])
        mujoco.mj_camlight(self.model, data)

    def camera_pose(self, data: mujoco.MjData, camera: str | None = None) -> NDArray[np.float64]:
        """``world_T_cam`` (optical frame) of a model camera in the current state."""
        cid = self._view_cam_id if camera is None else self.model.camera(camera).id
        rot = geo.optical_from_mujoco(data.cam_xmat[cid].reshape(3, 3))
        return geo.make_transform(rot, data.cam_xpos[cid])

    # ------------------------------------------------------------------ passes

    def _update(
        self, data: mujoco.MjData, camera: str | None, keep: NDArray[np.bool_] | None
    ) -> None:
        cid = self._view_cam_id if camera is None else self.model.camera(camera).id
        self._camera.fixedcamid = cid
        mujoco.mjv_updateScene(
            self.model,
            data,
            self._option,
            None,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        hide = self._hidden if keep is None else (self._hidden | ~keep)
        if hide.any():
            geom_type = mujoco.mjtObj.mjOBJ_GEOM
            for g in self._scene.geoms[: self._scene.ngeom]:
                if g.objtype == geom_type and hide[g.objid]:
                    g.pos[:] = _FAR_AWAY

    def _activate(self) -> None:
        """Make the GL context current and bind this renderer's offscreen framebuffer
        (another renderer on the shared context may have bound its own)."""
        self._gl.make_current()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)

    def _render(self, segment: bool, depth: bool, rgb: bool) -> None:
        self._activate()
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = int(segment)
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = int(segment)
        # The skybox would write depth; it is drawn as its flat colour where nothing is hit.
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(
            self._rgb if (rgb or (segment and not depth)) else None,
            self._depth if (depth or rgb) else None,
            self._rect,
            self._con,
        )
        if rgb and not segment:
            self._rgb[self._depth <= 0.0] = self._background

    def _linear_depth(self, buffer: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """Convert a reversed-Z depth buffer (bottom-up rows; default: the last pass) to
        metric z-depth, top-down; 0 where empty.

        With reversed Z the buffer holds ``(d / z - c)`` for z-depth z; float32 keeps
        about 7 significant digits of z (sub-micrometre at 0.5 m).
        """
        raw = (self._depth if buffer is None else buffer)[::-1]
        zn, zf = self._znear, self._zfar
        c = np.float32(-0.5) * (-(zf + zn) / (zf - zn)) - np.float32(0.5)
        d = np.float32(-0.5) * (-(np.float32(2) * zf * zn) / (zf - zn))
        with np.errstate(divide="ignore"):
            z = d / (raw + c)
        z[raw <= 0.0] = 0.0  # cleared to the far plane: no return
        return z

    def _segment_lut(self) -> NDArray[np.uint8]:
        """segid + 1 -> instance id, for the geoms of the current scene."""
        lut = np.zeros(self._scene.ngeom + 1, dtype=np.uint8)
        geom_type = mujoco.mjtObj.mjOBJ_GEOM
        for g in self._scene.geoms[: self._scene.ngeom]:
            if g.objtype == geom_type and g.segid >= 0:
                lut[g.segid + 1] = self.instance_of_geom[g.objid]
        return lut

    def _decode_segmentation(self, img: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """Instance ids of a segmentation image (bottom-up GL rows; default: the last pass)."""
        img = (self._rgb if img is None else img)[::-1]
        segid: NDArray[np.integer] = img[..., 0]
        if self._scene.ngeom >= 255:
            segid = (
                img[..., 0].astype(np.int64)
                | (img[..., 1].astype(np.int64) << 8)
                | (img[..., 2].astype(np.int64) << 16)
            )
        lut = self._segment_lut()
        return lut[np.minimum(segid, len(lut) - 1)]

    # ------------------------------------------------------------------ public

    def render_rgb_depth(
        self, data: mujoco.MjData, camera: str | None = None
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB and z-depth [m] from one render pass."""
        self._update(data, camera, None)
        self._render(segment=False, depth=True, rgb=True)
        return self._rgb[::-1].copy(), self._linear_depth()

    def render_rgb(self, data: mujoco.MjData, camera: str | None = None) -> NDArray[np.uint8]:
        self._update(data, camera, None)
        self._render(segment=False, depth=False, rgb=True)
        return self._rgb[::-1].copy()

    def render_depth(self, data: mujoco.MjData, camera: str | None = None) -> NDArray[np.float32]:
        """z-depth [m] alone, from an unlit (flat) pass."""
        self._update(data, camera, None)
        self._render(segment=True, depth=True, rgb=False)
        return self._linear_depth()

    def render_modal(self, data: mujoco.MjData, camera: str | None = None) -> NDArray[np.uint8]:
        """Instance id per pixel (0 = background)."""
        self._update(data, camera, None)
        self._render(segment=True, depth=False, rgb=False)
        return self._decode_segmentation()

    def render_amodal(self, data: mujoco.MjData, camera: str | None = None) -> NDArray[np.bool_]:
        """(N, H, W) mask of each instance rendered alone, in ``instance_ids`` order.

        Each object is drawn alone into a viewport cropped to its projected
        bounding box, with the projection frustum cut to the same pixels, so a pass
        costs what the object covers rather than the whole image; the pixels equal
        those of a full-frame pass (tests/test_render.py checks it).
        """
        return self._amodal_passes(data, camera, with_depth=False)[0]

    def render_amodal_with_depth(
        self, data: mujoco.MjData, camera: str | None = None
    ) -> tuple[NDArray[np.bool_], NDArray[np.float32]]:
        """Amodal masks and each object's own z-depth [m] (0 outside its mask), (N, H, W)."""
        masks, depths = self._amodal_passes(data, camera, with_depth=True)
        assert depths is not None
        return masks, depths

    def _amodal_passes(
        self, data: mujoco.MjData, camera: str | None, with_depth: bool
    ) -> tuple[NDArray[np.bool_], NDArray[np.float32] | None]:
        n = len(self.instance_ids)
        masks = np.zeros((n, self.height, self.width), dtype=bool)
        depths = np.zeros((n, self.height, self.width), dtype=np.float32) if with_depth else None
        cam_T_world = geo.invert_transform(self.camera_pose(data, camera))
        for row, inst in enumerate(self.instance_ids):
            keep = self.instance_of_geom == inst
            box = self._projected_box(data, np.flatnonzero(keep), cam_T_world)
            if box is None:
                continue  # entirely outside the image
            self._update(data, camera, keep)
            ids, depth = self._render_crop(box, with_depth)
            u0, v0, u1, v1 = box
            mask = ids == inst
            masks[row, v0:v1, u0:u1] = mask
            if depths is not None and depth is not None:
                depths[row, v0:v1, u0:u1] = np.where(mask, depth, 0.0)
        return masks, depths

    def render_amodal_full_frame(
        self, data: mujoco.MjData, camera: str | None = None
    ) -> NDArray[np.bool_]:
        """Reference implementation of :meth:`render_amodal`: one full-frame pass per object."""
        out = np.zeros((len(self.instance_ids), self.height, self.width), dtype=bool)
        for row, inst in enumerate(self.instance_ids):
            self._update(data, camera, self.instance_of_geom == inst)
            self._render(segment=True, depth=False, rgb=False)
            out[row] = self._decode_segmentation() == inst
        return out

    def _projected_box(
        self, data: mujoco.MjData, geoms: NDArray[np.intp], cam_T_world: NDArray[np.float64]
    ) -> tuple[int, int, int, int] | None:
        """Pixel box (u0, v0, u1, v1) covering the geoms' bounding boxes, or None if off-image."""
        aabb = self.model.geom_aabb[geoms]  # local centre (3) and half sizes (3)
        signs = np.array(
            [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64
        )
        local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]
        xmat = data.geom_xmat[geoms].reshape(-1, 3, 3)
        world = np.einsum("gij,gkj->gki", xmat, local) + data.geom_xpos[geoms][:, None, :]
        pts = geo.transform_points(cam_T_world, world.reshape(-1, 3))
        if np.any(pts[:, 2] <= self._znear):
            return 0, 0, self.width, self.height  # straddles the camera plane: draw it all
        uv = self.intrinsics.project(pts)
        u0 = max(int(np.floor(uv[:, 0].min())) - 1, 0)
        v0 = max(int(np.floor(uv[:, 1].min())) - 1, 0)
        u1 = min(int(np.ceil(uv[:, 0].max())) + 2, self.width)
        v1 = min(int(np.ceil(uv[:, 1].max())) + 2, self.height)
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, v0, u1, v1

    def _render_crop(
        self, box: tuple[int, int, int, int], with_depth: bool
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32] | None]:
        """Instance ids (and z-depth) of the pixel box only, as (rows, cols) crops."""
        u0, v0, u1, v1 = box
        cw, ch = u1 - u0, v1 - v0
        for cam in self._scene.camera:  # cut the frustum to the box (both eyes; no stereo)
            left = cam.frustum_center - cam.frustum_width
            sx = 2.0 * cam.frustum_width / self.width
            top, sy = cam.frustum_top, (cam.frustum_top - cam.frustum_bottom) / self.height
            new_left, new_right = left + u0 * sx, left + u1 * sx
            cam.frustum_center = 0.5 * (new_left + new_right)
            cam.frustum_width = 0.5 * (new_right - new_left)
            cam.frustum_top, cam.frustum_bottom = top - v0 * sy, top - v1 * sy
        self._activate()
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        rect = mujoco.MjrRect(0, 0, cw, ch)
        crop = np.empty((ch, cw, 3), dtype=np.uint8)
        raw = np.empty((ch, cw), dtype=np.float32) if with_depth else None
        mujoco.mjr_render(rect, self._scene, self._con)
        mujoco.mjr_readPixels(crop, raw, rect, self._con)
        return self._decode_segmentation(crop), (None if raw is None else self._linear_depth(raw))

    def render_view(
        self,
        data: mujoco.MjData,
        world_T_cam: NDArray[np.float64] | None = None,
        *,
        camera: str | None = None,
        rgb: bool = True,
        depth: bool = True,
        modal: bool = True,
        amodal: bool = True,
        occlusion: bool = False,
        rng: np.random.Generator | None = None,
    ) -> View:
        """Render a full view from ``world_T_cam`` (moves the view camera) or a named camera.

        ``occlusion`` also renders each object's own depth with its amodal mask and
        derives the occlusion order from it (needs ``amodal``). ``rng``: the view's
        randomisation draws (lighting, camera and depth noise); needed, and only
        allowed, when the renderer randomises.
        """
        if occlusion and not amodal:
            raise InvalidValueError("occlusion needs the amodal masks (amodal=True)")
        if (rng is None) != (self.randomizer is None):
            raise InvalidValueError(
                "a randomizing renderer needs the view's generator (rng=...); "
                "a plain one takes none"
            )
        if self.randomizer is not None and rng is not None:
            self.randomizer.randomize_lights(rng)
            if world_T_cam is None:  # set_view_pose places the lights itself
                mujoco.mj_camlight(self.model, data)
        if world_T_cam is not None:
            if camera is not None:
                raise InvalidValueError("give either world_T_cam or camera, not both")
            self.set_view_pose(data, world_T_cam)
        pose = self.camera_pose(data, camera)
        rgb_img = depth_img = None
        if rgb and depth:
            rgb_img, depth_img = self.render_rgb_depth(data, camera)
        elif rgb:
            rgb_img = self.render_rgb(data, camera)
        elif depth:
            depth_img = self.render_depth(data, camera)
        if self.randomizer is not None and rng is not None:
            cfg = self.randomizer.config
            if depth_img is not None:
                depth_img = d435_depth(depth_img, cfg, rng, fx_px=self.intrinsics.fx, rgb=rgb_img)
            if rgb_img is not None:
                rgb_img = camera_image(rgb_img, cfg, rng)
        modal_img = self.render_modal(data, camera) if modal else None
        amodal_masks = occ = None
        amodal_depth = None
        if occlusion:
            amodal_masks, amodal_depth = self.render_amodal_with_depth(data, camera)
        elif amodal:
            amodal_masks = self.render_amodal(data, camera)
        fixups = 0
        if amodal_masks is not None and modal_img is not None:
            # A cropped pass may round a pixel whose centre lies exactly on a triangle
            # edge differently from the full-frame pass (about 1 pixel in 100 views);
            # a visible pixel of an object belongs to its amodal mask by definition.
            for row, iid in enumerate(self.instance_ids):
                missing = (modal_img == iid) & ~amodal_masks[row]
                if missing.any():
                    fixups += int(missing.sum())
                    amodal_masks[row] |= missing
                    if amodal_depth is not None and depth_img is not None:
                        amodal_depth[row][missing] = depth_img[missing]
        if amodal_depth is not None and amodal_masks is not None:
            occ = occlusion_from_depth(amodal_masks, amodal_depth, self.instance_ids)
        return View(
            world_T_cam=pose,
            intrinsics=self.intrinsics,
            rgb=rgb_img,
            depth_m=depth_img,
            modal=modal_img,
            amodal=amodal_masks,
            instance_ids=self.instance_ids,
            occlusion=occ,
            amodal_fixup_pixels=fixups,
        )


def viewpoint_pose(
    world_T_turntable: NDArray[np.float64],
    viewpoint: geo.Viewpoint,
    radius_m: float = geo.VIEW_RADIUS_M,
) -> NDArray[np.float64]:
    """``world_T_cam`` of a hemisphere viewpoint around the turntable top.

    Azimuth is measured in the turntable's frame, so a viewpoint sees the same
    side of the clutter whatever the turntable angle.
    """
    return geo.hemisphere_pose(viewpoint, radius_m, world_T_turntable)


class SceneRenderer(Renderer):
    """A :class:`Renderer` for a composed scene: instance ids from the scene, robot hidden."""

    def __init__(
        self,
        scene_model: SceneModel,
        height: int = 480,
        width: int = 640,
        *,
        hide_robot: bool = True,
        own_context: bool = False,
        randomization: Randomization | None = None,
    ) -> None:
        super().__init__(
            scene_model.model,
            height,
            width,
            instance_of_geom=scene_model.instance_of_geom,
            hidden_geoms=scene_model.robot_geoms if hide_robot else None,
            own_context=own_context,
            randomization=randomization,
        )
        self.scene_model = scene_model

    def render_viewpoint(
        self,
        data: mujoco.MjData,
        viewpoint: geo.Viewpoint,
        *,
        radius_m: float = geo.VIEW_RADIUS_M,
        rgb: bool = True,
        depth: bool = True,
        modal: bool = True,
        amodal: bool = True,
        occlusion: bool = False,
        rng: np.random.Generator | None = None,
    ) -> View:
        """Render the hemisphere viewpoint (elevation, azimuth) [deg] of the scene."""
        pose = viewpoint_pose(self.scene_model.turntable_pose(data), viewpoint, radius_m)
        return self.render_view(
            data,
            pose,
            rgb=rgb,
            depth=depth,
            modal=modal,
            amodal=amodal,
            occlusion=occlusion,
            rng=rng,
        )
