"""``redsim dataset verify`` and ``info``: what is there, what is missing or broken."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from redsim import geometry as geo
from redsim import io
from redsim.dataset import format as fmt
from redsim.dataset.readers import DatasetReader, RedsimReader, open_dataset
from redsim.errors import DatasetError, RedsimError
from redsim.view import View


@dataclasses.dataclass
class VerifyReport:
    root: Path
    scenes: int
    views_checked: int
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems


def verify(root: str | Path, *, decode: bool = True, progress: bool = False) -> VerifyReport:
    """Check completeness, checksums and mask consistency of a redsim-layout dataset.

    Every problem is one line naming the scene, the view and the file.
    """
    reader = open_dataset(root)
    if not isinstance(reader, RedsimReader):
        return _verify_red_original(reader)
    problems: list[str] = []
    checked = 0
    ids = reader.scene_ids
    listed = set(ids)
    on_disk = (
        {p.name for p in (reader.root / "scenes").iterdir()}
        if (reader.root / "scenes").is_dir()
        else set()
    )
    problems += [f"{sid}: folder is not listed in dataset.json" for sid in sorted(on_disk - listed)]
    for split, members in reader.splits().items():
        problems += [f"split {split}: unknown scene {m}" for m in members if m not in listed]
    iterator: Any = ids
    if progress:
        from tqdm import tqdm

        iterator = tqdm(ids, unit="scene", desc="verify")
    for sid in iterator:
        folder = fmt.scene_dir(reader.root, sid)
        if not folder.is_dir():
            problems.append(f"{sid}: scene folder is missing")
            continue
        try:
            info = reader.scene_info(sid)
        except RedsimError as exc:
            problems.append(f"{sid}: scene.json: {exc}")
            continue
        complete = folder / "complete.json"
        index = None
        if not complete.is_file():
            problems.append(
                f"{sid}: complete.json is missing (generation did not finish this scene)"
            )
        else:
            try:
                index = json.loads(complete.read_text())
            except ValueError as exc:
                problems.append(f"{sid}: complete.json is corrupt: {exc}")
        for v in range(geo.NUM_VIEWPOINTS):
            checked += 1
            problems += _verify_view(reader, sid, v, len(info.instance_ids), index, decode)
    return VerifyReport(reader.root, len(ids), checked, problems)


def _verify_view(
    reader: RedsimReader, sid: str, v: int, n: int, index: dict[str, Any] | None, decode: bool
) -> list[str]:
    where = f"{sid} view {v:03d}"
    record_path = fmt.view_file(reader.root, sid, v, "json")
    if not record_path.is_file():
        return [f"{where}: record {record_path.name} is missing"]
    try:
        rec = json.loads(record_path.read_text())
    except ValueError as exc:
        return [f"{where}: record {record_path.name} is corrupt: {exc}"]
    out = []
    if index is not None and index["view_record_sha256"][v] != io.sha256(record_path.read_bytes()):
        out.append(f"{where}: record {record_path.name} does not match complete.json's checksum")
    folder = record_path.parent
    for kind in fmt.VIEW_FILES:
        meta = rec.get("files", {}).get(kind)
        if meta is None:
            out.append(f"{where}: record lists no {kind} file")
            continue
        path = folder / meta["name"]
        if not path.is_file():
            out.append(f"{where}: {meta['name']} is missing")
        elif io.sha256_file(path) != meta["sha256"]:
            out.append(f"{where}: {meta['name']} fails its sha256 checksum")
    if out or not decode:
        return out
    try:
        view = reader.view(sid, v, rgb=True, depth=True, modal=True, amodal=True)
    except RedsimError as exc:
        return [f"{where}: {exc}"]
    assert view.modal is not None and view.amodal is not None
    if len(view.instance_ids) != n:
        out.append(f"{where}: {len(view.instance_ids)} instances, scene.json has {n}")
    for row, iid in enumerate(view.instance_ids):
        outside = int(((view.modal == iid) & ~view.amodal[row]).sum())
        if outside:
            out.append(
                f"{where}: instance {iid} has {outside} visible pixels outside its amodal mask"
            )
    unknown = set(np.unique(view.modal).tolist()) - {0, *view.instance_ids}
    if unknown:
        out.append(f"{where}: modal mask has unknown ids {sorted(unknown)}")
    from redsim.view import visibility

    psi = visibility(view.modal, view.amodal, view.instance_ids)
    stored = view.need("visibility")
    if not np.allclose(psi, stored, atol=1e-9):
        out.append(
            f"{where}: stored visibility {np.round(stored, 4).tolist()} != masks {np.round(psi, 4).tolist()}"
        )
    if index is not None and not np.allclose(index["visibility"][v], stored, atol=1e-12):
        out.append(f"{where}: complete.json visibility differs from the record")
    return out


def _red_view_consistency(sid: str, v: int, view: View) -> list[str]:
    """A RED view's visibility file against its class mask: an object said to be visible
    must have pixels in the mask, and every class in the mask must be listed."""
    out = []
    modal = view.need("modal")
    visible = set(np.unique(modal).tolist()) - {0}
    psi = view.need("visibility")
    for iid, p in zip(view.instance_ids, psi, strict=True):
        if p > 0 and iid not in visible:
            out.append(f"{sid} view {v:03d}: class {iid} has visibility {p:.3f} but no mask pixel")
    extra = sorted(visible - set(view.instance_ids))
    if extra:
        out.append(f"{sid} view {v:03d}: the mask has classes {extra} the scene does not list")
    return out


def _verify_red_original(reader: DatasetReader) -> VerifyReport:
    from redsim.dataset.readers import RedOriginalReader, red_view_paths

    assert isinstance(reader, RedOriginalReader)
    problems: list[str] = []
    checked = 0
    for sid in reader.scene_ids:
        for v in range(geo.NUM_VIEWPOINTS):
            checked += 1
            missing = [
                f"{sid} view {v:03d}: {kind} file {path.relative_to(reader.root)} is missing"
                for kind, path in red_view_paths(reader.scene_dir(sid), v).items()
                if not path.is_file()
            ]
            problems += missing
            if not missing:
                try:
                    view = reader.view(sid, v, rgb=True)
                except DatasetError as exc:
                    problems.append(f"{sid} view {v:03d}: {exc}")
                    continue
                problems += _red_view_consistency(sid, v, view)
    return VerifyReport(reader.root, len(reader.scene_ids), checked, problems)


def info(root: str | Path) -> dict[str, Any]:
    """Scenes, objects per scene, a visibility histogram and the size on disk."""
    reader = open_dataset(root)
    per_scene: Counter[int] = Counter()
    classes: Counter[str] = Counter()
    psi_all = []
    complete = 0
    for sid in reader.scene_ids:
        sinfo = reader.scene_info(sid)
        per_scene[len(sinfo.instance_ids)] += 1
        classes.update(sinfo.names)
        table = reader.visibility_table(sid)
        psi_all.append(table.ravel())
        if not isinstance(reader, RedsimReader) or reader.is_complete(sid):
            complete += 1
    psi = np.concatenate(psi_all) if psi_all else np.zeros(0)
    edges = np.linspace(0.0, 1.0, 11)
    hist, _ = np.histogram(psi, bins=edges)
    size = sum(p.stat().st_size for p in reader.root.rglob("*") if p.is_file())
    return {
        "root": str(reader.root),
        "layout": reader.layout,
        "scenes": len(reader.scene_ids),
        "complete_scenes": complete,
        "splits": {k: len(v) for k, v in reader.splits().items()},
        "resolution": [reader.intrinsics.height, reader.intrinsics.width],
        "objects_per_scene": dict(sorted(per_scene.items())),
        "object_counts": dict(sorted(classes.items())),
        "visibility_histogram": {
            "edges": edges.round(2).tolist(),
            "counts": hist.tolist(),
            "zero": int((psi == 0).sum()),
            "above_0.9": int((psi > 0.9).sum()),
        },
        "bytes_on_disk": size,
    }


def format_info(data: dict[str, Any]) -> str:
    """Human-readable text of :func:`info`."""
    lines = [
        f"{data['root']} ({data['layout']} layout)",
        f"scenes: {data['scenes']} ({data['complete_scenes']} complete), splits: "
        + ", ".join(f"{k} {v}" for k, v in data["splits"].items()),
        f"resolution: {data['resolution'][0]}x{data['resolution'][1]}",
        "objects per scene: "
        + ", ".join(f"{k}: {v}" for k, v in data["objects_per_scene"].items()),
        "object classes: " + ", ".join(f"{k} {v}" for k, v in data["object_counts"].items()),
        "visibility psi over all (view, object) pairs:",
    ]
    hist = data["visibility_histogram"]
    peak = max(hist["counts"], default=0) or 1
    for lo, hi, c in zip(hist["edges"][:-1], hist["edges"][1:], hist["counts"], strict=True):
        lines.append(
            f"  [{lo:.1f}, {hi:.1f}{']' if hi == 1.0 else ')'} {c:8d} " + "#" * round(40 * c / peak)
        )
    lines.append(f"  psi = 0: {hist['zero']}, psi > 0.9: {hist['above_0.9']}")
    lines.append(f"size on disk: {data['bytes_on_disk'] / 1e6:.1f} MB")
    return "\n".join(lines)
