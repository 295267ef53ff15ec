"""Scene maps: every stop's lidar sweep of one scene registered into one dense map.

Per stop: voxel-downsample early (a full OS1-128 sweep is 262k points; the map needs far fewer),
FPFH features on a coarse copy for global registration (RANSAC, Open3D), ICP refinement on a
finer copy, then an Open3D pose graph over every pair of stops that overlap. The scene frame is
the frame of the first registered stop's lidar. Robot odometry is not given, so between
consecutive stops the global (FPFH) answer competes, after ICP, with two cheap guesses that are
right whenever the robot moved little: no motion, and the previous stop-to-stop motion.

Reproducibility: with MapConfig.num_threads = 1 (the default) the same sweeps give the same map
bit for bit, run after run. With more threads they do not, even seeded: Open3D's RANSAC (FPFH
matching and segment_plane) splits its iterations over TBB threads and stops early on whichever
thread converges first, and Open3D's and small_gicp's parallel sums (ICP, fitness, information
matrices) add in an order the scheduler decides; measured on the quick preset, two runs then
differ by up to 6e-6 in the stop poses, which the target fit downstream turns into 2-4 mm.
What one thread costs depends on whether a core is free (2-core AMD EPYC, 2026-12-13, runs
interleaved): quick preset map stage 0.94 s vs 1.4 s on two threads (load 2.4); paper preset,
5 full sweeps prepared and 4 pairs registered, 0.65 + 0.66 s vs 0.42 + 0.42 s (load 2, one
core free) but 1.4 + 1.1 s vs 1.3 + 1.8 s under load 3.3; the paper preset's whole map stage
57 s vs 74 s under load 2-3 (BENCHMARKS.md: 36 s on two threads, idle). Reproducible wins
the default; num_threads: 2 buys up to 1.5x on an idle machine.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from radcal.config import MapConfig
from radcal.errors import MissingDependencyError
from radcal.geometry import invert_transform, transform_points
from radcal.types import PairRegistration, SceneMap  # noqa: F401  (defined in radcal.types since issue 21)

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


def _o3d():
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
    utility = _o3d().utility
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
    o3d = _o3d()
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
    o3d = _o3d()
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
    o3d = _o3d()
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

    Backends (MapConfig.icp_backend), measured from the same FPFH starts on 12 consecutive stop
    pairs of the paper preset (benchmarks/bench_frontend.py --icp-compare 12): small_gicp GICP
    2.1 mm / 0.0055 deg median error, Open3D point-to-plane 3.0 mm / 0.0128 deg, no failure
    either way, about the same time (0.5-0.6 s per pair on a loaded 2-core machine). GICP's
    per-point covariances use the walls' and vehicles' local shape better, so it is the
    default; Open3D stays selectable as the reference.
    """
    o3d = _o3d()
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
    o3d = _o3d()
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
    if not _accept(candidates[0], config):
        for how, guess in guesses:
            T, fit, rmse = refine(source, target, guess, config)
            candidates.append(PairRegistration(source.stop_index, target.stop_index, T, fit, rmse, how))
    return max(candidates, key=lambda c: (round(c.fitness, 3), -c.rmse_m))


def _accept(pair: PairRegistration, config: MapConfig) -> bool:
    return pair.fitness >= config.min_fitness and pair.rmse_m <= config.max_rmse_m


def _information(source: PreparedSweep, target: PreparedSweep, T: FloatArray, config: MapConfig) -> FloatArray:
    o3d = _o3d()
    return np.asarray(
        o3d.pipelines.registration.get_information_matrix_from_point_clouds(
            source.fine, target.fine, config.icp_max_correspondence_m, T
        )
    )


def optimise_pose_graph(
    poses: dict[int, FloatArray],
    edges: Sequence[PairRegistration],
    infos: Sequence[FloatArray],
    config: MapConfig,
) -> dict[int, FloatArray]:
    """Open3D pose graph (Levenberg-Marquardt) over the stops; node 0 of `poses` is held fixed."""
    o3d = _o3d()
    reg = o3d.pipelines.registration
    order = list(poses)
    node = {s: i for i, s in enumerate(order)}
    graph = reg.PoseGraph()
    for s in order:
        graph.nodes.append(reg.PoseGraphNode(poses[s]))
    for e, info in zip(edges, infos):
        uncertain = abs(node[e.source] - node[e.target]) != 1
        graph.edges.append(reg.PoseGraphEdge(node[e.source], node[e.target], e.T_target_source, info, uncertain=uncertain))
    option = reg.GlobalOptimizationOption(
        max_correspondence_distance=config.icp_max_correspondence_m,
        edge_prune_threshold=0.25,
        preference_loop_closure=1.0,
        reference_node=0,
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option)
    return {s: np.asarray(graph.nodes[node[s]].pose) for s in order}


def build_scene_map(
    scene: str,
    stop_indices: Sequence[int],
    load_sweep: Callable[[int], FloatArray],
    config: MapConfig,
    progress: Callable[[str], None] | None = None,
) -> SceneMap:
    """Register the sweeps of one scene's stops into one map (see the module docstring).

    `load_sweep(stop_index)` returns that stop's lidar points (N, 3) in its lidar frame; sweeps are
    loaded one at a time and only their downsampled copies are kept. Open3D runs on
    config.num_threads threads (one, the default, makes the map reproducible: module docstring).
    """
    with open3d_threads(config.num_threads):
        return _build_scene_map(scene, stop_indices, load_sweep, config, progress)


