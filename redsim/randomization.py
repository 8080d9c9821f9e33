"""Seeded domain randomisation of rendered views, and a D435-like depth model.

Flat colours, one fixed light and perfect depth make a detector's job trivial and its
scores meaningless. :class:`Randomization` describes what varies; a
:class:`~redsim.render.Renderer` applies it when it is given one:

* **per scene** (an object keeps its colour in all 180 views, as a real one does):
  object colour jitter in HSV within plausible ranges (a red can stays red), specular
  and shininess, and procedural table and turntable textures (wood grain, checker,
  speckle, flat) in random colours;
* **per view**: the key light's direction and intensity, the fill light, the
  headlight's ambient and diffuse terms; then, on the image, exposure (in stops),
  white-balance gains per channel and Gaussian sensor noise;
* **depth** (a D435-like model, per view): stereo noise on the disparity, growing with
  z squared (sigma_z = z^2 * subpixel / (f * baseline); 0.65 mm at 0.5 m with the
  defaults), disparity quantisation, dropouts at depth edges, on dark and on
  saturated (shiny) pixels, and random speckle dropouts. A dropped pixel reads 0, "no
  return", as in the dataset format.

Ground truth is untouched: modal and amodal masks, visibility psi and the occlusion
order come from the exact geometry. Only ``rgb`` and ``depth`` change.

Everything random comes from the generator passed in: the dataset draws scene ``i``'s
appearance from ``SeedSequence([seed, i, SCENE_SALT])`` and view ``v``'s from
``SeedSequence([seed, i, v, VIEW_SALT])``, so files stay byte-identical for any number
of workers.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim.errors import InvalidValueError

SCENE_SALT = 0xD5CE
VIEW_SALT = 0xD5E1
TEXTURE_SIZE = 128
"""Side [px] of the procedural table and turntable textures."""
RANDOMIZED_TEXTURES = {"table_mat": "dr_table_tex", "turntable_top_mat": "dr_turntable_tex"}
"""Material -> the texture slot :func:`redsim.scene.build_model` adds with ``textured=True``."""
D435_BASELINE_M = 0.050
"""Stereo baseline of the D435 [m]."""


def _pair(value: Any, name: str, low: float = 0.0, high: float = float("inf")) -> None:
    if len(value) != 2 or not (low <= value[0] <= value[1] <= high):
        raise InvalidValueError(f"{name} must be a range (lo, hi) with {low} <= lo <= hi <= {high}")


@dataclasses.dataclass(frozen=True)
class Randomization:
    """What varies between rendered views (``enabled=False``: nothing, the default)."""

    enabled: bool = False
    lights: bool = True
    """Key and fill light direction and intensity, headlight ambient and diffuse."""
    colours: bool = True
    """Object colour (HSV), specular and shininess jitter."""
    textures: bool = True
    """Procedural table and turntable textures (needs a model built with ``textured=True``)."""
    camera: bool = True
    """Exposure, white balance and sensor noise on the RGB image."""
    depth: bool = True
    """The D435-like depth model."""
    key_elevation_deg: tuple[float, float] = (30.0, 85.0)
    key_diffuse: tuple[float, float] = (0.15, 0.65)
    fill_diffuse: tuple[float, float] = (0.0, 0.3)
    ambient: tuple[float, float] = (0.12, 0.4)
    hue_shift: float = 0.03
    """Largest hue shift (fraction of the colour wheel)."""
    saturation: tuple[float, float] = (0.75, 1.25)
    value: tuple[float, float] = (0.7, 1.2)
    exposure_stops: float = 0.5
    """Largest exposure change, in stops (x 2^+-0.5 by default)."""
    white_balance: float = 0.08
    """Largest per-channel gain change (fraction)."""
    pixel_noise: float = 0.012
    """Sensor noise sigma, as a fraction of full scale."""
    depth_subpixel: float = 0.08
    """Stereo matching noise [px] on the disparity (D435 datasheet: 0.08)."""
    depth_edge_dropout: float = 0.5
    """Probability that a pixel at a depth edge (> 2 cm jump) reads 0."""
    depth_dark_dropout: float = 0.4
    """Probability that a pixel darker than 6 % luma reads 0."""
    depth_bright_dropout: float = 0.6
    """Probability that a saturated pixel (luma > 97 %) reads 0."""
    depth_speckle: float = 0.002
    """Probability that any pixel reads 0."""

    def __post_init__(self) -> None:
        for name in ("key_diffuse", "fill_diffuse", "ambient", "saturation", "value"):
            _pair(getattr(self, name), name)
        _pair(self.key_elevation_deg, "key_elevation_deg", 5.0, 90.0)
        for name in (
            "depth_edge_dropout",
            "depth_dark_dropout",
            "depth_bright_dropout",
            "depth_speckle",
        ):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InvalidValueError(f"{name} must be a probability in [0, 1], got {v}")
        for name in (
            "hue_shift",
            "exposure_stops",
            "white_balance",
            "pixel_noise",
            "depth_subpixel",
        ):
            if not getattr(self, name) >= 0.0:
                raise InvalidValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_value(cls, value: Any) -> Randomization:
        """From a bool (``True``: on with the defaults), a mapping of fields, or itself."""
        if isinstance(value, Randomization):
            return value
        if value is None or isinstance(value, bool):
            return cls(enabled=bool(value))
        if isinstance(value, dict):
            names = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise InvalidValueError(
                    f"unknown randomization field(s) {unknown}; valid: {', '.join(sorted(names))}"
                )
            kwargs: dict[str, Any] = {
                k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items()
            }
            kwargs.setdefault("enabled", True)
            return cls(**kwargs)
        raise InvalidValueError(
            f"randomization must be true/false or a table of fields, got {value!r}"
        )


OFF = Randomization()
ON = Randomization(enabled=True)


def scene_rng(seed: int, scene_index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, scene_index, SCENE_SALT]))


def view_rng(seed: int, scene_index: int, view_index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, scene_index, view_index, VIEW_SALT]))


# --------------------------------------------------------------------------- colour


def _rgb_to_hsv(rgb: NDArray[np.float64]) -> NDArray[np.float64]:
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    d = mx - mn
    h = np.zeros_like(mx)
    safe = np.where(d > 0, d, 1.0)
    h = np.where(mx == r, ((g - b) / safe) % 6.0, h)
    h = np.where(mx == g, (b - r) / safe + 2.0, h)
    h = np.where(mx == b, (r - g) / safe + 4.0, h)
    h = np.where(d > 0, h / 6.0, 0.0)
    s = np.where(mx > 0, d / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], axis=-1)


def _hsv_to_rgb(hsv: NDArray[np.float64]) -> NDArray[np.float64]:
    h, s, v = hsv[..., 0] % 1.0, hsv[..., 1], hsv[..., 2]
    i = np.floor(h * 6.0)
    f = h * 6.0 - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    i = i.astype(int) % 6
    choices = [
        np.stack(c, axis=-1)
        for c in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))
    ]
    out = np.zeros(hsv.shape)
    for k in range(6):
        out = np.where((i == k)[..., None], choices[k], out)
    return out


def jitter_colour(
    rgb: NDArray[np.floating], cfg: Randomization, rng: np.random.Generator
) -> NDArray[np.float64]:
    """One object's colour (3,) in [0, 1], jittered in HSV."""
    hsv = _rgb_to_hsv(np.asarray(rgb, dtype=np.float64))
    hsv[0] += rng.uniform(-cfg.hue_shift, cfg.hue_shift)
    hsv[1] = np.clip(hsv[1] * rng.uniform(*cfg.saturation), 0.0, 1.0)
    hsv[2] = np.clip(hsv[2] * rng.uniform(*cfg.value), 0.02, 1.0)
    return _hsv_to_rgb(hsv)


