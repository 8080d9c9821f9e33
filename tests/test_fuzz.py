"""Fuzzed loaders: corrupt input is a RedsimError naming the file, or a verify failure.

Every loader (task TOML, scene JSON, policy checkpoints, a view of our dataset layout,
a view of the original RED layout) gets random truncations, byte flips, and values of
the wrong type, shape or range (NaN, inf, negative, out of range). Allowed outcomes: the
load succeeds on input that is still valid (and then verify, where there is one, finds
any change of a checked file), or one RedsimError; never a raw traceback, a hang, or
silently served garbage. The fast profile (a few dozen cases per loader) runs in
``make test``; ``make test-slow`` runs the long one (REDSIM_FUZZ_EXAMPLES cases each,
500 by default).
"""

from __future__ import annotations

import functools
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from redsim import paths
from redsim.errors import RedsimError

FAST = 20
LONG = int(os.environ.get("REDSIM_FUZZ_EXAMPLES", "500"))
SETTINGS = {"deadline": None, "suppress_health_check": list(HealthCheck), "database": None}
FAST_SETTINGS = {**SETTINGS, "derandomize": True}  # make test sees the same cases every run

# values of the wrong kind, for structured mutations
WEIRD = st.one_of(
    st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.just(-1), st.just(1e300),
    st.just(""), st.just("x"), st.just(None), st.just(True), st.just([]), st.just({}),
    st.just([1, 2]), st.integers(-(2**40), 2**40), st.text(max_size=5),
)  # fmt: skip


@st.composite
def corruption(draw: Any, size: int) -> tuple[str, int, bytes]:
    """A byte-level corruption: truncate at a point, flip bytes, or insert junk."""
    kind = draw(st.sampled_from(["truncate", "flip", "insert"]))
    at = draw(st.integers(0, max(size - 1, 0)))
    junk = draw(st.binary(min_size=1, max_size=8))
    return kind, at, junk


def _apply(data: bytes, c: tuple[str, int, bytes]) -> bytes:
    kind, at, junk = c
    if kind == "truncate":
        return data[:at]
    if kind == "flip":
        out = bytearray(data)
        for k, b in enumerate(junk):
            if at + k < len(out):
                out[at + k] ^= b or 0xFF
        return bytes(out)
    return data[:at] + junk + data[at:]


def _mutate_json(doc: Any, path: list[Any], value: Any) -> Any:
    """``doc`` with the element at ``path`` (indices chosen modulo the sizes) replaced."""
    if not path or not isinstance(doc, dict | list) or not doc:
        return value
    if isinstance(doc, dict):
        keys = sorted(doc)
        key = keys[path[0] % len(keys)]
        return {**doc, key: _mutate_json(doc[key], path[1:], value)}
    k = path[0] % len(doc)
    return [*doc[:k], _mutate_json(doc[k], path[1:], value), *doc[k + 1 :]]


def _allowed(fn: Any) -> Any:
    """Run a load; a RedsimError is an allowed outcome (None), anything else raises."""
    try:
        return fn()
    except RedsimError as exc:
        assert str(exc), "a RedsimError must say what was wrong"
        return None


# --------------------------------------------------------------------------- task TOML

TASK_TEXT = (paths.tasks_dir() / "red_clutter.toml").read_bytes()


def _task_case(tmp: Path, c: tuple[str, int, bytes]) -> None:
    from redsim.episode.tasks import load_task

    path = tmp / "task.toml"
    path.write_bytes(_apply(TASK_TEXT, c))
    _allowed(lambda: load_task(path))


@settings(max_examples=FAST, **FAST_SETTINGS)
@given(c=corruption(len(TASK_TEXT)))
def test_fuzz_task_toml(tmp_path_factory: pytest.TempPathFactory, c: Any) -> None:
    """Corrupted task specs load or raise a RedsimError."""
    _task_case(tmp_path_factory.mktemp("t"), c)


# --------------------------------------------------------------------------- scene JSON

SCENE_DOC = {"format_version": 1, "seed": 3, "objects": [
    {"instance_id": 1, "name": "cube", "class_id": 1, "pos": [0.0, 0.0, 0.025], "quat": [1, 0, 0, 0]},
    {"instance_id": 2, "name": "cola", "class_id": 8, "pos": [0.08, 0.0, 0.06], "quat": [1, 0, 0, 0]},
]}  # fmt: skip


