"""Shared fixtures. Rendering is real (EGL/llvmpipe), at reduced resolution."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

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
