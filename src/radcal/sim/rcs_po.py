"""Radar cross-section of the octahedral corner reflector from its plates (held-out physics).

The reflector (radcal.sim.targets) is three orthogonal square plates, corners on the axes at
+-a. Its backscatter is the coherent sum of the contributions a shooting-and-bouncing-rays
analysis separates by the number of bounces, each from the geometry alone (no fitted lobe):

- triple bounce, per octant cup (a triangular trihedral of edge a): the geometrical-optics
  effective area. Three reflections in orthogonal planes invert a ray, so a ray entering the
  aperture triangle at a point leaves at its mirror through the apex's projection; the lit part
  is the aperture triangle intersected with its point reflection. In the triangle's barycentric
  coordinates b (b = entry point / a) the reflection is 2 beta - b with beta = v / sum(v), so the
  overlap is {sum b = 1, 0 <= b_i <= c_i = 2 beta_i} and inclusion-exclusion gives its share of
  the triangle: f = 1 - sum max(0, 1 - c_i)^2 + sum max(0, c_i - 1)^2. A = (a^2 / 2) sum(v) f,
  on the symmetry axis a^2 / sqrt(3), i.e. the textbook peak 4 pi a^4 / (3 lambda^2).
  Its phase centre is the apex (the path of an inverted ray equals a reflection at the apex).
- double bounce, per dihedral (two half-plates meeting along an axis e_k, in one quadrant):
  two reflections rotate a ray by 180 deg about the edge, so it comes back only when the view is
  perpendicular to the edge. Physical optics along the edge: the 2D effective width of a right
  dihedral of face width w is 2 w min(sin alpha, cos alpha); the faces are triangles (w = a - |t|
  at t along the edge), and the path of a ray at t is 2 t v_k longer, so the amplitude carries
  the Fourier transform of the triangle a - |t|: a^2 sinc^2(2 k v_k a / 2 pi), a flash about
  lambda / 2a (0.5 deg) wide across the edge. The co-polar return is cos 2 psi (psi: the field
  against the edge), for a linear polarisation the radar chooses.
- single bounce, per plate (a square of side a sqrt 2 turned 45 deg): the physical-optics
  integral of a flat plate, closed form (a product of sincs); it only matters near the plate
  normals, 35 deg above or below the horizon when hung catch-rain.

Shadowing of one part by another is left out (it only touches the weak tails of each term).

The trihedral (kind "trihedral", radcal.reflector: one cup, the first octant) is its cup's
triple bounce alone, from the front (every view component > 0); its dihedral and plate flashes
(the edges seen side-on, the plate normals) are left out: they lie outside the lobe a trihedral
is pointed with, and its plates are triangles, not the squares the terms above are for.
sigma = |S|^2 with S = (2 sqrt(pi) / lambda) sum(signed effective areas): odd bounces reverse
the field (-1), the dihedral returns cos 2 psi.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def triple_bounce_area_m2(view_dir: FloatArray, circumradius_m: float) -> FloatArray:
    """Effective area (m^2) of the cup that opens towards view_dir (N, 3) (unit, target frame)."""
    v = np.abs(np.asarray(view_dir, dtype=float))  # the cup facing v: its octant's signs
    s = v.sum(axis=-1)
    c = 2.0 * v / np.maximum(s, 1e-12)[..., None]
    f = 1.0 - np.sum(np.clip(1.0 - c, 0.0, None) ** 2, axis=-1) + np.sum(np.clip(c - 1.0, 0.0, None) ** 2, axis=-1)
    return 0.5 * circumradius_m**2 * s * np.clip(f, 0.0, None)


def _dihedral_area_m2(v: FloatArray, e_field: FloatArray | None, a: float, k_wave: float) -> FloatArray:
    """Signed co-polar effective area (m^2) of the dihedrals facing v (one quadrant per edge)."""
    total = np.zeros(len(v))
    for k in range(3):
        i, j = [m for m in range(3) if m != k]
        vi, vj, vk = np.abs(v[:, i]), np.abs(v[:, j]), v[:, k]
        perp = np.hypot(vi, vj)  # |v| off the edge: the 2D dihedral sees (vi, vj) / perp
        width = 2.0 * np.minimum(vi, vj) / np.maximum(perp, 1e-12)  # 2 min(sin, cos) per unit face width
        edge = a**2 * np.sinc(2.0 * k_wave * vk * a / (2.0 * np.pi)) ** 2  # FT of a - |t| over [-a, a]
        area = width * edge * perp  # the aperture element along the edge shrinks as sqrt(1 - v_k^2)
        if e_field is None:
            pol = 1.0  # |cos 2 psi| <= 1: no polarisation given, the largest return
        else:
            edge_perp = -vk[:, None] * v
            edge_perp[:, k] += 1.0  # e_k minus its part along v
            cos_psi = e_field[:, k] / np.maximum(np.linalg.norm(edge_perp, axis=1), 1e-12)
            pol = 2.0 * cos_psi**2 - 1.0
        total += area * pol
    return total


def _plate_area_m2(v: FloatArray, a: float, k_wave: float) -> FloatArray:
    """Signed effective area (m^2, odd bounce: negative) of the three square plates."""
    total = np.zeros(len(v))
    side = a * np.sqrt(2.0)
    for k in range(3):
        i, j = [m for m in range(3) if m != k]
        qu = 2.0 * k_wave * (v[:, i] + v[:, j]) / np.sqrt(2.0)  # along the square's own sides
        qw = 2.0 * k_wave * (v[:, i] - v[:, j]) / np.sqrt(2.0)
        ft = side**2 * np.sinc(qu * side / (2.0 * np.pi)) * np.sinc(qw * side / (2.0 * np.pi))
        total -= np.abs(v[:, k]) * ft
    return total


def reflector_scattering_m(
    view_dir_target: FloatArray,
    circumradius_m: float,
    wavelength_m: float,
    e_field_target: FloatArray | None = None,
    *,
    bounces: tuple[int, ...] = (1, 2, 3),
    kind: str = "octahedral",
) -> FloatArray:
    """Complex (here real, signed) backscatter amplitude S (m; sigma = S^2) for unit view
    directions (N, 3) from the target towards the radar, with the radar's unit E-field (N, 3)
    (target frame). Every part's phase centre is the apex, so S is real."""
    v = np.asarray(view_dir_target, dtype=float).reshape(-1, 3)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    e = None if e_field_target is None else np.asarray(e_field_target, dtype=float).reshape(-1, 3)
    a = float(circumradius_m)
    k_wave = 2.0 * np.pi / wavelength_m
    area = np.zeros(len(v))
    if kind == "trihedral":  # one cup, lit from the front only (module docstring)
        front = np.all(v > 0.0, axis=1)
        area = -np.where(front, triple_bounce_area_m2(v, a), 0.0) if 3 in bounces else area
        return 2.0 * np.sqrt(np.pi) / wavelength_m * area
    if 3 in bounces:
        area -= triple_bounce_area_m2(v, a)
    if 2 in bounces:
        area += _dihedral_area_m2(v, e, a, k_wave)
    if 1 in bounces:
        area += _plate_area_m2(v, a, k_wave)
    return 2.0 * np.sqrt(np.pi) / wavelength_m * area


