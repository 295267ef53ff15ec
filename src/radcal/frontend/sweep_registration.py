"""Registration of one stop's sweep to another: downsampling, ground split, FPFH + RANSAC, ICP.

The pieces radcal.frontend.registration assembles into a scene map (see its docstring for the
whole method and for why one thread is the default).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from radcal.config import MapConfig
from radcal.errors import MissingDependencyError
from radcal.types import PairRegistration

log = logging.getLogger("radcal.frontend.registration")  # why: the CLI prints the logger name; keep it as before the split

FloatArray = NDArray[np.float64]


def load_open3d():
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - open3d is a core dependency
        raise MissingDependencyError("scene maps need open3d: pip install open3d-cpu (Linux x86_64) or open3d") from None
    return o3d


@contextmanager
def open3d_threads(num_threads: int) -> Iterator[None]:
    """Limit Open3D to `num_threads` CPU threads while inside (process-wide; restored after).

    Open3D >= 0.20 runs on TBB, which ignores OMP_NUM_THREADS; set_max_threads is its limit.
    Older Open3D (OpenMP) has no such call: there OMP_NUM_THREADS=1 at start-up does the same.
    """
    utility = load_open3d().utility
    if not hasattr(utility, "set_max_threads"):
        if num_threads == 1:
            log.info("this Open3D has no set_max_threads: set OMP_NUM_THREADS=1 for bit-reproducible maps")
        yield
        return
    previous = utility.get_max_threads()
    utility.set_max_threads(num_threads)
    try:
        yield
    finally:
        utility.set_max_threads(previous)


@dataclass
class PreparedSweep:
    """One stop's sweep, downsampled: `fine` for ICP and the map, `coarse` + `fpfh` for RANSAC."""

    stop_index: int
    fine: object  # open3d.geometry.PointCloud with normals
    coarse: object  # open3d.geometry.PointCloud with normals
    fpfh: object  # open3d.pipelines.registration.Feature
    fine_xyz: FloatArray  # (N, 3) the fine points
    objects: object = None  # open3d.geometry.PointCloud: the fine points off the ground (overlap score)
    _gicp: tuple | None = None  # small_gicp (PointCloud with covariances, KdTree), built once

    def gicp(self, num_threads: int = 1) -> tuple:
        if self._gicp is None:
            import small_gicp

            cloud = small_gicp.PointCloud(self.fine_xyz)
            tree = small_gicp.KdTree(cloud, num_threads=num_threads)
            small_gicp.estimate_covariances(cloud, tree, num_neighbors=20, num_threads=num_threads)
            self._gicp = (cloud, tree)
        return self._gicp


def crop_range(xyz: FloatArray, min_range_m: float, max_range_m: float) -> FloatArray:
    r = np.linalg.norm(xyz, axis=1)
    keep = (r >= min_range_m) & (r <= max_range_m) & np.all(np.isfinite(xyz), axis=1)
    return xyz[keep]


def split_ground(pcd, distance_m: float, seed: int = 0):
    """(ground, rest) of an Open3D cloud: the dominant plane below the sensor (RANSAC), and the rest.

    Ground is what a spinning lidar sees as concentric rings; rings match themselves under any
    turn about the sensor, so a fitness counted on them rewards wrong poses. The plane is only
    taken as ground when it lies below the sensor and is roughly level.
    """
    o3d = load_open3d()
    if len(pcd.points) < 50:
        return pcd.select_by_index([]), pcd
    o3d.utility.random.seed(seed)
    plane, inliers = pcd.segment_plane(distance_m, 3, 500)
    a, b, c, d = plane
    level = abs(c) / np.linalg.norm([a, b, c]) > 0.9
    below = d / c > 0 if c != 0 else False  # the sensor (origin) lies above the plane
    if not (level and below) or len(inliers) < 0.1 * len(pcd.points):
        return pcd.select_by_index([]), pcd
    return pcd.select_by_index(inliers), pcd.select_by_index(inliers, invert=True)


def prepare_sweep(stop_index: int, xyz: FloatArray, config: MapConfig) -> PreparedSweep:
    """Downsample a sweep, split off the ground, and build what registration needs.

    `fine` (for ICP and the map) holds the non-ground points plus the ground within
    ground_range_m (the near ground carries z, roll and pitch; far ground is only rings);
    `objects` (non-ground only) scores overlap; `coarse` + `fpfh` (non-ground) feed RANSAC.
    """
    o3d = load_open3d()
    pts = crop_range(np.asarray(xyz, dtype=np.float64), config.min_range_m, config.max_range_m)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    down = pcd.voxel_down_sample(config.icp_voxel_m)
    ground, objects = split_ground(down, config.ground_distance_m, seed=stop_index)
    g = np.asarray(ground.points)
    near_ground = g[np.linalg.norm(g[:, :2], axis=1) <= config.ground_range_m]
    fine_xyz = np.concatenate([np.asarray(objects.points), near_ground])
    fine = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fine_xyz))
    fine.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * config.icp_voxel_m, max_nn=30))
    objects.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * config.icp_voxel_m, max_nn=30))
    coarse = objects.voxel_down_sample(config.voxel_size_m)
    coarse.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * config.voxel_size_m, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        coarse, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * config.voxel_size_m, max_nn=100)
    )
    return PreparedSweep(stop_index, fine, coarse, fpfh, fine_xyz, objects)