def _scene_case(tmp: Path, c: Any, where: list[int], value: Any) -> None:
    from redsim.scene import Scene, build_model

    text = json.dumps(_mutate_json(SCENE_DOC, where, value)).encode()
    path = tmp / "scene.json"
    path.write_bytes(_apply(text, c) if c is not None else text)
    scene = _allowed(lambda: Scene.load(path))
    if scene is not None:  # a scene that loads must also build, or refuse clearly
        _allowed(lambda: build_model(scene, with_robot=False))


@settings(max_examples=FAST, **FAST_SETTINGS)
@given(
    c=st.one_of(st.none(), corruption(200)),
    where=st.lists(st.integers(0, 20), max_size=4),
    value=WEIRD,
)
def test_fuzz_scene_json(
    tmp_path_factory: pytest.TempPathFactory, c: Any, where: list[int], value: Any
) -> None:
    """Scene files with wrong values or corrupt bytes load (and build) or raise a RedsimError."""
    _scene_case(tmp_path_factory.mktemp("s"), c, where, value)


# --------------------------------------------------------------------------- checkpoints

CKPT = Path(__file__).resolve().parents[1] / "redsim" / "policies" / "weights" / "pointnet_a2c.pt"


def _ckpt_case(tmp: Path, c: Any) -> None:
    from redsim.policies import checkpoint as ckpt

    path = tmp / "policy.pt"
    path.write_bytes(_apply(CKPT.read_bytes(), c))
    payload = _allowed(lambda: ckpt.load(path))
    if payload is not None:
        _allowed(lambda: ckpt.network_from_payload(payload, source=str(path)))


@settings(max_examples=FAST, **FAST_SETTINGS)
@given(c=corruption(CKPT.stat().st_size))
def test_fuzz_checkpoint(tmp_path_factory: pytest.TempPathFactory, c: Any) -> None:
    """A corrupted policy checkpoint loads or raises a CheckpointError (weights_only)."""
    _ckpt_case(tmp_path_factory.mktemp("c"), c)


# --------------------------------------------------------------------------- our layout


def _dataset_case(src: Path, tmp: Path, kind: str, view: int, c: Any) -> None:
    from redsim.dataset import format as fmt
    from redsim.dataset.inspect import _verify_view
    from redsim.dataset.readers import open_dataset

    root = tmp / "ds"
    sid = json.loads((src / "dataset.json").read_text())["scenes"][0]
    (root / "scenes").mkdir(parents=True)  # the manifest and the one scene the case reads
    shutil.copy2(src / "dataset.json", root / "dataset.json")
    shutil.copytree(src / "scenes" / sid, root / "scenes" / sid)
    path = fmt.view_file(root, sid, view, kind)
    before = path.read_bytes()
    after = _apply(before, c)
    path.write_bytes(after)
    reader = _allowed(lambda: open_dataset(root))
    if reader is None:
        return
    got = _allowed(lambda: reader.view(sid, view, rgb=True, amodal=True))
    if got is None or after == before:
        return
    complete = json.loads((fmt.scene_dir(root, sid) / "complete.json").read_text())
    problems = _allowed(
        lambda: _verify_view(
            reader, sid, view, len(reader.scene_info(sid).instance_ids), complete, True
        )
    )
    assert problems is None or problems, f"{path.name} was changed but verify found nothing"


@settings(max_examples=FAST, **FAST_SETTINGS)
@given(
    kind=st.sampled_from(["json", "rgb", "depth", "modal", "amodal"]),
    view=st.integers(0, 179),
    c=corruption(4000),
)
def test_fuzz_our_layout(
    dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory, kind: str, view: int, c: Any
) -> None:
    """A corrupted file of one view: reading raises a RedsimError, or verify names it."""
    _dataset_case(dataset_dir, tmp_path_factory.mktemp("d"), kind, view, c)


# --------------------------------------------------------------------------- RED layout


