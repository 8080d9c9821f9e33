"""The shared cache of live-trial scenes: settled layouts, visibility tables, feasibility.

Sampling and settling a clutter scene, rendering its 180-view visibility table and
asking the privileged oracle whether its target can be grasped cost most of a cold
trial's CPU (several seconds), and their answers depend only on the scene's seed and
object list and on the code and assets that compute them. They are computed once per
machine and kept here, shared by every ``redsim bench`` run, output folder, task and
worker process:

* the root is ``$REDSIM_CACHE`` or the user cache folder (``platformdirs``; on Linux
  ``~/.cache/redsim``); ``REDSIM_CACHE=off`` turns the cache off;
* entries live under ``scenes/<version>/``, where the version hashes the cache format,
  the MuJoCo version, every file under ``assets/`` and the source of every redsim
  module the entries are computed with (found by following the imports of
  :data:`ROOT_MODULES`). Any change to those makes a new version; older versions are
  never read again, and ``redsim cache clear`` removes them;
* a scene entry is named by the hash of its seed and object list, so two tasks that
  ask for the same scene share it;
* every write is atomic (a temp file and a rename in the same folder), so concurrent
  workers computing the same entry leave one whole file; a damaged entry is rebuilt.

``redsim cache info`` prints the versions, entry counts and sizes; ``redsim cache clear``
empties the cache.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import os
import shutil
from pathlib import Path
from typing import Any

from redsim import paths
from redsim.errors import RedsimError

CACHE_FORMAT = 1
"""Bumped when the layout or the content of an entry changes."""
ROOT_MODULES = (
    "redsim.episode.scenes",  # sampling, settling, the visibility pass
    "redsim.episode.grasp",  # the oracle's feasibility check and its IK / path tests
    "redsim.grasping.oracle",
    "redsim.render",
)
"""The modules whose code (with everything they import from redsim) computes the entries."""
OFF = ("off", "none", "0", "false")


def cache_root() -> Path | None:
    """The cache folder (not created here), or None when ``REDSIM_CACHE=off``."""
    override = os.environ.get("REDSIM_CACHE")
    if override is not None and override.strip().lower() in OFF:
        return None
    if override:
        return Path(override).expanduser().resolve()
    import platformdirs

    return Path(platformdirs.user_cache_dir("redsim", appauthor=False))


def scene_cache_dir(root: Path | None = None) -> Path | None:
    """``<root>/scenes/<version>`` for this code and these assets (None: cache off)."""
    root = cache_root() if root is None else root
    return None if root is None else root / "scenes" / version()


def version() -> str:
    """16 hex digits naming the code and assets the entries depend on (computed once per
    process and assets folder)."""
    return _version(str(paths.assets_dir()))


@functools.lru_cache(maxsize=4)
def _version(assets_dir: str) -> str:
    import mujoco

    h = hashlib.sha256()
    h.update(f"format {CACHE_FORMAT}\nmujoco {mujoco.__version__}\n".encode())
    for path in sorted(source_files()):
        h.update(f"code {path.relative_to(paths.PACKAGE_DIR).as_posix()}\n".encode())
        h.update(path.read_bytes())
    assets = Path(assets_dir)
    for path in sorted(p for p in assets.rglob("*") if p.is_file()):
        h.update(f"asset {path.relative_to(assets).as_posix()}\n".encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def source_files(roots: tuple[str, ...] = ROOT_MODULES) -> set[Path]:
    """The source files of ``roots`` and of every redsim module they import, at any depth
    (imports inside functions included; read from the source, nothing is imported)."""
    seen: set[Path] = set()
    todo = list(roots)
    while todo:
        path = _module_file(todo.pop())
        if path is None or path in seen:
            continue
        seen.add(path)
        todo.extend(_imports(path))
    return seen


def _module_file(module: str) -> Path | None:
    parts = module.split(".")
    if parts[0] != "redsim":
        return None
    base = paths.PACKAGE_DIR.joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imports(path: Path) -> list[str]:
    """The redsim modules ``path`` imports (``from redsim.x import y`` gives ``redsim.x``
    and ``redsim.x.y``; the second exists only when ``y`` is a submodule). A package's
    parents are imported with it, so they count too."""
    package = ".".join(path.relative_to(paths.PACKAGE_DIR.parent).with_suffix("").parts)
    if path.name == "__init__.py":
        package = package.rsplit(".", 1)[0]
    out: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            out.append(name)
            out.extend(f"{name}.{a.name}" for a in node.names)
    parents: list[str] = []
    for name in out:
        pieces = name.split(".")
        parents.extend(".".join(pieces[:k]) for k in range(2, len(pieces)))
    return [m for m in (*out, *parents) if m.startswith("redsim")]


def info(root: Path | None = None) -> dict[str, Any]:
    """Versions in the cache: entries and bytes each, and which one this code uses."""
    root = cache_root() if root is None else root
    if root is None:
        return {"root": None, "enabled": False, "versions": []}
    current = version()
    versions = []
    scenes = root / "scenes"
    if scenes.is_dir():
        for folder in sorted(p for p in scenes.iterdir() if p.is_dir()):
            files = [p for p in folder.iterdir() if p.is_file() and p.suffix == ".json"]
            versions.append(
                {
                    "version": folder.name,
                    "current": folder.name == current,
                    "scenes": sum(1 for p in files if "_grasp_" not in p.name),
                    "feasibility": sum(1 for p in files if "_grasp_" in p.name),
                    "bytes": sum(p.stat().st_size for p in files),
                }
            )
    return {"root": str(root), "enabled": True, "current": current, "versions": versions}


def clear(root: Path | None = None, *, stale_only: bool = False) -> int:
    """Remove the cached scenes (``stale_only``: the versions this code no longer reads);
    returns the number of files removed."""
    root = cache_root() if root is None else root
    if root is None:
        raise RedsimError("the cache is off (REDSIM_CACHE=off): nothing to clear")
    scenes = root / "scenes"
    if not scenes.is_dir():
        return 0
    removed = 0
    current = version()
    for folder in [p for p in scenes.iterdir() if p.is_dir()]:
        if stale_only and folder.name == current:
            continue
        removed += sum(1 for p in folder.rglob("*") if p.is_file())
        shutil.rmtree(folder, ignore_errors=True)
    return removed