def global_registration(source: PreparedSweep, target: PreparedSweep, config: MapConfig, seed: int = 0) -> FloatArray:
    """T_target_source from FPFH correspondences and RANSAC (Open3D), before refinement."""
    o3d = load_open3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    dist = 1.5 * config.voxel_size_m
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):  # it prints to stdout
        result = reg.registration_ransac_based_on_feature_matching(
            source.coarse,
            target.coarse,
            source.fpfh,
            target.fpfh,
            True,  # mutual filter
            dist,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(config.ransac_max_iterations, 0.999),
        )
    return np.asarray(result.transformation)


def refine(
    source: PreparedSweep, target: PreparedSweep, init_T_target_source: FloatArray, config: MapConfig
) -> tuple[FloatArray, float, float]:
    """ICP refinement of T_target_source; returns it with Open3D's fitness and inlier RMSE.

    Backend MapConfig.icp_backend: small_gicp GICP by default (more accurate than Open3D's
    point-to-plane in about the same time; docs/method.md), Open3D selectable as the reference.
    """
    o3d = load_open3d()
    max_dist = config.icp_max_correspondence_m
    init = np.asarray(init_T_target_source, dtype=np.float64)
    if config.icp_backend == "small_gicp":
        import small_gicp

        T = init
        target_cloud, target_tree = target.gicp(config.num_threads)
        source_cloud, _ = source.gicp(config.num_threads)
        # Coarse-to-fine correspondence distance: a wide first pass pulls in from a rough guess,
        # the tight second pass keeps outliers (other objects, ground far off) from biasing.
        for dist, iterations in ((4 * max_dist, 10), (max_dist, config.icp_max_iterations)):
            res = small_gicp.align(
                target_cloud,
                source_cloud,
                target_tree,
                init_T_target_source=T,
                registration_type="GICP",
                max_correspondence_distance=dist,
                num_threads=config.num_threads,
                max_iterations=iterations,
            )
            T = np.asarray(res.T_target_source)
    else:
        reg = o3d.pipelines.registration
        T = init
        for dist, iterations in ((4 * max_dist, 10), (max_dist, config.icp_max_iterations)):
            res = reg.registration_icp(
                source.fine,
                target.fine,
                dist,
                T,
                reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=iterations),
            )
            T = np.asarray(res.transformation)
    return (T, *overlap(source, target, T, max_dist))


def overlap(source: PreparedSweep, target: PreparedSweep, T_target_source: FloatArray, max_dist: float) -> tuple[float, float]:
    """(fitness, inlier RMSE) of the non-ground points: the ground's rings would flatter wrong poses."""
    o3d = load_open3d()
    ev = o3d.pipelines.registration.evaluate_registration(source.objects, target.objects, max_dist, T_target_source)
    return float(ev.fitness), float(ev.inlier_rmse)


def register_pair(
    source: PreparedSweep,
    target: PreparedSweep,
    config: MapConfig,
    guesses: Sequence[tuple[str, FloatArray]] = (),
) -> PairRegistration:
    """FPFH+RANSAC then ICP; when that does not pass, the given guesses (each refined by ICP) too.

    The best candidate wins by overlap (fitness, then RMSE). FPFH comes first because it is
    cheap (0.1 s) and right on every paper-preset pair measured; the guesses are for sweeps
    too sparse or too far apart for the features.
    """
    init = global_registration(source, target, config, seed=source.stop_index * 1000 + target.stop_index)
    T, fit, rmse = refine(source, target, init, config)
    candidates = [PairRegistration(source.stop_index, target.stop_index, T, fit, rmse, "fpfh")]
    if not accepted(candidates[0], config):
        for how, guess in guesses:
            T, fit, rmse = refine(source, target, guess, config)
            candidates.append(PairRegistration(source.stop_index, target.stop_index, T, fit, rmse, how))
    return max(candidates, key=lambda c: (round(c.fitness, 3), -c.rmse_m))


def accepted(pair: PairRegistration, config: MapConfig) -> bool:
    return pair.fitness >= config.min_fitness and pair.rmse_m <= config.max_rmse_m
