"""redsim.memory: freed memory kept in the process, the same outputs, far fewer page faults."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from redsim import memory
from redsim.errors import InvalidValueError

# one process per setting: glibc's thresholds are process-wide and cannot be unset
PROBE = r"""
import json, resource, sys
import numpy as np, torch
torch.set_num_threads(1)
from redsim import memory
from redsim.detection import DetectionInput, make_detector
det = make_detector("learned")
rng = np.random.default_rng(0)
rgb = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
depth = rng.uniform(0.35, 0.8, (240, 320))
inp = DetectionInput(rgb, depth, "cola")
det.detect(inp)
faults = []
for _ in range(3):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    logits = det._outputs(rgb, depth)[0]
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"applied": memory.retain_freed_memory(), "faults": min(faults),
                  "logits": logits.flatten()[::97].tolist()}))
"""


def _probe(setting: str) -> dict:
    env = {**os.environ, "REDSIM_MALLOC": setting}
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc only")
def test_retained_memory_gives_the_same_logits_with_far_fewer_page_faults() -> None:
    system, retained = _probe("system"), _probe("retain")
    if not retained["applied"]:
        pytest.skip("not glibc: retain_freed_memory does nothing here")
    assert not system["applied"]
    assert retained["logits"] == system["logits"]  # to the bit
    # about 4,800 faults per forward pass with glibc's defaults, a few dozen retained
    assert retained["faults"] * 10 < system["faults"], (retained["faults"], system["faults"])


def test_a_wrong_setting_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(memory, "_applied", None)
    monkeypatch.setenv("REDSIM_MALLOC", "jemalloc")
    with pytest.raises(InvalidValueError, match=r"REDSIM_MALLOC='jemalloc'.*retain, system"):
        memory.retain_freed_memory()


def test_system_leaves_the_allocator_alone_and_the_answer_is_kept(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(memory, "_applied", None)
    monkeypatch.setenv("REDSIM_MALLOC", "system")
    assert memory.retain_freed_memory() is False
    monkeypatch.setenv("REDSIM_MALLOC", "retain")
    assert memory.retain_freed_memory() is False  # once per process: the first answer
