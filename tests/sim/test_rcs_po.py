"""The physical-optics RCS of the octahedral reflector against textbook values, an independent ray
trace, its symmetry, and the ground's Fresnel coefficient."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.sim.presets import GroundSpec
from radcal.sim.rcs_po import (
    reflector_rcs_po_m2,
    retro_beam_factor,
    triple_bounce_area_m2,
)
from radcal.sim.target_returns import fresnel_reflection
from radcal.sim.targets import (
    SPEED_OF_LIGHT_M_S,
    catch_rain_rotation,
    trihedral_peak_rcs_m2,
)

A = 0.2
FREQ = 76.5e9
LAM = SPEED_OF_LIGHT_M_S / FREQ


def _unit(v):
    v = np.atleast_2d(np.asarray(v, dtype=float))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _ray_traced_triple_area(v: np.ndarray, a: float, n: int = 400) -> float:
    """Area (m^2, across v) of the rays that leave a triangular trihedral of edge a after exactly
    three bounces, by tracing a grid of rays (an independent check of the closed form)."""
    v = v / np.linalg.norm(v)
    e1 = np.cross(v, [0.0, 0.0, 1.0] if abs(v[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(v, e1)
    s = np.linspace(-1.2 * a, 1.2 * a, n)
    cell = (s[1] - s[0]) ** 2
    u, w = np.meshgrid(s, s)
    p = 3.0 * a * v + u.reshape(-1, 1) * e1 + w.reshape(-1, 1) * e2
    d = np.broadcast_to(-v, p.shape).copy()
    bounces = np.zeros(len(p), dtype=int)
    alive = np.ones(len(p), dtype=bool)
    for _ in range(4):
        t_hit = np.full(len(p), np.inf)
        plane = np.full(len(p), -1)
        for k in range(3):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -p[:, k] / d[:, k]
            q = p + t[:, None] * d
            others = np.delete(q, k, axis=1)
            on = (t > 1e-9) & np.all(others >= 0, axis=1) & (others.sum(axis=1) <= a)  # the plate triangle
            better = on & (t < t_hit)
            t_hit[better], plane[better] = t[better], k
        hit = alive & (plane >= 0)
        idx = np.flatnonzero(hit)
        p[idx] = p[idx] + t_hit[idx, None] * d[idx]
        d[idx, plane[idx]] *= -1.0
        bounces[idx] += 1
        alive &= hit
    retro = (bounces == 3) & np.all(np.isclose(d, v, atol=1e-9), axis=1)
    return float(retro.sum() * cell)


def test_peak_is_the_textbook_triangular_trihedral():
    axis = _unit([1, 1, 1])
    triple = reflector_rcs_po_m2(axis, A, LAM, bounces=(3,))[0]
    assert triple == pytest.approx(trihedral_peak_rcs_m2(A, FREQ), rel=1e-9)
    # the plates (54.7 deg off their normals, their edges' PO tails) and the dihedrals (35 deg
    # off their edges' normal plane) change it by less than 3 % (0.13 dB) there
    assert reflector_rcs_po_m2(axis, A, LAM)[0] == pytest.approx(triple, rel=0.03)


@pytest.mark.parametrize("v", [[1, 1, 1], [1, 0.5, 0.2], [1, 0.1, 0.1], [0.3, 1, 0.05], [2, 1, 1]])
def test_triple_bounce_area_matches_a_ray_trace(v):
    v = _unit(v)[0]
    traced = _ray_traced_triple_area(v, A)
    assert triple_bounce_area_m2(v[None], A)[0] == pytest.approx(traced, rel=0.02, abs=2e-4)


def test_rcs_has_the_octahedral_symmetry():
    rng = np.random.default_rng(3)
    v = _unit(rng.normal(size=(200, 3)))
    e = _unit(np.cross(v, rng.normal(size=(200, 3))))
    base = reflector_rcs_po_m2(v, A, LAM, e)
    for perm in ([1, 2, 0], [1, 0, 2]):  # a turn about the body diagonal, a swap of two plates
        assert np.allclose(reflector_rcs_po_m2(v[:, perm], A, LAM, e[:, perm]), base, rtol=1e-9)
    flip = np.array([-1.0, 1.0, -1.0])
    assert np.allclose(reflector_rcs_po_m2(v * flip, A, LAM, e * flip), base, rtol=1e-9)
    assert np.allclose(reflector_rcs_po_m2(-v, A, LAM, -e), base, rtol=1e-9)


def test_plate_at_normal_incidence_and_dihedral_flash():
    assert reflector_rcs_po_m2(_unit([0, 0, 1]), A, LAM)[0] == pytest.approx(4 * np.pi * (2 * A**2) ** 2 / LAM**2, rel=1e-6)
    # edge-on to the xy plate, between the x and y plates: the dihedral along z, field along the edge
    flash = _unit([1, 1, 0])
    along = reflector_rcs_po_m2(flash, A, LAM, _unit([0, 0, 1]))[0]
    assert along == pytest.approx(8 * np.pi * A**4 / LAM**2, rel=1e-3)  # plus the plates' faint edge tails
    # the field at 45 deg to the edge: the dihedral turns it by 90 deg, nothing co-polar comes back
    assert reflector_rcs_po_m2(flash, A, LAM, _unit([1, -1, np.sqrt(2)]))[0] < 1e-6 * along
    # the flash is lambda / 2a wide across the edge (the first null of sinc^2), a broad triple lobe beyond
    tilt = LAM / (2 * A)
    off = reflector_rcs_po_m2(_unit([np.cos(tilt) / np.sqrt(2)] * 2 + [np.sin(tilt)]), A, LAM, _unit([0, 0, 1]), bounces=(2,))[0]
    assert off < 1e-6 * along


def test_catch_rain_rcs_depends_on_elevation():
    R = catch_rain_rotation()
    az = np.radians(np.arange(0.0, 360.0, 0.25))

    def ring(el_deg):
        el = np.radians(el_deg)
        v = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full_like(az, np.sin(el))], 1)
        e = np.stack([-np.sin(az), np.cos(az), 0 * az], 1)
        return reflector_rcs_po_m2(v @ R, A, LAM, e @ R)  # R^T v: the view in the target frame

    r0, r3 = ring(0.0), ring(3.0)
    assert np.allclose(r0[: 480], r0[480:960], rtol=1e-6)  # three-fold about the vertical
    assert np.max(np.abs(10 * np.log10(r3 / r0))) > 3.0  # lobes move with elevation


def test_retro_beam_and_fresnel():
    area = A**2 / np.sqrt(3)
    assert retro_beam_factor(np.zeros(1), np.array([area]), LAM)[0] == 1.0
    assert abs(retro_beam_factor(np.radians([5.0]), np.array([area]), LAM)[0]) < 0.05
    g = GroundSpec(kind="two_ray", permittivity=4.0, permittivity_imag=0.0)
    # normal incidence: (1 - sqrt(eps)) / (1 + sqrt(eps)) = -1/3 for both polarisations; grazing: -1
    for pol in ("horizontal", "vertical"):
        assert fresnel_reflection(np.array([np.pi / 2]), g, pol, LAM)[0] == pytest.approx(-1 / 3 if pol == "horizontal" else 1 / 3)
        assert fresnel_reflection(np.array([1e-6]), g, pol, LAM)[0] == pytest.approx(-1.0, abs=1e-4)
    # vertical polarisation passes through zero at Brewster's angle, atan(1 / sqrt(eps)) from grazing... (tan = 1/sqrt(eps))
    brewster = np.arctan(1.0 / np.sqrt(4.0))
    assert abs(fresnel_reflection(np.array([brewster]), g, "vertical", LAM)[0]) < 1e-9
    rough = g.model_copy(update={"roughness_m": 0.001})
    ratio = fresnel_reflection(np.array([0.1]), rough, "horizontal", LAM)[0] / fresnel_reflection(np.array([0.1]), g, "horizontal", LAM)[0]
    assert ratio == pytest.approx(np.exp(-0.5 * (4 * np.pi / LAM * 0.001 * np.sin(0.1)) ** 2))


def test_trihedral_is_one_cup_its_peak_the_triangular_trihedrals():
    """A trihedral (one octant's three triangular plates) peaks along its axis at 4 pi a^4 / (3 lambda^2)
    (Knott, table 6.2, triangular trihedral of edge a; 12 pi a^4 / lambda^2 is the square trihedral's),
    checked against the ray-traced effective area (sigma = 4 pi A^2 / lambda^2), and answers only
    from its open side."""
    axis = _unit([1, 1, 1])
    peak = reflector_rcs_po_m2(axis, A, LAM, kind="trihedral")[0]
    assert peak == pytest.approx(4.0 * np.pi * A**4 / (3.0 * LAM**2), rel=1e-9)
    traced = 4.0 * np.pi * _ray_traced_triple_area(axis[0], A) ** 2 / LAM**2
    assert peak == pytest.approx(traced, rel=0.03)
    off = _unit([1, 0.5, 0.2])  # 30 deg off the axis: the cup's own GO area, traced
    assert reflector_rcs_po_m2(off, A, LAM, kind="trihedral")[0] == pytest.approx(
        4.0 * np.pi * _ray_traced_triple_area(off[0], A) ** 2 / LAM**2, rel=0.05)
    other_cups = _unit([[-1, -1, -1], [1, -1, 1], [-1, 1, 1]])
    assert np.all(reflector_rcs_po_m2(other_cups, A, LAM, kind="trihedral") == 0.0)
    assert np.all(reflector_rcs_po_m2(other_cups, A, LAM, bounces=(3,)) == pytest.approx(peak))  # the octahedral's: eight cups


def test_trihedral_lobe_model_has_one_lobe():
    from radcal.sim.targets import reflector_rcs_m2

    v = _unit([[1, 1, 1], [-1, -1, -1], [1, -1, 1]])
    tri = reflector_rcs_m2(v, A, FREQ, -20.0, "trihedral")
    octa = reflector_rcs_m2(v, A, FREQ, -20.0)
    assert tri[0] == pytest.approx(trihedral_peak_rcs_m2(A, FREQ) * (1 + 0.01), rel=1e-3)
    assert tri[1] == pytest.approx(trihedral_peak_rcs_m2(A, FREQ) * 0.01) and tri[2] < 0.02 * tri[0]
    assert octa[1] == pytest.approx(octa[0]) and octa[2] == pytest.approx(octa[0])
