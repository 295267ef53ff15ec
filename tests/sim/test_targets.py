from __future__ import annotations

import numpy as np
import pytest

from radcal.sim.targets import (
    OCTANT_AXES,
    catch_rain_rotation,
    reflector_mesh,
    reflector_rcs_m2,
    trihedral_peak_rcs_m2,
)  # fmt: skip


def test_peak_rcs_is_the_trihedral_formula():
    lam = 299_792_458.0 / 76.5e9
    assert trihedral_peak_rcs_m2(0.2, 76.5e9) == pytest.approx(4 * np.pi * 0.2**4 / (3 * lam**2))
    assert 10 * np.log10(trihedral_peak_rcs_m2(0.2, 76.5e9)) == pytest.approx(26.4, abs=0.1)


def test_rcs_has_eight_lobes_and_dips_between_them():
    peak = trihedral_peak_rcs_m2(0.2, 76.5e9)
    on_axis = reflector_rcs_m2(OCTANT_AXES, 0.2, 76.5e9)
    assert np.allclose(on_axis / peak, on_axis[0] / peak) and 1.0 < on_axis[0] / peak < 1.1
    between = reflector_rcs_m2(np.array([[1.0, 0.0, 0.0]]), 0.2, 76.5e9)  # along a plate axis: 54.7 deg from 4 lobes
    assert between[0] < 0.2 * peak


def test_catch_rain_puts_a_body_diagonal_up_and_six_lobes_near_the_horizon():
    R = catch_rain_rotation()
    elev = np.degrees(np.arcsin(np.clip((OCTANT_AXES @ R.T)[:, 2], -1, 1)))
    assert sorted(np.round(elev, 1)) == [-90.0, -19.5, -19.5, -19.5, 19.5, 19.5, 19.5, 90.0]


def test_mesh_has_three_plates_and_two_foam_blocks():
    v, t, part = reflector_mesh(0.2)
    assert (part == 0).sum() == 12 and (part == 1).sum() == 24
    assert np.abs(v[t[part == 0]]).max() == pytest.approx(0.2)
