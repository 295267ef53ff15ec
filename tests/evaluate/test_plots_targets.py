from __future__ import annotations

import struct

import numpy as np

from radcal.evaluate.plots_targets import TargetFitView, plate_outlines, save_target_fits
from radcal.geometry import transform_points
from radcal.reflector import plate_mesh, sample_mesh_surface, target_transform

A = 0.2


def _view(rng, label: str, xyz) -> TargetFitView:
    v, t = plate_mesh(A)
    p, _, _ = sample_mesh_surface(v, t, 0.01, seed=0)
    T = target_transform(np.asarray(xyz, float), rng.uniform(-np.pi, np.pi))
    return TargetFitView(label, T, transform_points(T, p) + rng.normal(0, 0.005, p.shape), A)


def test_plate_outlines_are_the_plates_squares_about_the_apex(rng):
    T = target_transform(np.array([1.0, 2.0, 1.5]), 0.3)
    for o in plate_outlines(T, A):
        assert o.shape == (5, 3)
        np.testing.assert_allclose(np.linalg.norm(o - T[:3, 3], axis=1), A, atol=1e-12)  # vertices at a from the apex
        np.testing.assert_allclose(o[0], o[-1])  # closed


def test_target_fits_figure_is_written_at_its_size(rng, tmp_path):
    views = [_view(rng, "scene_00 #0", [3.0, 1.0, 1.0]), _view(rng, "scene_00 #1", [-2.0, 4.0, 1.2])]
    path = save_target_fits(tmp_path / "targets.png", views, dpi=50)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (int(3.2 * 4 * 50), int(3.0 * 50))  # two targets: one row of four views


def test_the_report_section_says_why_there_is_no_figure(tmp_path):
    from radcal.evaluate.plots_targets import targets_section_html

    body = targets_section_html(tmp_path)
    assert body.startswith("<p>No target fits to show:") and "no targets/targets.json" in body and "<img" not in body


def test_a_trihedral_is_drawn_as_its_three_triangles():
    """The declared kind's plates: a trihedral's outlines are its triangles (apex and a on two of the
    target's axes), not the octahedral squares."""
    from radcal.reflector import trihedral_plate_mesh

    T = target_transform(np.array([1.0, 2.0, 1.5]), 0.3, "trihedral")
    outlines = plate_outlines(T, A, "trihedral")
    v, tris = trihedral_plate_mesh(A)
    assert len(outlines) == 3
    for o, tri in zip(outlines, tris):
        assert o.shape == (4, 3)
        np.testing.assert_allclose(o[:3], transform_points(T, v[tri]), atol=1e-12)
        np.testing.assert_allclose(o[0], o[-1])  # closed
    corners = np.concatenate(outlines)
    assert np.min(np.linalg.norm(corners - T[:3, 3], axis=1)) < 1e-12  # the apex is a corner of each