def _build_scene_map(
    scene: str,
    stop_indices: Sequence[int],
    load_sweep: Callable[[int], FloatArray],
    config: MapConfig,
    progress: Callable[[str], None] | None,
) -> SceneMap:
    sweeps: dict[int, PreparedSweep] = {}
    for s in stop_indices:
        sweeps[s] = prepare_sweep(s, load_sweep(s), config)
        if progress:
            progress(f"{scene}: prepared stop {s}")
    dropped: list[str] = []
    poses: dict[int, FloatArray] = {}
    edges: list[PairRegistration] = []
    previous_motion = np.eye(4)
    for s in stop_indices:
        if len(sweeps[s].fine_xyz) < 100:
            dropped.append(f"{scene} stop {s}: dropped, its sweep has only {len(sweeps[s].fine_xyz)} points after downsampling")
            continue
        if not poses:
            poses[s] = np.eye(4)
            continue
        placed = list(poses)
        best: PairRegistration | None = None
        # Most recent registered stops first: they are the likeliest to overlap.
        for t in reversed(placed[-config.max_parent_tries :]):
            guesses = [("identity", np.eye(4))]
            if t == placed[-1]:
                guesses.append(("previous", invert_transform(previous_motion)))
            pair = register_pair(sweeps[s], sweeps[t], config, guesses)
            if best is None or pair.fitness > best.fitness:
                best = pair
            if _accept(pair, config):
                break
        assert best is not None
        if not _accept(best, config):
            dropped.append(
                f"{scene} stop {s}: dropped, it does not register to any earlier stop "
                f"(best fitness {best.fitness:.2f} < {config.min_fitness} or RMSE {best.rmse_m:.3f} m > {config.max_rmse_m} m, "
                f"against stop {best.target})"
            )
            continue
        poses[s] = poses[best.target] @ best.T_target_source
        if best.target == placed[-1]:
            previous_motion = invert_transform(best.T_target_source)
        edges.append(best)
        if progress:
            progress(f"{scene}: registered stop {s} ({best.how}, fitness {best.fitness:.2f})")
    for line in dropped:  # info, not warning: they travel in the map result, and the CLI prints them once
        log.info(line)
    edges += _loop_closures(sweeps, poses, {(e.source, e.target) for e in edges}, config)
    if len(poses) > 2 and len(edges) >= len(poses):
        infos = [_information(sweeps[e.source], sweeps[e.target], e.T_target_source, config) for e in edges]
        poses = optimise_pose_graph(poses, edges, infos, config)
    order = list(poses)
    # C order, as load_maps gives it back: Open3D's poses are Fortran-ordered, and numpy's matmul
    # on the two layouts rounds differently, so a resumed run's targets and radar stages would
    # differ from a full run's in the last bits.
    T = np.ascontiguousarray(np.stack([poses[s] for s in order])) if order else np.zeros((0, 4, 4))
    fitness, rmse = _final_quality(sweeps, poses, edges, config)
    points = _dense_map(sweeps, poses, config)
    return SceneMap(scene, tuple(order), T, fitness, rmse, points, tuple(dropped), tuple(edges), config.icp_backend)


def _loop_closures(
    sweeps: dict[int, PreparedSweep], poses: dict[int, FloatArray], done: set[tuple[int, int]], config: MapConfig
) -> list[PairRegistration]:
    """ICP between every further pair of stops closer than loop_closure_radius_m that overlaps enough."""
    out = []
    order = list(poses)
    for i, s in enumerate(order):
        # The nearest earlier stops only: ICP on every pair would cost O(stops^2) for little gain.
        near = sorted(order[:i], key=lambda t: np.linalg.norm(poses[s][:3, 3] - poses[t][:3, 3]))
        near = [t for t in near if (s, t) not in done and (t, s) not in done][: config.max_loop_closures]
        for t in near:
            if np.linalg.norm(poses[s][:3, 3] - poses[t][:3, 3]) > config.loop_closure_radius_m:
                continue
            init = invert_transform(poses[t]) @ poses[s]
            T, fit, rmse = refine(sweeps[s], sweeps[t], init, config)
            moved = np.linalg.norm(T[:3, 3] - init[:3, 3])
            pair = PairRegistration(s, t, T, fit, rmse, "pose")
            if _accept(pair, config) and moved < config.loop_closure_radius_m * 0.1:
                out.append(pair)
    return out


def _final_quality(
    sweeps: dict[int, PreparedSweep], poses: dict[int, FloatArray], edges: Sequence[PairRegistration], config: MapConfig
) -> tuple[FloatArray, FloatArray]:
    """Per stop, the overlap with its best partner under the final poses (fitness, RMSE)."""
    order = list(poses)
    fitness = np.full(len(order), np.nan)
    rmse = np.full(len(order), np.nan)
    if len(order) == 1:
        return np.ones(1), np.zeros(1)
    for e in edges:
        T = invert_transform(poses[e.target]) @ poses[e.source]
        fit, err = overlap(sweeps[e.source], sweeps[e.target], T, config.icp_max_correspondence_m)
        for s in (e.source, e.target):
            k = order.index(s)
            if not fit <= fitness[k]:  # also replaces NaN
                fitness[k], rmse[k] = fit, err
    return fitness, rmse


def _dense_map(sweeps: dict[int, PreparedSweep], poses: dict[int, FloatArray], config: MapConfig) -> NDArray[np.float32]:
    o3d = _o3d()
    parts = [transform_points(poses[s], sweeps[s].fine_xyz) for s in poses]
    if not parts:
        return np.zeros((0, 3), np.float32)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(parts)))
    return np.asarray(pcd.voxel_down_sample(config.map_voxel_m).points, dtype=np.float32)
