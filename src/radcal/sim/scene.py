"""A simulated yard: ground, clutter, reflectors on tripods, and the robot's stop-and-go trajectory.

One `Scene` holds everything both sensors need: triangle meshes for the lidar (with a material
per triangle), point scatterers for the radar (with RCS, facing normal and a fixed phase), the
true target poses, and a `Trajectory` giving T_scene_lidar at any time (radcal.sim.trajectory:
planar, stop-and-go, exactly still at stops).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from radcal.reflector import ReflectorKind
from radcal.sim.presets import SimConfig, TargetBuildSpec
from radcal.sim.targets import TARGET_BUILDS, box_mesh, build_mesh, target_transform
from radcal.sim.trajectory import Trajectory, make_trajectory  # noqa: F401  (Trajectory: public here before the split)

FloatArray = NDArray[np.float64]

# Lidar reflectivity (0..1) per material: the intensity channel and weak-return noise use it.
MATERIALS: dict[str, float] = {
    "ground": 0.15, "wall": 0.5, "pole": 0.6, "vehicle": 0.35, "bush": 0.25,
    "tripod": 0.3, "metal": 0.9, "foam": 0.8, "metal_specular": 0.9,
}  # fmt: skip
SPECULAR_MATERIALS = ("metal_specular",)
"""Polished surfaces: the lidar gets a return only near normal incidence (radcal.sim.lidar)."""
MATERIAL_NAMES = tuple(MATERIALS)

# Radar clutter per metre-ish patch (m^2 per scatterer point; a surface's points carry
# sigma0 * area and fall with cos^2 of incidence through their normal).
WALL_SIGMA0 = 0.3  # about -5 dB: concrete/brick at 77 GHz near normal incidence
VEHICLE_SIGMA0 = 0.8
POLE_RCS_M2 = 1.0  # per 0.25 m of metal pole, omnidirectional
WHEEL_RCS_M2 = 3.0  # wheel arches and bumpers: bright points of a parked vehicle
BUSH_RCS_M2 = 0.02  # mean (exponential) of a vegetation scatterer
TRIPOD_RCS_M2 = 0.01


@dataclass
class Mesh:
    vertices: FloatArray  # (V, 3) scene frame
    triangles: NDArray[np.int32]  # (T, 3)
    material: NDArray[np.int32]  # (T,) index into MATERIAL_NAMES


@dataclass
class Scatterers:
    """Radar point scatterers (scene frame). normal zero means omnidirectional."""

    xyz: FloatArray  # (N, 3)
    rcs_m2: FloatArray  # (N,)
    normal: FloatArray  # (N, 3)
    phase_rad: FloatArray  # (N,)


@dataclass
class Scene:
    name: str
    meshes: list[Mesh]
    scatterers: Scatterers
    T_scene_target: FloatArray  # (K, 4, 4)
    trajectory: Trajectory
    circumradius_m: float
    centre_xy: FloatArray = field(default_factory=lambda: np.zeros(2))
    target_kind: ReflectorKind = "octahedral"  # radcal.reflector: the radar model's lobes follow it

    def combined_mesh(self) -> Mesh:
        verts, tris, mats = [], [], []
        offset = 0
        for m in self.meshes:
            verts.append(m.vertices)
            tris.append(m.triangles + offset)
            mats.append(m.material)
            offset += len(m.vertices)
        return Mesh(np.vstack(verts), np.vstack(tris).astype(np.int32), np.concatenate(mats).astype(np.int32))


# --- building blocks --------------------------------------------------------------------------


def _mesh(vertices: FloatArray, triangles: NDArray[np.int32], material: str | NDArray[np.int32]) -> Mesh:
    if isinstance(material, str):
        mat = np.full(len(triangles), MATERIAL_NAMES.index(material), dtype=np.int32)
    else:
        mat = np.asarray(material, dtype=np.int32)
    return Mesh(np.asarray(vertices, dtype=float), np.asarray(triangles, dtype=np.int32), mat)


def _transform_vertices(v: FloatArray, yaw: float, xyz: ArrayLike) -> FloatArray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return v @ R.T + np.asarray(xyz, dtype=float)


def _cylinder(radius: float, height: float, segments: int = 12) -> tuple[FloatArray, NDArray[np.int32]]:
    """A closed vertical cylinder from z = 0 to height, axis through the origin."""
    ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.zeros(segments)], np.c_[ring, np.full(segments, height)], [[0, 0, 0], [0, 0, height]]])
    tris = []
    for i in range(segments):
        j = (i + 1) % segments
        tris += [[i, j, segments + i], [j, segments + j, segments + i]]
        tris += [[2 * segments, j, i], [2 * segments + 1, segments + i, segments + j]]
    return v, np.asarray(tris, dtype=np.int32)


def _ellipsoid(radii: FloatArray, n_lat: int = 6, n_lon: int = 10) -> tuple[FloatArray, NDArray[np.int32]]:
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    v = [[0, 0, -1.0]]
    for la in lat:
        for lo in lon:
            v.append([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)])
    v.append([0, 0, 1.0])
    v = np.asarray(v) * np.asarray(radii)  # type: ignore[assignment]  # the vertex list as an array
    tris = []
    top = len(v) - 1
    for j in range(n_lon):
        tris.append([0, 1 + (j + 1) % n_lon, 1 + j])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            tris += [[a, b, c], [b, d, c]]
    base = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        tris.append([top, base + j, base + (j + 1) % n_lon])
    return v, np.asarray(tris, dtype=np.int32)  # type: ignore[return-value]  # v is the array (line above the loop)


def _surface_points(
    length: float, height: float, step: float, heights: FloatArray | None = None
) -> FloatArray:
    """Points (u, z) on a vertical strip of the given length, centred on u = 0."""
    u = np.arange(-length / 2 + step / 2, length / 2, step)
    z = np.arange(0.25, height, 0.5) if heights is None else heights
    uu, zz = np.meshgrid(u, z, indexing="ij")
    return np.stack([uu.ravel(), zz.ravel()], axis=1)


class _ScatterBuilder:
    def __init__(self) -> None:
        self.xyz: list[FloatArray] = []
        self.rcs: list[FloatArray] = []
        self.normal: list[FloatArray] = []

    def add(self, xyz: FloatArray, rcs: FloatArray | float, normal: FloatArray | None = None) -> None:
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        self.xyz.append(xyz)
        self.rcs.append(np.broadcast_to(np.asarray(rcs, dtype=float), (len(xyz),)).copy())
        self.normal.append(np.zeros_like(xyz) if normal is None else np.broadcast_to(normal, xyz.shape).copy())

    def build(self, rng: np.random.Generator) -> Scatterers:
        if not self.xyz:
            z = np.zeros((0, 3))
            return Scatterers(z, np.zeros(0), z.copy(), np.zeros(0))
        xyz = np.vstack(self.xyz)
        return Scatterers(
            xyz=xyz + rng.normal(0.0, 0.01, xyz.shape),  # sub-cell jitter: no grid-locked phases
            rcs_m2=np.concatenate(self.rcs),
            normal=np.vstack(self.normal),
            phase_rad=rng.uniform(0.0, 2.0 * np.pi, len(xyz)),
        )


def _add_wall(meshes: list[Mesh], sc: _ScatterBuilder, centre: FloatArray, yaw: float, length: float, height: float) -> None:
    thickness = 0.25
    v, t = box_mesh(np.array([-length / 2, -thickness / 2, 0.0]), np.array([length / 2, thickness / 2, height]))
    meshes.append(_mesh(_transform_vertices(v, yaw, [*centre, 0.0]), t, "wall"))
    uz = _surface_points(length, height, 0.25)
    # The face towards the scene centre carries the scatterers (the wall's local -y side faces in).
    local = np.c_[uz[:, 0], np.full(len(uz), -thickness / 2), uz[:, 1]]
    normal = _transform_vertices(np.array([[0.0, -1.0, 0.0]]), yaw, np.zeros(3))[0]
    sc.add(_transform_vertices(local, yaw, [*centre, 0.0]), WALL_SIGMA0 * 0.25 * 0.5, normal)


def _add_vehicle(meshes: list[Mesh], sc: _ScatterBuilder, centre: FloatArray, yaw: float) -> None:
    L, W, H = 4.5, 1.8, 1.5
    v, t = box_mesh(np.array([-L / 2, -W / 2, 0.25]), np.array([L / 2, W / 2, H]))
    meshes.append(_mesh(_transform_vertices(v, yaw, [*centre, 0.0]), t, "vehicle"))
    heights = np.array([0.4, 0.8, 1.2])
    for length, offset, n_local in ((L, W / 2, (0, 1)), (L, -W / 2, (0, -1)), (W, L / 2, (1, 0)), (W, -L / 2, (-1, 0))):
        uz = _surface_points(length, H, 0.3, heights)
        if n_local[0] == 0:
            local = np.c_[uz[:, 0], np.full(len(uz), offset), uz[:, 1]]
        else:
            local = np.c_[np.full(len(uz), offset), uz[:, 0], uz[:, 1]]
        normal = _transform_vertices(np.array([[n_local[0], n_local[1], 0.0]], dtype=float), yaw, np.zeros(3))[0]
        sc.add(_transform_vertices(local, yaw, [*centre, 0.0]), VEHICLE_SIGMA0 * 0.3 * 0.4, normal)
    wheels = np.array([[sx * 1.4, sy * W / 2, 0.35] for sx in (1, -1) for sy in (1, -1)])
    sc.add(_transform_vertices(wheels, yaw, [*centre, 0.0]), WHEEL_RCS_M2)


def _add_pole(meshes: list[Mesh], sc: _ScatterBuilder, xy: FloatArray, radius: float, height: float) -> None:
    v, t = _cylinder(radius, height)
    meshes.append(_mesh(v + [*xy, 0.0], t, "pole"))
    z = np.arange(0.125, height, 0.25)
    sc.add(np.c_[np.full(len(z), xy[0]), np.full(len(z), xy[1]), z], POLE_RCS_M2)


def _add_bush(meshes: list[Mesh], sc: _ScatterBuilder, xy: FloatArray, radii: FloatArray, rng: np.random.Generator) -> None:
    v, t = _ellipsoid(radii)
    centre = np.array([*xy, radii[2]])
    meshes.append(_mesh(v + centre, t, "bush"))
    n = 25
    inside = rng.uniform(-1.0, 1.0, (4 * n, 3))
    inside = inside[np.linalg.norm(inside, axis=1) < 1.0][:n] * radii + centre
    sc.add(inside, rng.exponential(BUSH_RCS_M2, len(inside)))


def _rod(p0: FloatArray, p1: FloatArray, radius: float, segments: int = 6) -> tuple[FloatArray, NDArray[np.int32]]:
    """An open prism of the given radius from point p0 to point p1 (a tripod leg)."""
    axis = np.asarray(p1, float) - np.asarray(p0, float)
    u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 * np.linalg.norm(axis) else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis / np.linalg.norm(axis), u)
    ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)
    v = np.vstack([ring + p0, ring + p1])
    tris = [[i, (i + 1) % segments, segments + i] for i in range(segments)]
    tris += [[(i + 1) % segments, segments + (i + 1) % segments, segments + i] for i in range(segments)]
    return v, np.asarray(tris, dtype=np.int32)


def _add_target(
    meshes: list[Mesh], sc: _ScatterBuilder, T_scene_target: FloatArray, circumradius_m: float, foam: bool,
    build: TargetBuildSpec | None = None,
) -> None:
    spec = build or TargetBuildSpec()
    b = TARGET_BUILDS[spec.build]
    v, t, part = build_mesh(circumradius_m, b, foam)
    vs = v @ T_scene_target[:3, :3].T + T_scene_target[:3, 3]
    metal = MATERIAL_NAMES.index("metal_specular" if spec.specular_plates else "metal")
    mats = np.where(part == 0, metal, MATERIAL_NAMES.index("foam"))
    meshes.append(_mesh(vs, t, mats.astype(np.int32)))
    # Stand: a 3 cm mast (a `post` stand: 8 cm) from the ground (or a tripod's hub) to just under the reflector, weakly radar-reflective.
    # (a trihedral's mast reaches its lowest corner's height, under the apex)
    top = T_scene_target[2, 3] - circumradius_m if b.kind == "octahedral" else float(vs[:, 2].min())
    x, y = T_scene_target[0, 3], T_scene_target[1, 3]
    if top > 0.05:
        hub = 0.5 * top if b.stand == "tripod" else 0.0
        mv, mt = _cylinder(0.04, top - hub, segments=8) if b.stand == "post" else _cylinder(0.015, top - hub, segments=6)
        meshes.append(_mesh(mv + [x, y, hub], mt, "tripod"))
        z = np.arange(0.15, top, 0.3)
        sc.add(np.c_[np.full(len(z), x), np.full(len(z), y), z], TRIPOD_RCS_M2)
        if b.stand == "tripod":  # three legs from the hub to the ground, 0.4 m out, turned with the target
            yaw = np.arctan2(T_scene_target[1, 0], T_scene_target[0, 0])
            for k in range(3):
                a = yaw + 2.0 * np.pi * k / 3.0
                lv, lt = _rod(np.array([x, y, hub]), np.array([x + 0.4 * np.cos(a), y + 0.4 * np.sin(a), 0.0]), 0.012)
                meshes.append(_mesh(lv, lt, "tripod"))


# --- the scene --------------------------------------------------------------------------------


def _place_targets(cfg: SimConfig, rng: np.random.Generator) -> FloatArray:
    s = cfg.scene
    lo, hi = s.target_height_m
    xyz: list[FloatArray] = []
    for _k in range(s.targets):
        for _ in range(1000):
            r = s.target_spread_m * np.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * np.pi)
            p = np.array([r * np.cos(a), r * np.sin(a)])
            if all(np.linalg.norm(p - q[:2]) > 2.5 for q in xyz):
                break
        # Heights spread evenly over the range (then shuffled), so every scene has low and high targets.
        xyz.append(np.array([p[0], p[1], 0.0]))
    heights = lo + (hi - lo) * (np.arange(s.targets) + rng.uniform(0.2, 0.8, s.targets)) / s.targets
    rng.shuffle(heights)
    return np.array([[q[0], q[1], h] for q, h in zip(xyz, heights)])


def _place_stops(cfg: SimConfig, targets_xyz: FloatArray, obstacles: list[tuple[FloatArray, float]], rng: np.random.Generator) -> FloatArray:
    """(P, 3) stop poses (x, y, yaw), ordered as a nearest-neighbour tour."""
    s = cfg.scene
    rmin, rmax = s.target_range_m
    radius = min(rmax, s.extent_m - 3.0)
    stops: list[FloatArray] = []
    for _ in range(20000):
        if len(stops) == s.stops:
            break
        r = radius * rng.uniform()  # uniform in distance, not area: near stops as common as far ones
        a = rng.uniform(0, 2 * np.pi)
        p = np.array([r * np.cos(a), r * np.sin(a)])
        d = np.linalg.norm(targets_xyz[:, :2] - p, axis=1)
        if d.min() < rmin or d.max() > rmax:
            continue
        if any(np.linalg.norm(p - c) < rad + 1.5 for c, rad in obstacles):
            continue
        if any(np.linalg.norm(p - q[:2]) < 1.0 for q in stops):
            continue
        stops.append(np.array([p[0], p[1], rng.uniform(-np.pi, np.pi)]))
    if not stops:
        from radcal.errors import ConfigError

        raise ConfigError("no stop satisfies the target range limits; widen scene.target_range_m or extent_m")
    order = [0]
    left = list(range(1, len(stops)))
    while left:
        last = stops[order[-1]][:2]
        j = min(left, key=lambda i: np.linalg.norm(stops[i][:2] - last))
        order.append(j)
        left.remove(j)
    return np.array([stops[i] for i in order])


def _random_ring(rng: np.random.Generator, r_lo: float, r_hi: float) -> FloatArray:
    r = rng.uniform(r_lo, r_hi)
    a = rng.uniform(0, 2 * np.pi)
    return np.array([r * np.cos(a), r * np.sin(a)])


def _target_yaw(xyz: FloatArray, kind: ReflectorKind, rng: np.random.Generator) -> float:
    """Any yaw for an octahedral reflector (it answers from all sides); a trihedral is turned to
    face the yard's centre, where the rig stops, within 30 deg (its one lobe is 40 deg wide)."""
    if kind == "octahedral":
        return float(rng.uniform(-np.pi, np.pi))
    return float(np.arctan2(-xyz[1], -xyz[0]) + rng.uniform(-np.radians(30), np.radians(30)))


