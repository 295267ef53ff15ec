"""The reflector model the front end fits, from the target as dataset.yaml describes it (TargetSpec).

Why a default body: an octahedral target declared without foam is fitted with the paper's two
foam blocks (radcal.reflector.DEFAULT_FOAM_BLOCKS), the model every dataset before `foam_boxes`
was fitted with; a trihedral declared without foam is its plates alone. Declared foam boxes and a
body mesh replace that default (they are the user's own build).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radcal.config import TargetSpec
from radcal.errors import DatasetError
from radcal.reflector import DEFAULT_FOAM_BLOCKS, Box, ReflectorModel

MESH_SUFFIXES = (".ply", ".obj", ".stl")


def reflector_model(spec: TargetSpec, dataset_root: str | Path | None = None) -> ReflectorModel:
    """The ReflectorModel of `spec`; a body mesh file is read relative to dataset_root."""
    a = float(spec.circumradius_m)
    if spec.foam_boxes is None and spec.body_mesh is None:
        foam: tuple[Box, ...] = DEFAULT_FOAM_BLOCKS if spec.kind == "octahedral" else ()
    else:
        foam = tuple(_box_in_circumradii(b.centre_m, b.size_m, a) for b in spec.foam_boxes or ())
    if spec.body_mesh is None:
        return ReflectorModel(spec.kind, a, foam)
    path = Path(dataset_root or ".") / spec.body_mesh.file
    v, t = read_body_mesh(path)
    v = v * spec.body_mesh.unit_scale - np.asarray(spec.body_mesh.radar_centre_m, float) * spec.body_mesh.unit_scale
    return ReflectorModel(spec.kind, a, foam, v, t)


def _box_in_circumradii(centre_m: tuple[float, float, float], size_m: tuple[float, float, float], a: float) -> Box:
    c, h = np.asarray(centre_m, float), 0.5 * np.asarray(size_m, float)
    lo, hi = (c - h) / a, (c + h) / a
    return (float(lo[0]), float(lo[1]), float(lo[2])), (float(hi[0]), float(hi[1]), float(hi[2]))


def read_body_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (T, 3)) of a PLY, OBJ or STL file (Open3D); DatasetError naming
    the file when it is missing, of another type, or holds no triangle."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DatasetError(f"targets.body_mesh: not a PLY, OBJ or STL file (suffix '{path.suffix}')", path)
    if not path.is_file():
        raise DatasetError("targets.body_mesh: mesh file not found", path)
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.io.read_triangle_mesh(path)
    v = np.asarray(mesh.vertices, dtype=float)
    t = np.asarray(mesh.triangles, dtype=np.int32)
    if len(t) == 0 or not np.isfinite(v).all():
        raise DatasetError("targets.body_mesh: no triangle read (an empty, damaged or point-only mesh file)", path)
    return v, t
