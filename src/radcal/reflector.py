"""The corner reflectors (octahedral, trihedral): geometry and radar cross-section shared by the front
end, the calibration and the simulator (none of them owns it; radcal.sim.targets builds scenes from it).

The trihedral (kind "trihedral") is one octant of the octahedral reflector: three triangular plates
in the planes x = 0, y = 0, z = 0 of the target frame, with corners at the origin and at a on two
axes, a the edge (the same `circumradius_m`). Its apex, the origin, is the radar phase centre, its
symmetry axis (1, 1, 1)/sqrt(3), and it looks the same only under the three turns about that axis.

Geometry (target frame, circumradius a): three mutually orthogonal square metal plates whose
corners lie on the axes at +-a (the plate in the xy-plane has corners (+-a, 0, 0), (0, +-a, 0)),
so the outline is an octahedron and the eight octants are eight triangular trihedral corner
reflectors of edge a. The plates meet at the origin, the common apex of the eight trihedrals:
the radar's phase centre. Foam blocks (boxes in units of a, e.g. DEFAULT_FOAM_BLOCKS) are
lidar-visible and radar-transparent, so only the metal enters the radar model.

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

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from radcal.geometry import make_transform, rotation_angle_deg

FloatArray = NDArray[np.float64]
Box = tuple[tuple[float, float, float], tuple[float, float, float]]
"""An axis-aligned box (min corner, max corner) in units of the circumradius, target frame."""

DEFAULT_FOAM_BLOCKS: tuple[Box, ...] = (
    ((0.0, -0.5, -0.5), (1.0, 0.5, 0.5)),  # a cube on the +x side
    ((-0.5, 0.45, -0.9), (0.5, 0.85, 0.9)),  # a slab on the +y side, taller than wide
)
"""Polystyrene blocks on two sides of the reflector (paper, fig. 1): the simulator's default build."""

TRIHEDRAL_LOBE_HALF_POWER_DEG = 20.0
"""Half-width at half power of a triangular trihedral's RCS lobe (about 40 deg full width)."""

OCTANT_AXES: FloatArray = (
    np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=float) / np.sqrt(3.0)
)
"""(8, 3) unit axes of the eight trihedrals in the target frame."""

PLATE_NORMALS: FloatArray = np.eye(3)[[2, 0, 1]]
"""(3, 3) unit normals of the plates in the xy, yz and xz planes (the order of `plate_mesh`)."""

SPEED_OF_LIGHT_M_S = 299_792_458.0

ReflectorKind = Literal["octahedral", "trihedral"]
TRIHEDRAL_AXIS: FloatArray = np.ones(3) / np.sqrt(3.0)


# --- radar cross-section ----------------------------------------------------------------------


def trihedral_peak_rcs_at_wavelength(circumradius_m: float, wavelength_m: float) -> float:
    """Peak RCS (m^2) of one triangular trihedral of edge a = circumradius: 4 pi a^4 / (3 lambda^2)."""
    return float(4.0 * np.pi * circumradius_m**4 / (3.0 * wavelength_m**2))


def trihedral_peak_rcs_m2(circumradius_m: float, frequency_hz: float) -> float:
    """trihedral_peak_rcs_at_wavelength at the wavelength of frequency_hz."""
    return trihedral_peak_rcs_at_wavelength(circumradius_m, SPEED_OF_LIGHT_M_S / frequency_hz)


def octahedral_rcs_at_wavelength(
    view_dir_target: FloatArray, circumradius_m: float, wavelength_m: float, floor_db: float = -20.0
) -> FloatArray:
    """RCS (m^2) seen from unit directions (N, 3) pointing from the target towards the radar (target frame)."""
    v = np.asarray(view_dir_target, dtype=float)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    cos_angle = np.clip(v @ OCTANT_AXES.T, -1.0, 1.0)  # (N, 8)
    angle = np.arccos(cos_angle)
    sigma = np.radians(TRIHEDRAL_LOBE_HALF_POWER_DEG) / np.sqrt(2.0 * np.log(2.0))
    lobes = np.exp(-0.5 * (angle / sigma) ** 2).sum(axis=-1)
    return trihedral_peak_rcs_at_wavelength(circumradius_m, wavelength_m) * (lobes + 10.0 ** (floor_db / 10.0))


def trihedral_rcs_at_wavelength(
    view_dir_target: FloatArray, circumradius_m: float, wavelength_m: float, floor_db: float = -20.0
) -> FloatArray:
    """RCS (m^2) of one triangular trihedral (kind "trihedral"): its single lobe about TRIHEDRAL_AXIS,
    plus the floor; from behind (the view on the plates' outside) only the floor."""
    v = np.asarray(view_dir_target, dtype=float)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    angle = np.arccos(np.clip(v @ TRIHEDRAL_AXIS, -1.0, 1.0))
    sigma = np.radians(TRIHEDRAL_LOBE_HALF_POWER_DEG) / np.sqrt(2.0 * np.log(2.0))
    lobe = np.where(angle < 0.5 * np.pi, np.exp(-0.5 * (angle / sigma) ** 2), 0.0)
    return trihedral_peak_rcs_at_wavelength(circumradius_m, wavelength_m) * (lobe + 10.0 ** (floor_db / 10.0))