# --------------------------------------------------------------------------- textures


def procedural_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> NDArray[np.uint8]:
    """A (size, size, 3) surface texture: wood grain, checker, speckle or flat, random colours."""
    kind = int(rng.integers(4))
    base = rng.uniform(0.25, 0.9, size=3)
    other = np.clip(base * rng.uniform(0.55, 0.9) + rng.normal(0, 0.05, 3), 0, 1)
    yy, xx = np.mgrid[0:size, 0:size] / size
    if kind == 0:  # wood grain: stripes bent by low-frequency noise
        warp = sum(
            rng.uniform(0.02, 0.08) * np.sin(2 * np.pi * (rng.integers(1, 4) * yy + rng.uniform()))
            for _ in range(3)
        )
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (rng.integers(6, 18) * (xx + warp)))
        t = t**2
    elif kind == 1:  # checker
        n = int(rng.integers(2, 9))
        t = ((np.floor(xx * n) + np.floor(yy * n)) % 2).astype(np.float64)
    elif kind == 2:  # speckle (granite, terrazzo)
        t = (rng.random((size, size)) < rng.uniform(0.05, 0.3)).astype(np.float64)
    else:  # flat, with a little grain
        t = rng.normal(0.0, 0.15, (size, size)).clip(-1, 1) * 0.5 + 0.5
        other = base * 0.92
    img = base[None, None] * (1 - t[..., None]) + other[None, None] * t[..., None]
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- the model


