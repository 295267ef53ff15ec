"""The target as dataset.yaml describes it (TargetSpec -> ReflectorModel) and what the mesh fit does with it."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.config import TargetDetectConfig, TargetSpec
from radcal.errors import DatasetError
from radcal.frontend.mesh_fit import fit_target_hung, target_model_points
from radcal.frontend.target_model import read_body_mesh, reflector_model
from radcal.geometry import transform_points
from radcal.reflector import DEFAULT_FOAM_BLOCKS, box_mesh, sample_mesh_surface, target_transform


def test_without_foam_the_default_is_the_papers_blocks_for_octahedral_and_none_for_trihedral():
    assert reflector_model(TargetSpec(circumradius_m=0.2)).foam_blocks == DEFAULT_FOAM_BLOCKS
    tri = reflector_model(TargetSpec(kind="trihedral", circumradius_m=0.3))
    assert tri.foam_blocks == () and tri.kind == "trihedral" and tri.circumradius_m == 0.3


def test_foam_boxes_in_metres_become_boxes_in_circumradii():
    spec = TargetSpec(circumradius_m=0.2, foam_boxes=[{"centre_m": (0.1, 0.0, 0.0), "size_m": (0.2, 0.2, 0.2)}])
    assert np.allclose(np.array(reflector_model(spec).foam_blocks), [[[0, -0.5, -0.5], [1.0, 0.5, 0.5]]])


def test_body_mesh_is_read_and_moved_to_the_radar_centre(tmp_path):
    import open3d as o3d

    v, t = box_mesh(np.array([10.0, 20.0, 30.0]), np.array([110.0, 120.0, 130.0]))  # mm, apex at (10, 20, 30) mm
    path = tmp_path / "foam.stl"
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t))
    mesh.compute_triangle_normals()
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    spec = TargetSpec(circumradius_m=0.2, body_mesh={"file": "foam.stl", "radar_centre_m": (10, 20, 30), "unit_scale": 0.001})
    model = reflector_model(spec, tmp_path)
    assert model.foam_blocks == ()  # a declared body replaces the default foam
    assert np.allclose(model.body_vertices.min(axis=0), 0.0) and np.allclose(model.body_vertices.max(axis=0), 0.1)
    _, _, part = model.mesh()
    assert (part == 1).sum() == 12


@pytest.mark.parametrize("name,content,message", [
    ("foam.stl", None, "mesh file not found"),
    ("foam.txt", b"x", "not a PLY, OBJ or STL file"),
    ("foam.ply", b"ply\nformat ascii 1.0\nend_header\n", "no triangle read"),
])  # fmt: skip
def test_bad_body_mesh_names_the_file(tmp_path, name, content, message):
    if content is not None:
        (tmp_path / name).write_bytes(content)
    with pytest.raises(DatasetError, match=message) as info:
        read_body_mesh(tmp_path / name)
    assert str(info.value).startswith(str(tmp_path / name))


def test_the_mesh_fit_fits_the_declared_foam_not_the_default():
    """A target whose foam differs from the paper's: fitted with its declared boxes, the apex is
    found to a few mm; with the default blocks (what the fit did before `foam_boxes`) it is not."""
    rng = np.random.default_rng(3)
    boxes = [{"centre_m": (-0.06, 0.0, 0.0), "size_m": (0.12, 0.16, 0.12)}, {"centre_m": (0.0, -0.14, 0.0), "size_m": (0.16, 0.08, 0.16)}]
    declared = reflector_model(TargetSpec(circumradius_m=0.2, foam_boxes=boxes))
    v, t, _ = declared.mesh()
    surface, _, _ = sample_mesh_surface(v, t, 0.005, seed=1)
    T = target_transform(np.array([4.0, -2.0, 1.1]), 0.7)
    pts = transform_points(T, surface[rng.choice(len(surface), 1500)]) + rng.normal(0, 0.005, (1500, 3))
    up = np.array([0.0, 0.0, 1.0])
    T_fit, rmse = fit_target_hung(pts, up, 0.2, TargetDetectConfig(), declared)
    assert np.linalg.norm(T_fit[:3, 3] - T[:3, 3]) < 0.005 and rmse < 0.01
    T_default, rmse_default = fit_target_hung(pts, up, 0.2, TargetDetectConfig())
    assert rmse_default > 2 * rmse


def test_model_points_default_is_the_octahedral_with_default_foam():
    a, _ = target_model_points(0.2, 0.01)
    b, _ = target_model_points(0.2, 0.01, reflector_model(TargetSpec(circumradius_m=0.2)))
    assert np.array_equal(a, b)