def reflector_rcs_m2(
    view_dir_target: FloatArray, circumradius_m: float, frequency_hz: float, floor_db: float = -20.0,
    kind: ReflectorKind = "octahedral",
) -> FloatArray:
    """The lobe model's RCS of `kind` (octahedral: eight lobes, trihedral: one) at frequency_hz."""
    rcs = trihedral_rcs_at_wavelength if kind == "trihedral" else octahedral_rcs_at_wavelength
    return rcs(view_dir_target, circumradius_m, SPEED_OF_LIGHT_M_S / frequency_hz, floor_db)


# --- mounting -----------------------------------------------------------------------------------


def catch_rain_rotation() -> FloatArray:
    """R (3, 3) taking the target frame's body diagonal (1, 1, 1)/sqrt(3) to +z (up)."""
    from scipy.spatial.transform import Rotation

    d = np.ones(3) / np.sqrt(3.0)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(d, z)
    angle = np.arccos(d @ z)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def level_trihedral_rotation() -> FloatArray:
    """R (3, 3) of a trihedral mounted the usual way: its axis level along +x (it looks at a radar
    at its height), the seam along the target's z axis in the vertical plane through +x, upward."""
    x = TRIHEDRAL_AXIS
    z = np.array([0.0, 0.0, 1.0]) - x * x[2]  # the z seam without its part along the axis
    z = z / np.linalg.norm(z)
    return _frame_to(x, z)


def _frame_to(axis: FloatArray, up: FloatArray) -> FloatArray:
    """The rotation taking `axis` to +x and `up` (unit, orthogonal to it) to +z."""
    return np.array([axis, np.cross(up, axis), up])


def mounting_rotation(kind: ReflectorKind = "octahedral") -> FloatArray:
    """R (3, 3) of the standard mounting of `kind` before its yaw: catch-rain for the octahedral
    reflector, axis level for the trihedral (TargetDetectConfig.mounting "catch_rain" assumes it)."""
    return level_trihedral_rotation() if kind == "trihedral" else catch_rain_rotation()


def symmetry_rotations(kind: ReflectorKind = "octahedral") -> FloatArray:
    """(S, 3, 3) rotations that map the plates onto themselves: the 24 of a cube (octahedral), the
    three turns about the axis (trihedral). A fitted orientation is known up to these."""
    from scipy.spatial.transform import Rotation

    if kind == "trihedral":
        return np.stack([np.eye(3), np.eye(3)[[2, 0, 1]], np.eye(3)[[1, 2, 0]]])
    return Rotation.create_group("O").as_matrix()


def symmetric_angle_deg(R_fit: FloatArray, R_true: FloatArray, kind: ReflectorKind = "octahedral") -> float:
    """Angle (deg) between two orientations (3, 3) of a reflector modulo its plates' symmetries
    (symmetry_rotations): a plate fit cannot tell them apart, and the radar sees them alike."""
    return min(rotation_angle_deg(R_fit, R_true @ g) for g in symmetry_rotations(kind))


def yaw_matrix(yaw_rad: float) -> FloatArray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def target_transform(xyz_m: FloatArray, yaw_rad: float, kind: ReflectorKind = "octahedral") -> FloatArray:
    """T_scene_target of a reflector in its standard mounting (mounting_rotation) at xyz_m, turned
    by yaw_rad about the vertical."""
    return make_transform(yaw_matrix(yaw_rad) @ mounting_rotation(kind), xyz_m)


# --- meshes and model points ----------------------------------------------------------------------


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


def plate_mesh(circumradius_m: float) -> tuple[FloatArray, NDArray[np.int32]]:
    """The three square plates (xy, yz, xz planes) as 15 vertices and 12 triangles, 4 per plate.

    Each plate is a fan of four triangles around the centre, so the plate edges meet there.
    """
    a = float(circumradius_m)
    verts: list[list[float]] = []
    tris: list[list[int]] = []
    for i, j in ((0, 1), (1, 2), (0, 2)):
        base = len(verts)
        for sign_i, sign_j in ((1, 0), (0, 1), (-1, 0), (0, -1)):
            p = [0.0, 0.0, 0.0]
            p[i], p[j] = sign_i * a, sign_j * a
            verts.append(p)
        verts.append([0.0, 0.0, 0.0])
        for k in range(4):
            tris.append([base + k, base + (k + 1) % 4, base + 4])
    return np.asarray(verts, dtype=float), np.asarray(tris, dtype=np.int32)


def trihedral_plate_mesh(edge_m: float) -> tuple[FloatArray, NDArray[np.int32]]:
    """The trihedral's three triangular plates (xy, yz, xz planes, the first octant): 4 vertices, 3 triangles."""
    a = float(edge_m)
    v = np.array([[0.0, 0.0, 0.0], [a, 0.0, 0.0], [0.0, a, 0.0], [0.0, 0.0, a]])
    return v, np.array([[0, 1, 2], [0, 2, 3], [0, 1, 3]], dtype=np.int32)


