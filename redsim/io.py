"""Atomic file writes and small encoding helpers shared by long jobs.

Every file a long job writes goes through a temp file in the same folder and an
``os.replace``: a reader sees either the old file, the whole new file, or none,
never half of one, even after ``kill -9``. Temp files start with ``.`` and end
with ``.tmp``; :func:`remove_stale_temps` clears those an interrupted run left.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from redsim.errors import RedsimError

TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    """The process umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, payload: bytes) -> Path:
    """Write ``payload`` to ``path`` through a temp file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMP_SUFFIX)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a plain open would not
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def dumps_json(data: Any) -> str:
    """Canonical JSON: sorted keys, 2-space indent, trailing newline (byte-stable)."""
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"


def atomic_write_json(path: Path, data: Any) -> Path:
    return atomic_write_text(path, dumps_json(data))


def sha256(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def remove_stale_temps(folder: Path) -> int:
    """Delete temp files left by an interrupted writer under ``folder``; return how many."""
    count = 0
    for tmp in Path(folder).rglob(f".*{TEMP_SUFFIX}"):
        tmp.unlink(missing_ok=True)
        count += 1
    return count


def load_torch_payload(
    path: str | os.PathLike[str],
    expected_format: object,
    error: type[RedsimError],
    what: str,
    missing: str | None = None,
) -> dict[str, Any]:
    """A torch file's dict whose ``format`` is ``expected_format``, or one ``error``.

    Read with ``weights_only=True``: tensors and plain containers only, no pickled code.
    ``missing`` replaces the message for a file that does not exist (say, how to make it).
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise error(missing or f"{what} {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise error(f"{what} {path} is not a readable torch file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != expected_format:
        raise error(f"{path} is not a redsim {what} (format {expected_format!r})")
    return payload