def build_scene(cfg: SimConfig, name: str, rng: np.random.Generator) -> Scene:
    """A random yard after cfg.scene: targets near the centre, clutter around, walls at the edge."""
    s = cfg.scene
    meshes: list[Mesh] = []
    sc = _ScatterBuilder()
    half = s.extent_m + 40.0
    gv = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
    meshes.append(_mesh(gv, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), "ground"))

    targets_xyz = _place_targets(cfg, rng)
    kind = TARGET_BUILDS[cfg.targets.build].kind
    T_targets = np.stack([target_transform(p, _target_yaw(p, kind, rng), kind) for p in targets_xyz])
    for T in T_targets:
        _add_target(meshes, sc, T, s.circumradius_m, s.foam, cfg.targets)

    obstacles: list[tuple[FloatArray, float]] = []
    inner = s.target_spread_m + 3.0
    for _ in range(s.walls):
        a = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.85, 1.0) * s.extent_m
        centre = np.array([r * np.cos(a), r * np.sin(a)])
        _add_wall(meshes, sc, centre, a - np.pi / 2 + rng.uniform(-0.2, 0.2), rng.uniform(10, 25), rng.uniform(2.5, 4.0))
    for _ in range(s.vehicles):
        xy = _random_ring(rng, inner + 1.0, max(inner + 2.0, s.extent_m - 4.0))
        _add_vehicle(meshes, sc, xy, rng.uniform(-np.pi, np.pi))
        obstacles.append((xy, 2.5))
    for _ in range(s.poles):
        xy = _random_ring(rng, inner, s.extent_m)
        _add_pole(meshes, sc, xy, rng.uniform(0.05, 0.12), rng.uniform(3.0, 6.0))
        obstacles.append((xy, 0.2))
    for _ in range(s.bushes):
        xy = _random_ring(rng, inner - 1.0, s.extent_m)
        radii = np.array([rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0), rng.uniform(0.3, 0.8)])
        _add_bush(meshes, sc, xy, radii, rng)
        obstacles.append((xy, float(radii[:2].max())))
    for T in T_targets:
        obstacles.append((T[:2, 3], 0.5))
    # Radar-only texture of a real yard (no mesh: too small for the lidar to matter).
    n = s.ground_scatterers
    r = s.extent_m * np.sqrt(rng.uniform(size=n))  # type: ignore[assignment]  # r, a reused for the ground scatterers
    a = rng.uniform(0, 2 * np.pi, n)  # type: ignore[assignment]  # (arrays now)
    sc.add(np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(0.0, 0.3, n)], rng.exponential(s.ground_scatterer_rcs_m2, n))

    stop_poses = _place_stops(cfg, targets_xyz, obstacles, rng)
    trajectory = make_trajectory(cfg, stop_poses, rng)
    return Scene(name, meshes, sc.build(rng), T_targets, trajectory, s.circumradius_m, target_kind=kind)
