"""Keep freed memory in the process, so a network's forward pass does not page-fault.

glibc's ``malloc`` serves every block above a threshold (128 KiB, raised dynamically up
to 32 MiB) with its own ``mmap`` and hands it back to the kernel on ``free``, and it
trims the heap whenever more than 128 KiB lies free at its top. A CPU forward pass of
redsim's networks allocates and frees feature maps of 0.1-6 MB in every layer, so each
call maps fresh pages and takes a page fault for every 4 KiB of them: about 4,800
faults (19 MB zeroed by the kernel) per ``detect`` call of the shipped detector on a
240 x 320 view, a third of its time (``benchmarks/bench_detector.py``).

:func:`retain_freed_memory` raises both thresholds once per process
(``mallopt(M_MMAP_THRESHOLD, 64 MiB)``, ``mallopt(M_TRIM_THRESHOLD, 512 MiB)``): the
blocks are reused from the heap, and the process keeps up to 512 MiB of freed memory
instead of returning it. The arithmetic is untouched, so every output is the same to the
bit. It is called wherever redsim loads or trains a torch model. Elsewhere than glibc
(macOS, musl) it does nothing; ``REDSIM_MALLOC=system`` leaves the allocator as it is.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

MMAP_THRESHOLD_BYTES = 64 << 20
"""Blocks up to this size come from the heap (glibc's M_MMAP_THRESHOLD)."""
TRIM_THRESHOLD_BYTES = 512 << 20
"""Free memory at the heap's top kept before trimming (glibc's M_TRIM_THRESHOLD)."""
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_SETTINGS = ("retain", "system")

_applied: bool | None = None


def retain_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds, once per process; True where applied.

    Idempotent and cheap after the first call. ``REDSIM_MALLOC`` is ``retain`` (the
    default) or ``system`` (leave glibc's defaults)."""
    global _applied
    if _applied is not None:
        return _applied
    setting = os.environ.get("REDSIM_MALLOC", "retain").strip().lower() or "retain"
    if setting not in _SETTINGS:
        from redsim.errors import InvalidValueError

        raise InvalidValueError(
            f"REDSIM_MALLOC={setting!r} is not a setting; valid: {', '.join(_SETTINGS)}"
        )
    _applied = False
    if setting == "system" or not sys.platform.startswith("linux"):
        return False
    libc = _glibc()
    if libc is None:
        return False
    ok = libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    ok = libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok
    _applied = ok
    return ok


def _glibc() -> ctypes.CDLL | None:
    """The C library, where it is glibc (it has ``mallopt`` and ``gnu_get_libc_version``)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    if not hasattr(libc, "gnu_get_libc_version") or not hasattr(libc, "mallopt"):
        return None
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    libc.mallopt.restype = ctypes.c_int
    return libc
