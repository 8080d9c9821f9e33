"""Export a dataset to the original RED layout, so RED's own tools (and our reader
of that layout) can read it: ``redsim dataset export DIR --layout red-original --out OUT``."""

from __future__ import annotations

import io as _io
from pathlib import Path

import cv2
import numpy as np

from redsim import geometry as geo
from redsim import io
from redsim.dataset import format as fmt
from redsim.dataset.readers import RedsimReader, open_dataset, red_view_paths
from redsim.errors import DatasetError, UnknownNameError

LAYOUTS = ("red-original",)


SCENES_PER_GROUP = 8
"""Scenes per ``Group_{k}_a`` folder, as in the release (group 12 holds 0090..0097)."""


def export(
    root: str | Path, out: str | Path, *, layout: str = "red-original", progress: bool = True
) -> list[Path]:
    """Write every complete scene of ``root`` under ``out`` in the release's nesting:
    ``Group_{k}_a/<scene>/`` with ``<scene>`` a four-digit running number and
    :data:`SCENES_PER_GROUP` scenes per group (scene 0091 in ``Group_12_a``).

    The RGB JPEG bytes are copied as they are; depth becomes ``.npy`` uint16 mm,
    the modal mask a class-id PNG and the visibility a name -> psi JSON. A
    ``redsim_export.json`` records which scene became which folder. Returns the
    scene folders written.
    """
    if layout not in LAYOUTS:
        raise UnknownNameError("export layout", layout, LAYOUTS)
    reader = open_dataset(root)
    if not isinstance(reader, RedsimReader):
        raise DatasetError(f"{root} is already in the {reader.layout} layout")
    out = Path(out)
    scenes = [sid for sid in reader.scene_ids if reader.is_complete(sid)]
    if not scenes:
        raise DatasetError(f"{root} has no complete scene to export")
    iterator = scenes
    if progress:
        from tqdm import tqdm

        iterator = tqdm(scenes, unit="scene", desc="export")
    written = []
    mapping = {}
    for i, sid in enumerate(iterator):
        info = reader.scene_info(sid)
        class_of = np.zeros(256, dtype=np.uint8)
        class_of[list(info.instance_ids)] = info.class_ids
        group = out / f"Group_{i // SCENES_PER_GROUP + 1}_a" / f"{i:04d}"
        mapping[f"{group.parent.name}/{group.name}"] = sid
        for v in range(geo.NUM_VIEWPOINTS):
            rec = reader.record(sid, v)
            view = reader.view(sid, v, depth=True, modal=True)
            assert view.depth_m is not None and view.modal is not None
            paths = red_view_paths(group, v)
            src = fmt.scene_dir(reader.root, sid) / "views" / rec["files"]["rgb"]["name"]
            io.atomic_write_bytes(paths["rgb"], src.read_bytes())
            buf = _io.BytesIO()
            np.save(buf, fmt.depth_to_mm(view.depth_m), allow_pickle=False)
            io.atomic_write_bytes(paths["depth"], buf.getvalue())
            ok, png = cv2.imencode(".png", class_of[view.modal])
            if not ok:
                raise DatasetError(f"cannot encode the class mask of {sid} view {v}")
            io.atomic_write_bytes(paths["modal"], png.tobytes())
            vis = {
                name: float(p) for name, p in zip(info.names, view.need("visibility"), strict=True)
            }
            io.atomic_write_json(paths["visibility"], vis)
        written.append(group)
    io.atomic_write_json(
        out / "redsim_export.json", {"source": str(Path(root).resolve()), "groups": mapping}
    )
    return written
