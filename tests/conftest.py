"""Shared fixtures. Rendering is real (EGL/llvmpipe), at reduced resolution."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
if "REDSIM_CACHE" not in os.environ:  # tests never write the user's cache (redsim.cache)
    import atexit
    import shutil
    import tempfile

    _CACHE = tempfile.mkdtemp(prefix="redsim-test-cache-")
    os.environ["REDSIM_CACHE"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import mujoco
import numpy as np
import pytest

import redsim  # noqa: F401  (selects the GL backend)

SMALL = (120, 160)  # rows x columns used by most rendering tests


def assert_no_warnings(data: mujoco.MjData) -> None:
    """Fail if MuJoCo raised any warning (instability, contact buffer, ...)."""
    raised = {
        mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number
    }
    assert not raised, f"MuJoCo warnings: {raised}"


@pytest.fixture(scope="session")
def rng_seed() -> int:
    return 1234


@pytest.fixture()
def rng(rng_seed: int) -> np.random.Generator:
    return np.random.default_rng(rng_seed)


# A 3-scene, 120 x 160 dataset shared by the dataset, simulator and environment tests.
from redsim.dataset import generate as _gen  # noqa: E402

DATASET_CONFIG = _gen.GenerateConfig(scenes=3, seed=5, height=120, width=160)


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """A generated 3-scene dataset (two workers); tests must not modify it."""
    root = tmp_path_factory.mktemp("ds") / "par"
    _gen.generate(root, DATASET_CONFIG, workers=2, progress=False)
    return root
