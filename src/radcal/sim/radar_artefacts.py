"""What real Navtech scans have and the default simulated scan lacks (issue 16, radar side), each
off by default (RadarModelSpec.artefacts):

- occlusion: walls and vehicles block the radar (the ray from the radar to a scatterer or
  target crosses one of their meshes: its power loses `occlusion_loss_db`); foam, bushes,
  poles and tripods do not (radar sees through foam, thin things block little of the beam);
- a heavier noise tail: the receiver noise power times a log-normal texture of std
  `noise_texture_db` (a compound, non-Gaussian model of noise and weak clutter texture), smooth
  over a few rows and bins so the noise keeps its correlation;
- interference stripes: another radar's chirp crossing ours raises the whole row's floor;
  a Poisson number of rows per scan (`interference_rows_per_scan`) get extra noise power
  `interference_level_db` over the receiver noise over the full range (Oxford rows 200, 300:
  6-8 dB over the floor out to 165 m);
- saturation: the receiver compresses power towards `saturation_db` (dB of counts): P_sat
  (1 - exp(-P / P_sat)), which flattens the strong returns near the sensor.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from radcal.sim.presets import RadarArtefactsSpec
    from radcal.sim.scene import Scene

FloatArray = NDArray[np.float64]
BLOCKING_MATERIALS = ("wall", "vehicle")


class RadarOcclusion:
    """Line of sight from the radar through the scene's walls and vehicles (Open3D ray casting)."""

    def __init__(self, scene: Scene) -> None:
        import open3d as o3d

        from radcal.sim.scene import MATERIAL_NAMES

        blocking = [MATERIAL_NAMES.index(m) for m in BLOCKING_MATERIALS]
        verts, tris = [], []
        offset = 0
        for m in scene.meshes:
            keep = np.isin(m.material, blocking)  # the reflector, foam, bushes, poles: see-through
            if not keep.any():
                continue
            verts.append(m.vertices)
            tris.append(m.triangles[keep] + offset)
            offset += len(m.vertices)
        self._rc = None
        if verts:
            self._rc = o3d.t.geometry.RaycastingScene()
            self._rc.add_triangles(o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
                                   o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)))  # type: ignore[call-overload]  # fmt: skip

    def visible(self, origin: FloatArray, xyz: FloatArray, margin_m: float = 0.15) -> NDArray[np.bool_]:
        """(N,) True where nothing blocking lies between origin (3,) and the points (N, 3)."""
        xyz = np.asarray(xyz, dtype=float)
        if self._rc is None or len(xyz) == 0:
            return np.ones(len(xyz), dtype=bool)
        import open3d as o3d

        d = xyz - origin
        dist = np.linalg.norm(d, axis=1)
        rays = np.concatenate([np.broadcast_to(origin, d.shape), d / np.maximum(dist, 1e-9)[:, None]], 1)
        t_hit = self._rc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
        return ~(t_hit < dist - margin_m)  # a scatterer on a wall's face is not behind it


def textured_noise_power(mean_power: float, shape: tuple[int, int], texture_db: float, rng: np.random.Generator) -> NDArray[np.float32]:
    """(A, B) noise power map: mean_power times a log-normal texture of std texture_db (dB),
    smooth over about 3 rows and 9 bins, median 1 (the median noise stays where it was fitted;
    the tail grows)."""
    from scipy.ndimage import uniform_filter

    g = uniform_filter(rng.standard_normal(shape).astype(np.float32), size=(3, 9), mode="wrap")
    g /= g.std()
    return np.float32(mean_power) * np.power(np.float32(10.0), np.float32(texture_db / 10.0) * g)


def interference(power: NDArray[np.float32], spec_noise_counts: float, art: RadarArtefactsSpec,
                 rng: np.random.Generator) -> NDArray[np.float32]:  # fmt: skip
    """Add interference stripes to a few rows of the power scan (in place; returns it)."""
    n = int(rng.poisson(art.interference_rows_per_scan))
    if n == 0:
        return power
    rows = rng.choice(power.shape[0], size=min(n, power.shape[0]), replace=False)
    level = spec_noise_counts * 10.0 ** (art.interference_level_db / 10.0)
    burst = rng.exponential(level, size=(len(rows), power.shape[1]))
    power[rows] += burst.astype(np.float32)
    return power


def saturate(power: NDArray[np.float32], saturation_db: float) -> NDArray[np.float32]:
    """Soft receiver compression towards saturation_db (dB of counts)."""
    p_sat = np.float32(10.0 ** (saturation_db / 10.0))
    return p_sat * -np.expm1(-power / p_sat)