def reflector_rcs_po_m2(
    view_dir_target: FloatArray,
    circumradius_m: float,
    wavelength_m: float,
    e_field_target: FloatArray | None = None,
    *,
    bounces: tuple[int, ...] = (1, 2, 3),
    kind: str = "octahedral",
) -> FloatArray:
    """RCS (m^2) of the reflector of `kind` from its plates; see reflector_scattering_m."""
    return reflector_scattering_m(view_dir_target, circumradius_m, wavelength_m, e_field_target, bounces=bounces, kind=kind) ** 2


def retro_beam_factor(bistatic_angle_rad: FloatArray, effective_area_m2: FloatArray, wavelength_m: float) -> FloatArray:
    """Amplitude (1 at 0) a retroreflector sends off its retro direction by the bistatic angle:
    the exit aperture (taken as a disc of the effective area) radiates an Airy pattern, so a
    corner lit from the ground image of the radar sends little back to the radar itself."""
    from scipy.special import j1

    d = 2.0 * np.sqrt(np.abs(effective_area_m2) / np.pi)
    x = np.pi * d / wavelength_m * np.sin(np.abs(bistatic_angle_rad))
    safe = np.where(x < 1e-9, 1.0, x)
    return np.where(x < 1e-9, 1.0, 2.0 * j1(safe) / safe)