class Randomizer:
    """Applies a :class:`Randomization` to one compiled model (appearance only).

    It remembers the model's original appearance and puts it back with :meth:`restore`;
    physics fields are never touched.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        config: Randomization,
        instance_of_geom: NDArray[np.integer],
    ) -> None:
        self.model, self.config = model, config
        inst = np.asarray(instance_of_geom)
        # one material (and so one colour) per object instance
        self._object_mats: list[NDArray[np.intp]] = []
        for iid in np.unique(inst[inst > 0]):
            mats = np.unique(model.geom_matid[(inst == iid) & (model.geom_matid >= 0)])
            self._object_mats.append(mats.astype(np.intp))
        self._lights = [
            i
            for i in range(model.nlight)
            if model.light_type[i] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        ]
        self._textures: list[int] = []
        for mat, tex in RANDOMIZED_TEXTURES.items():
            tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, tex)
            if tid >= 0 and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, mat) >= 0:
                self._textures.append(tid)
        self._saved = {
            "mat_rgba": model.mat_rgba.copy(),
            "mat_specular": model.mat_specular.copy(),
            "mat_shininess": model.mat_shininess.copy(),
            "light_dir": model.light_dir.copy(),
            "light_diffuse": model.light_diffuse.copy(),
            "tex_data": model.tex_data.copy(),
            "ambient": np.array(model.vis.headlight.ambient),
            "diffuse": np.array(model.vis.headlight.diffuse),
        }

    @property
    def has_textures(self) -> bool:
        return bool(self._textures)

    def restore(self) -> list[int]:
        """Put the original appearance back; the texture ids to upload again."""
        m, s = self.model, self._saved
        m.mat_rgba[:] = s["mat_rgba"]
        m.mat_specular[:] = s["mat_specular"]
        m.mat_shininess[:] = s["mat_shininess"]
        m.light_dir[:] = s["light_dir"]
        m.light_diffuse[:] = s["light_diffuse"]
        m.tex_data[:] = s["tex_data"]
        m.vis.headlight.ambient[:] = s["ambient"]
        m.vis.headlight.diffuse[:] = s["diffuse"]
        return list(self._textures)

    def randomize_scene(self, rng: np.random.Generator) -> list[int]:
        """Draw the scene's object colours and surface textures; the texture ids to upload."""
        cfg, m, s = self.config, self.model, self._saved
        if cfg.colours:
            for mats in self._object_mats:
                if len(mats) == 0:
                    continue
                # the object's main colour sets the shift, applied to all its materials
                new = jitter_colour(s["mat_rgba"][mats[0], :3], cfg, rng)
                ratio = new / np.maximum(s["mat_rgba"][mats[0], :3], 1e-3)
                spec, shine = rng.uniform(0.0, 0.5), rng.uniform(0.0, 0.8)
                for mat in mats:
                    m.mat_rgba[mat, :3] = np.clip(s["mat_rgba"][mat, :3] * ratio, 0, 1)
                    m.mat_specular[mat] = spec
                    m.mat_shininess[mat] = shine
        if not (cfg.textures and self._textures):
            return []
        for tid in self._textures:  # the square slots build_model(textured=True) adds
            adr, w, c = m.tex_adr[tid], int(m.tex_width[tid]), int(m.tex_nchannel[tid])
            block = m.tex_data[adr : adr + w * w * c].reshape(w, w, c)
            block[..., :3] = procedural_texture(rng, w)
        # the material colour multiplies the texture: white lets the texture show
        for mat_name in RANDOMIZED_TEXTURES:
            mid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, mat_name)
            m.mat_rgba[mid, :3] = 1.0
        return list(self._textures)

    def randomize_lights(self, rng: np.random.Generator) -> None:
        """Draw the view's lighting (call ``mj_camlight`` or ``mj_forward`` after)."""
        cfg, m = self.config, self.model
        if not cfg.lights:
            return
        for k, lid in enumerate(self._lights[:2]):
            elev = np.deg2rad(rng.uniform(*cfg.key_elevation_deg))
            azim = rng.uniform(0, 2 * np.pi)
            m.light_dir[lid] = [
                -np.cos(elev) * np.cos(azim),
                -np.cos(elev) * np.sin(azim),
                -np.sin(elev),
            ]
            level = rng.uniform(*(cfg.key_diffuse if k == 0 else cfg.fill_diffuse))
            tint = 1.0 + rng.uniform(-0.05, 0.05, 3)
            m.light_diffuse[lid] = np.clip(level * tint, 0, 1)
        m.vis.headlight.ambient[:] = rng.uniform(*cfg.ambient)
        m.vis.headlight.diffuse[:] = rng.uniform(0.1, 0.4)


