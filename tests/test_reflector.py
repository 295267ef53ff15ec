from __future__ import annotations

import numpy as np
import pytest

from radcal.reflector import (
    PLATE_NORMALS,
    SPEED_OF_LIGHT_M_S,
    octahedral_rcs_at_wavelength,
    plate_mesh,
    reflector_mesh,
    reflector_rcs_m2,
    sample_mesh_surface,
)  # fmt: skip


def test_plates_meet_at_the_apex_and_samples_lie_on_them():
    v, t = plate_mesh(0.25)
    points, normals, which = sample_mesh_surface(v, t, 0.01, seed=3)
    plate = which // 4  # four triangles per plate
    # every sample is on its plate's plane, within the square of half-diagonal a
    assert np.abs(np.einsum("ij,ij->i", points, PLATE_NORMALS[plate])).max() < 1e-12
    assert np.abs(np.abs(np.einsum("ij,ij->i", normals, PLATE_NORMALS[plate])) - 1).max() < 1e-12
    assert np.abs(points).sum(axis=1).max() <= 0.25 + 1e-12
    assert len(points) == int(3 * 2 * 0.25**2 / 0.01**2)


def test_foam_blocks_are_scaled_by_the_circumradius():
    v, t, part = reflector_mesh(0.2, [((0.0, 0.0, 0.0), (1.0, 0.5, 0.25))])
    assert (part == 1).sum() == 12
    assert np.allclose(v[t[part == 1]].reshape(-1, 3).max(axis=0), [0.2, 0.1, 0.05])


def test_rcs_at_frequency_is_rcs_at_its_wavelength():
    view = np.random.default_rng(0).normal(size=(20, 3))
    f = 76.5e9
    assert np.array_equal(reflector_rcs_m2(view, 0.2, f), octahedral_rcs_at_wavelength(view, 0.2, SPEED_OF_LIGHT_M_S / f))
    assert reflector_rcs_m2(view, 0.3, f)[0] / reflector_rcs_m2(view, 0.15, f)[0] == pytest.approx(16.0)


def test_trihedral_is_three_right_triangles_at_one_corner_mounted_axis_level():
    from radcal.reflector import TRIHEDRAL_AXIS, mounting_rotation, reflector_mesh, symmetry_rotations

    a = 0.3
    v, t, part = reflector_mesh(a, (), "trihedral")
    tri = v[t]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert np.allclose(area, a**2 / 2) and np.all(part == 0)
    assert np.allclose(v.min(axis=0), 0.0) and np.allclose(v.max(axis=0), a)  # apex at the origin, edges along +x, +y, +z
    R = mounting_rotation("trihedral")
    assert np.allclose(R @ TRIHEDRAL_AXIS, [1.0, 0.0, 0.0]) and np.isclose(np.linalg.det(R), 1.0)  # axis level
    assert (R @ [0.0, 0.0, 1.0])[2] > 0.8  # its z seam up
    for g in symmetry_rotations("trihedral"):
        assert np.allclose(np.sort((v @ g.T).round(9), axis=0), np.sort(v.round(9), axis=0))