def reflector_mesh(
    circumradius_m: float, foam_blocks: Sequence[Box] = DEFAULT_FOAM_BLOCKS, kind: ReflectorKind = "octahedral",
) -> tuple[FloatArray, NDArray[np.int32], NDArray[np.int32]]:
    """Triangles of the reflector in its own frame: (vertices (V, 3), triangles (T, 3), part (T,)).

    part is 0 for metal plates and 1 for foam. Plates have zero thickness (the ray caster hits
    both faces). foam_blocks are boxes in units of the circumradius.
    """
    a = float(circumradius_m)
    v, t = trihedral_plate_mesh(a) if kind == "trihedral" else plate_mesh(a)
    verts, tris, part = v.tolist(), t.tolist(), [0] * len(t)
    for lo, hi in foam_blocks:
        bv, bt = box_mesh(np.array(lo) * a, np.array(hi) * a)
        tris.extend((bt + len(verts)).tolist())
        verts.extend(bv.tolist())
        part.extend([1] * len(bt))
    return np.asarray(verts, dtype=float), np.asarray(tris, dtype=np.int32), np.asarray(part, dtype=np.int32)


@cache
def plate_footprint(kind: ReflectorKind = "octahedral") -> float:
    """The smallest horizontal size of the plates seen from above in the kind's standard mounting
    (mounting_rotation), over every yaw: min over yaw of max(x extent, y extent), in circumradii.
    The front end's head gate measures a candidate the same way (max of its x and y extents), so
    this is the least a whole reflector of this kind can measure there: octahedral 1.577
    (a hexagon of radius sqrt(2/3)), trihedral 1.0 (its level edge)."""
    v, _, _ = reflector_mesh(1.0, (), kind)
    w = v @ mounting_rotation(kind).T
    yaws = np.radians(np.arange(0.0, 360.0, 0.25))
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    x, y = c * w[:, 0] - s * w[:, 1], s * w[:, 0] + c * w[:, 1]  # (Y, V)
    return float(np.min(np.maximum(np.ptp(x, axis=1), np.ptp(y, axis=1))))


def sample_mesh_surface(
    vertices: FloatArray, triangles: NDArray[np.int32], spacing_m: float, seed: int = 0
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Points (P, 3), unit normals (P, 3) and triangle index (P,) sampled uniformly by area, about
    one per spacing_m^2; seeded so that a model is the same on every call."""
    tri = vertices[triangles]  # (T, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(2 * area, 1e-12)[:, None]
    n = int(area.sum() / spacing_m**2)
    rng = np.random.default_rng(seed)
    which = rng.choice(len(triangles), n, p=area / area.sum())
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    e0, e1, e2 = tri[which, 0], tri[which, 1], tri[which, 2]
    points = e0 + u[:, None] * (e1 - e0) + w[:, None] * (e2 - e0)
    return points, normals[which], which


@dataclass(frozen=True)
class ReflectorModel:
    """The target as the user described it (dataset.yaml `targets:`, radcal.config.TargetSpec): the
    reflector's kind and size, and the lidar-visible body the mesh fit adds to the plates (foam
    boxes in units of the circumradius, and/or a mesh in metres, both in the target frame)."""

    kind: ReflectorKind = "octahedral"
    circumradius_m: float = 0.2
    foam_blocks: tuple[Box, ...] = DEFAULT_FOAM_BLOCKS
    body_vertices: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    body_triangles: NDArray[np.int32] = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int32))

    def mounted_height_m(self) -> float:
        """Vertical extent (m) of the plates and body in the kind's standard mounting (mounting_rotation)."""
        v, _, _ = self.mesh()
        z = v @ mounting_rotation(self.kind)[2]
        return float(z.max() - z.min())

    def apex_offset_m(self) -> float:
        """Horizontal distance (m) from the plates' area centroid to the apex in the standard mounting:
        0 for the octahedral reflector (symmetric about it), 0.385 a for a level trihedral. A mast
        carries the reflector under its apex (the radar centre), so it lies this far off the head's middle."""
        v, t = trihedral_plate_mesh(self.circumradius_m) if self.kind == "trihedral" else plate_mesh(self.circumradius_m)
        tri = v[t]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        centroid = mounting_rotation(self.kind) @ ((tri.mean(axis=1) * area[:, None]).sum(axis=0) / area.sum())
        return float(np.hypot(centroid[0], centroid[1]))

    def plate_footprint_m(self) -> float:
        """plate_footprint of the kind, in metres (the plates only: the lidar may miss the foam)."""
        return plate_footprint(self.kind) * self.circumradius_m

    def mesh(self) -> tuple[FloatArray, NDArray[np.int32], NDArray[np.int32]]:
        """reflector_mesh of the plates and foam boxes, with the body mesh appended as foam (part 1)."""
        v, t, part = reflector_mesh(self.circumradius_m, self.foam_blocks, self.kind)
        if len(self.body_triangles) == 0:
            return v, t, part
        tris = np.vstack([t, self.body_triangles + len(v)]).astype(np.int32)
        return np.vstack([v, self.body_vertices]), tris, np.r_[part, np.ones(len(self.body_triangles), dtype=np.int32)]
