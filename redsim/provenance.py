"""What produced a result: git commit and library versions, recorded beside results."""

from __future__ import annotations

import functools
import subprocess
from typing import Any

from redsim import paths


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """The source checkout's commit (``-dirty`` when it has changes), or ``unknown``."""
    root = paths.repo_root()
    if root is None or not (root / ".git").exists():
        return "unknown"
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + ("-dirty" if dirty else "")


def versions() -> dict[str, Any]:
    import mujoco
    import numpy

    import redsim

    return {"redsim": redsim.__version__, "mujoco": mujoco.__version__, "numpy": numpy.__version__}