@pytest.fixture(scope="module")
def red_dir(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from redsim.dataset.export import export

    out = tmp_path_factory.mktemp("redf") / "red"
    export(dataset_dir, out, progress=False)
    return out


def _red_case(src: Path, tmp: Path, kind: str, view: int, mutation: Any) -> None:
    from redsim.dataset.inspect import _red_view_consistency
    from redsim.dataset.readers import open_dataset, red_view_paths

    root = tmp / "red"
    first = sorted(p for p in src.iterdir() if p.is_dir())[0]
    shutil.copytree(first, root / first.name)  # the one scene the case reads
    reader = open_dataset(root)
    group = reader.scene_ids[0]
    path = red_view_paths(reader.scene_dir(group), view)[kind]
    if kind == "visibility":
        doc = json.loads(path.read_text())
        path.write_text(json.dumps(_mutate_json(doc, [mutation[0]], mutation[1])))
    elif kind == "depth":
        mm = np.load(path)
        dtype, scale = mutation
        with np.errstate(invalid="ignore"):
            np.save(path, (mm.astype(np.float64) * scale).astype(dtype))
    else:
        path.write_bytes(_apply(path.read_bytes(), mutation))
    fresh = _allowed(lambda: open_dataset(root))
    if fresh is None:
        return
    view_ = _allowed(lambda: fresh.view(group, view, rgb=True))
    if view_ is not None:
        psi = view_.need("visibility")
        assert np.all(np.isfinite(psi)) and np.all((psi >= 0) & (psi <= 1))
        assert view_.need("depth_m").min() >= 0
        _red_view_consistency(group, view, view_)


@settings(max_examples=FAST, **FAST_SETTINGS)
@given(
    kind=st.sampled_from(["visibility", "depth", "modal", "rgb"]),
    view=st.integers(0, 179),
    data=st.data(),
)
def test_fuzz_red_layout(
    red_dir: Path, tmp_path_factory: pytest.TempPathFactory, kind: str, view: int, data: Any
) -> None:
    """Wrong visibilities, depth of the wrong dtype or sign, corrupt images: a RedsimError,
    or data that is in range (never NaN or negative depth, never a psi outside [0, 1])."""
    if kind == "visibility":
        mutation: Any = (data.draw(st.integers(0, 20)), data.draw(WEIRD))
    elif kind == "depth":
        mutation = (
            data.draw(st.sampled_from(["float32", "float64", "int16", "int32", "uint8", "uint16"])),
            data.draw(st.sampled_from([1.0, -1.0, 0.001, 1e6, math.nan])),
        )
    else:
        mutation = data.draw(corruption(2000))
    _red_case(red_dir, tmp_path_factory.mktemp("r"), kind, view, mutation)


# --------------------------------------------------------------------------- the long profile


@pytest.mark.slow
@pytest.mark.parametrize("loader", ["task", "scene", "checkpoint", "ours", "red"])
def test_fuzz_long(
    loader: str, dataset_dir: Path, red_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """The long profile: LONG cases per loader (LONG / 5 for the slower dataset views),
    ``make test-slow``; the number of cases run is printed (``pytest -s``)."""
    ran = [0]

    def counted(fn: Any) -> Any:
        @functools.wraps(fn)
        def run_case(*args: Any, **kwargs: Any) -> None:
            ran[0] += 1
            fn(*args, **kwargs)

        return run_case

    cases = {
        "task": (given(c=corruption(len(TASK_TEXT))), counted(lambda c: _task_case(tmp_path_factory.mktemp("t"), c))),
        "checkpoint": (given(c=corruption(CKPT.stat().st_size)), counted(lambda c: _ckpt_case(tmp_path_factory.mktemp("c"), c))),
    }  # fmt: skip
    if loader in cases:
        strategy, body = cases[loader]
        settings(max_examples=LONG, **SETTINGS)(strategy(body))()
    elif loader == "scene":
        run = given(
            c=st.one_of(st.none(), corruption(200)),
            where=st.lists(st.integers(0, 20), max_size=4),
            value=WEIRD,
        )(
            counted(
                lambda c, where, value: _scene_case(tmp_path_factory.mktemp("s"), c, where, value)
            )
        )
        settings(max_examples=LONG, **SETTINGS)(run)()
    elif loader == "ours":
        run = given(
            kind=st.sampled_from(["json", "rgb", "depth", "modal", "amodal"]),
            view=st.integers(0, 179),
            c=corruption(4000),
        )(
            counted(
                lambda kind, view, c: _dataset_case(
                    dataset_dir, tmp_path_factory.mktemp("d"), kind, view, c
                )
            )
        )
        settings(max_examples=LONG // 5, **SETTINGS)(run)()
    else:
        run = given(
            kind=st.sampled_from(["modal", "rgb"]), view=st.integers(0, 179), c=corruption(2000)
        )(
            counted(
                lambda kind, view, c: _red_case(
                    red_dir, tmp_path_factory.mktemp("r"), kind, view, c
                )
            )
        )
        settings(max_examples=LONG // 5, **SETTINGS)(run)()
    print(f"fuzz {loader}: {ran[0]} cases")
    assert ran[0] > 0
