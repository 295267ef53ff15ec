"""Ouster OS1-128 lidar: ray casting with Open3D, per-column timing, range noise, dropouts, intensity.

Beam directions follow Ouster's XYZ look-up (firmware 2.x manual): column j of W is fired at
encoder angle theta_j = 2 pi (1 - j / W); beam i has altitude phi_i and azimuth offset
-beam_azimuth_angles[i]; the unit direction is (cos(theta + az) cos phi, sin(theta + az) cos phi,
sin phi) in the lidar frame. The beam-origin offset (15.8 mm) is neglected. Column j is measured
at t0 + j * period / W: the lidar is posed at that instant, so a frame taken while the robot
moves is distorted exactly as a real one is (points stay in the frame of their own column time).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from radcal.sim.presets import LidarModelSpec
from radcal.sim.scene import MATERIALS, Scene
from radcal.types import LidarFrame

FloatArray = NDArray[np.float64]

# Source: /work/shared/realdata/ouster_OS-1-128_v2.3.0_1024x10.json (a real OS1-128, firmware
# 2.3.0, from ouster-lidar/ouster-sdk tests/pcaps, BSD-3-Clause): beam_altitude_angles and
# beam_azimuth_angles, degrees, beam 0 first.
OS1_128_BEAM_ALTITUDE_DEG = (
    20.95, 20.67, 20.36, 20.03, 19.73, 19.41, 19.11, 18.76, 18.47, 18.14, 17.82, 17.5, 17.19, 16.86,
    16.53, 16.2, 15.89, 15.56, 15.23, 14.9, 14.57, 14.23, 13.9, 13.57, 13.25, 12.91, 12.57, 12.22,
    11.9, 11.55, 11.2, 10.87, 10.54, 10.18, 9.84, 9.51, 9.15, 8.81, 8.47, 8.11, 7.78, 7.43, 7.08,
    6.74, 6.39, 6.04, 5.7, 5.34, 4.98, 4.64, 4.29, 3.93, 3.58, 3.24, 2.88, 2.53, 2.17, 1.82, 1.47,
    1.12, 0.78, 0.41, 0.07, -0.28, -0.64, -0.99, -1.35, -1.7, -2.07, -2.4, -2.75, -3.11, -3.46,
    -3.81, -4.15, -4.5, -4.86, -5.22, -5.57, -5.9, -6.27, -6.61, -6.97, -7.3, -7.67, -8.01, -8.35,
    -8.69, -9.05, -9.38, -9.71, -10.07, -10.42, -10.76, -11.09, -11.43, -11.78, -12.12, -12.46,
    -12.78, -13.15, -13.46, -13.8, -14.12, -14.48, -14.79, -15.11, -15.46, -15.79, -16.12, -16.45,
    -16.76, -17.11, -17.44, -17.74, -18.06, -18.39, -18.72, -19.02, -19.32, -19.67, -19.99,
    -20.27, -20.57, -20.92, -21.22, -21.54, -21.82,
)  # fmt: skip
OS1_128_BEAM_AZIMUTH_DEG = (4.21, 1.41, -1.40, -4.21) * 32
"""The 128 azimuth offsets of the same file repeat (4.21, 1.41, -1.40, -4.21) to within 0.03 deg."""


class LidarSimulator:
    """Casts OS1 frames into one scene. Build once per scene (the ray-casting BVH is the cost)."""

    def __init__(self, scene: Scene, spec: LidarModelSpec) -> None:
        import open3d as o3d

        self.spec = spec
        mesh = scene.combined_mesh()
        self._material = mesh.material
        self._reflectivity = np.array(list(MATERIALS.values()))[mesh.material]
        self._rc = o3d.t.geometry.RaycastingScene()
        tmesh = o3d.t.geometry.TriangleMesh()
        tmesh.vertex.positions = o3d.core.Tensor(mesh.vertices.astype(np.float32))  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
        tmesh.triangle.indices = o3d.core.Tensor(mesh.triangles.astype(np.int32))  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
        self._rc.add_triangles(tmesh)
        self._o3d = o3d
        beams = np.arange(0, 128, spec.beam_stride)
        alt = np.radians(np.asarray(OS1_128_BEAM_ALTITUDE_DEG)[beams])
        az_off = -np.radians(np.asarray(OS1_128_BEAM_AZIMUTH_DEG)[beams])
        W = spec.columns
        theta = 2.0 * np.pi * (1.0 - np.arange(W) / W)
        ang = theta[:, None] + az_off[None, :]  # (W, B)
        self.directions = np.stack(
            [np.cos(ang) * np.cos(alt), np.sin(ang) * np.cos(alt), np.broadcast_to(np.sin(alt), ang.shape)], axis=-1
        )  # (W, B, 3) in the lidar frame
        self.beams = beams
        self.column_time_s = np.arange(W) * spec.frame_period_s / W

    def cast(self, origins: FloatArray, directions: FloatArray) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
        """Ray cast (N, 3) origins and unit directions: (t_hit, triangle id, normals)."""
        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        ans = self._rc.cast_rays(self._o3d.core.Tensor(rays))  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
        return (
            ans["t_hit"].numpy().astype(np.float64),
            ans["primitive_ids"].numpy().astype(np.int64),
            ans["primitive_normals"].numpy().astype(np.float64),
        )

    def distance_to_surfaces(self, points_scene: FloatArray) -> FloatArray:
        """Unsigned distance (N,) from scene points to the nearest mesh surface (for tests)."""
        q = self._o3d.core.Tensor(np.asarray(points_scene, dtype=np.float32))  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
        return self._rc.compute_distance(q).numpy().astype(np.float64)

    def frame(self, T_scene_lidar_columns: FloatArray, timestamp_us: int, rng: np.random.Generator) -> LidarFrame:
        """One frame given the lidar pose at every column's time, (W, 4, 4)."""
        spec = self.spec
        R = T_scene_lidar_columns[:, :3, :3]
        dirs_scene = np.matmul(self.directions, R.transpose(0, 2, 1))  # (W, B, 3): batched BLAS, not einsum
        W, B = self.directions.shape[:2]
        origins = np.broadcast_to(T_scene_lidar_columns[:, None, :3, 3], (W, B, 3))
        t_hit, prim, normal = self.cast(origins.reshape(-1, 3), dirs_scene.reshape(-1, 3))
        hit = np.isfinite(t_hit) & (t_hit >= spec.min_range_m) & (t_hit <= spec.max_range_m)
        idx = np.flatnonzero(hit)
        r = t_hit[idx]
        d_scene = dirs_scene.reshape(-1, 3)[idx]
        cos_inc = np.abs((d_scene * normal[idx]).sum(axis=1))
        refl = self._reflectivity[prim[idx]]
        # Return strength 0..1: Lambertian reflectivity * cos(incidence) / range^2, saturating near.
        strength = np.clip(refl * cos_inc * (10.0 / np.maximum(r, 1.0)) ** 2, 0.0, 1.0)
        weak = 1.0 - np.sqrt(strength)
        keep = rng.uniform(size=len(idx)) >= spec.dropout + spec.weak_dropout * weak
        noise_sd = spec.range_noise_m + (spec.range_noise_weak_m - spec.range_noise_m) * weak
        r_meas = r + rng.normal(0.0, 1.0, len(idx)) * noise_sd
        idx, r_meas, strength = idx[keep], r_meas[keep], strength[keep]
        xyz = self.directions.reshape(-1, 3)[idx] * r_meas[:, None]
        intensity = np.round(strength * 2000.0 * (1.0 + 0.05 * rng.normal(size=len(idx))))
        column = idx // B
        return LidarFrame(
            timestamp_us=int(timestamp_us),
            xyz=xyz,
            intensity=np.clip(intensity, 0.0, None),
            ring=self.beams[idx % B].astype(np.int64),
            time_s=self.column_time_s[column],
        )