# --------------------------------------------------------------------------- images


def camera_image(
    rgb: NDArray[np.uint8], cfg: Randomization, rng: np.random.Generator
) -> NDArray[np.uint8]:
    """Exposure, white balance and sensor noise on an 8-bit sRGB image."""
    if not cfg.camera:
        return rgb
    gain = 2.0 ** rng.uniform(-cfg.exposure_stops, cfg.exposure_stops)
    wb = 1.0 + rng.uniform(-cfg.white_balance, cfg.white_balance, 3)
    img = rgb.astype(np.float32) * np.float32(gain) * wb.astype(np.float32)
    if cfg.pixel_noise > 0:
        img += rng.normal(0.0, cfg.pixel_noise * 255.0, img.shape).astype(np.float32)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def d435_depth(
    depth_m: NDArray[np.float32],
    cfg: Randomization,
    rng: np.random.Generator,
    *,
    fx_px: float,
    rgb: NDArray[np.uint8] | None = None,
) -> NDArray[np.float32]:
    """The D435-like depth of a perfect z-depth image (0 = no return stays 0).

    ``fx_px``: the focal length at this image size; the disparity is f * b / z, its noise
    ``depth_subpixel`` px scaled to the image size (the D435's figure is for 640 columns
    at fx ~ 616 px, so a smaller image keeps the same metric noise). ``rgb`` (the image
    before camera noise) marks dark and saturated pixels.
    """
    if not cfg.depth:
        return depth_m
    z = np.asarray(depth_m, dtype=np.float32)
    valid = z > 0
    out = np.zeros_like(z)
    fb = np.float32(fx_px * D435_BASELINE_M)
    scale = np.float32(fx_px / 616.0)  # matcher noise and quantisation in 640-column pixels
    disp = np.where(valid, fb / np.where(valid, z, 1.0), 0.0).astype(np.float32)
    disp += rng.normal(0.0, cfg.depth_subpixel * scale, z.shape).astype(np.float32)
    step = np.float32(scale / 8.0)  # the D435 reports disparity in 1/8 px steps (at 640 columns)
    disp = np.round(disp / step) * step
    ok = valid & (disp > 0)
    out[ok] = fb / disp[ok]
    drop = np.zeros(z.shape, dtype=bool)
    if cfg.depth_edge_dropout > 0:
        zp = np.pad(np.where(valid, z, np.float32(10.0)), 1, mode="edge")
        jump = np.zeros(z.shape, dtype=np.float32)
        for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            nb = zp[1 + dy : 1 + dy + z.shape[0], 1 + dx : 1 + dx + z.shape[1]]
            jump = np.maximum(jump, np.abs(nb - np.where(valid, z, np.float32(10.0))))
        drop |= (jump > 0.02) & (rng.random(z.shape) < cfg.depth_edge_dropout)
    if rgb is not None and (cfg.depth_dark_dropout > 0 or cfg.depth_bright_dropout > 0):
        luma = (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0
        u = rng.random(z.shape)
        drop |= (luma < 0.06) & (u < cfg.depth_dark_dropout)
        drop |= (luma > 0.97) & (u < cfg.depth_bright_dropout)
    if cfg.depth_speckle > 0:
        drop |= rng.random(z.shape) < cfg.depth_speckle
    out[drop] = 0.0
    return out
