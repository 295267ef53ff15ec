"""A trihedral whose build adds what the user did not declare behind its plates (a foam base under the
bottom plate, the simulator's trihedral_backed): the plate fit keeps to the cup's inner faces
(plate_descent._ray_meets_plate)."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.frontend.plate_descent import Plates, plate_residuals, sided_residuals

A = 0.28


def test_a_point_off_the_cup_s_inner_faces_is_on_no_plate_of_a_trihedral():
    """Target frame, edge 0.28 m. A base point 45 mm under the bottom plate seen from below and behind,
    and one 30 mm under it near its front edge seen from in front (its ray passes beyond the edge):
    both within the inlier band of the bottom plate's plane and over its footprint, so without the
    rays they are its points; with them, on no plate. A plate hit moved 3 cm along its ray (range
    noise) stays the plate's, behind it; an octahedral reflector (both faces of a plate are cups)
    keeps the old assignment."""
    q = np.array([[0.08, 0.08, -0.045], [0.13, 0.13, -0.03]])
    s = np.array([[-2.0, -2.0, -4.0], [4.0, 4.0, 2.0]])
    trihedral = Plates(A, one_octant=True)
    r, k, valid = plate_residuals(q, trihedral, 0.025)
    assert valid.all() and (k == 0).all() and np.allclose(r, q[:, 2])  # without the rays: the bottom plate's
    assert not sided_residuals(q, s, trihedral, 0.025)[2].any()
    assert not plate_residuals(q, trihedral, 0.025, s=s)[2].any()
    assert sided_residuals(q, s, Plates(A), 0.025)[2].all()  # octahedral: unchanged
    hit, sensor = np.array([0.12, 0.12, 0.0]), np.array([4.0, 4.0, 2.0])
    u = (hit - sensor) / np.linalg.norm(hit - sensor)
    r, k, valid = sided_residuals((hit + 0.03 * u)[None], sensor[None], trihedral, 0.025)
    assert valid[0] and k[0] == 0 and r[0] == pytest.approx(-0.03 * abs(u[2]))
