"""The calibration target: an aluminium octahedral corner reflector with two polystyrene foam blocks.

Geometry (target frame, circumradius a): three mutually orthogonal square metal plates whose
corners lie on the axes at +-a (the plate in the xy-plane has corners (+-a, 0, 0), (0, +-a, 0)),
so the outline is an octahedron and the eight octants are eight triangular trihedral corner
reflectors of edge a. Two foam blocks (FOAM_BLOCKS, in units of a) make the shape asymmetric for
the lidar; radar sees through foam, so only the metal enters the radar model.

Radar cross-section: a triangular trihedral of edge a has the peak RCS 4 pi a^4 / (3 lambda^2)
along its symmetry axis (Knott, Radar Cross Section, table 6.2), with a broad lobe (about 40 deg
between half-power points). The octahedral reflector's RCS against aspect is modelled as the
incoherent sum of eight such lobes along the octant axes (+-1, +-1, +-1)/sqrt(3), plus a floor
for plate edges and the dihedral between lobes. All eight trihedrals have their phase centre at
the common apex, the target centre, so the radar sees one point scatterer there.

Mounting: `catch_rain_rotation` hangs the reflector the way marine reflectors are hung, one
trihedral cup open upward (a body diagonal vertical); six lobes then point 19.5 deg above and
below the horizon, 60 deg apart in azimuth, which gives the horizontal ripple of a real one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from radcal.geometry import make_transform

FloatArray = NDArray[np.float64]

FOAM_BLOCKS: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    # (min corner, max corner) in units of the circumradius
    ((0.0, -0.5, -0.5), (1.0, 0.5, 0.5)),  # a cube on the +x side
    ((-0.5, 0.45, -0.9), (0.5, 0.85, 0.9)),  # a slab on the +y side, taller than wide
)
"""Polystyrene blocks on two sides of the reflector (paper, fig. 1): lidar-visible, radar-transparent."""

TRIHEDRAL_LOBE_HALF_POWER_DEG = 20.0
"""Half-width at half power of a triangular trihedral's RCS lobe (about 40 deg full width)."""

OCTANT_AXES: FloatArray = (
    np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=float) / np.sqrt(3.0)
)
"""(8, 3) unit axes of the eight trihedrals in the target frame."""

SPEED_OF_LIGHT_M_S = 299_792_458.0


def trihedral_peak_rcs_m2(circumradius_m: float, frequency_hz: float) -> float:
    """Peak RCS (m^2) of one triangular trihedral of edge a = circumradius: 4 pi a^4 / (3 lambda^2)."""
    wavelength = SPEED_OF_LIGHT_M_S / frequency_hz
    return float(4.0 * np.pi * circumradius_m**4 / (3.0 * wavelength**2))


def reflector_rcs_m2(
    view_dir_target: FloatArray, circumradius_m: float, frequency_hz: float, floor_db: float = -20.0
) -> FloatArray:
    """RCS (m^2) seen from unit directions (N, 3) pointing from the target towards the radar (target frame)."""
    v = np.asarray(view_dir_target, dtype=float)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    cos_angle = np.clip(v @ OCTANT_AXES.T, -1.0, 1.0)  # (N, 8)
    angle = np.arccos(cos_angle)
    sigma = np.radians(TRIHEDRAL_LOBE_HALF_POWER_DEG) / np.sqrt(2.0 * np.log(2.0))
    lobes = np.exp(-0.5 * (angle / sigma) ** 2).sum(axis=-1)
    return trihedral_peak_rcs_m2(circumradius_m, frequency_hz) * (lobes + 10.0 ** (floor_db / 10.0))


def catch_rain_rotation() -> FloatArray:
    """R (3, 3) taking the target frame's body diagonal (1, 1, 1)/sqrt(3) to +z (up)."""
    d = np.ones(3) / np.sqrt(3.0)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(d, z)
    angle = np.arccos(d @ z)
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def reflector_mesh(circumradius_m: float, foam: bool = True) -> tuple[FloatArray, NDArray[np.int32], NDArray[np.int32]]:
    """Triangles of the reflector in its own frame: (vertices (V, 3), triangles (T, 3), part (T,)).

    part is 0 for metal plates and 1 for foam. Plates have zero thickness (the ray caster hits
    both faces).
    """
    a = float(circumradius_m)
    verts: list[list[float]] = []
    tris: list[list[int]] = []
    part: list[int] = []
    for i, j in ((0, 1), (1, 2), (0, 2)):  # the plates in the xy, yz, xz planes
        base = len(verts)
        for sign_i, sign_j in ((1, 0), (0, 1), (-1, 0), (0, -1)):
            p = [0.0, 0.0, 0.0]
            p[i], p[j] = sign_i * a, sign_j * a
            verts.append(p)
        verts.append([0.0, 0.0, 0.0])
        centre = base + 4
        for k in range(4):  # four triangles around the centre (a fan), so the plate edges meet there
            tris.append([base + k, base + (k + 1) % 4, centre])
            part.append(0)
    if foam:
        for lo, hi in FOAM_BLOCKS:
            v, t = box_mesh(np.array(lo) * a, np.array(hi) * a)
            tris.extend((t + len(verts)).tolist())
            verts.extend(v.tolist())
            part.extend([1] * len(t))
    return np.asarray(verts, dtype=float), np.asarray(tris, dtype=np.int32), np.asarray(part, dtype=np.int32)


def box_mesh(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, NDArray[np.int32]]:
    """An axis-aligned box from corner lo to corner hi: 8 vertices, 12 outward-wound triangles."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    v = np.array([[hi[0] if b & 1 else lo[0], hi[1] if b & 2 else lo[1], hi[2] if b & 4 else lo[2]] for b in range(8)])
    t = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]],
        dtype=np.int32,
    )  # fmt: skip
    return v, t


def target_transform(xyz_m: FloatArray, yaw_rad: float) -> FloatArray:
    """T_scene_target of a reflector hung catch-rain at xyz_m, turned by yaw_rad about the vertical."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return make_transform(Rz @ catch_rain_rotation(), xyz_m)
