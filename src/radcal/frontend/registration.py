"""Scene maps: every stop's lidar sweep of one scene registered into one dense map.

Per stop: voxel-downsample early (a full OS1-128 sweep is 262k points; the map needs far fewer),
FPFH features on a coarse copy for global registration (RANSAC, Open3D), ICP refinement on a
finer copy, then an Open3D pose graph over every pair of stops that overlap. The scene frame is
the frame of the first registered stop's lidar. Robot odometry is not given, so between
consecutive stops the global (FPFH) answer competes, after ICP, with two cheap guesses that are
right whenever the robot moved little: no motion, and the previous stop-to-stop motion.

Reproducibility: MapConfig.num_threads = 1 (the default) gives the same map bit for bit; more
threads do not (Open3D's RANSAC and the parallel sums), for up to 1.5x on an idle machine
(docs/method.md, "One registration thread by default").
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from radcal.config import MapConfig
from radcal.frontend.sweep_registration import (  # noqa: F401  (public here before the split)
    PreparedSweep,
    accepted,
    crop_range,
    global_registration,
    load_open3d,
    open3d_threads,
    overlap,
    prepare_sweep,
    refine,
    register_pair,
    split_ground,
)
from radcal.geometry import invert_transform, transform_points
from radcal.types import PairRegistration, SceneMap  # noqa: F401  (defined in radcal.types since issue 21)

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]



def _information(source: PreparedSweep, target: PreparedSweep, T: FloatArray, config: MapConfig) -> FloatArray:
    o3d = load_open3d()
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
    o3d = load_open3d()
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
    poses, edges, dropped = _place_stops(scene, stop_indices, sweeps, config, progress)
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


def _place_stops(
    scene: str,
    stop_indices: Sequence[int],
    sweeps: dict[int, PreparedSweep],
    config: MapConfig,
    progress: Callable[[str], None] | None,
) -> tuple[dict[int, FloatArray], list[PairRegistration], list[str]]:
    """Each stop in turn registered to an earlier one: (poses in the scene frame, edges, dropped lines)."""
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
        best = _best_parent(sweeps[s], placed, sweeps, previous_motion, config)
        if not accepted(best, config):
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
    return poses, edges, dropped


def _best_parent(
    sweep: PreparedSweep,
    placed: list[int],
    sweeps: dict[int, PreparedSweep],
    previous_motion: FloatArray,
    config: MapConfig,
) -> PairRegistration:
    """The best registration of `sweep` to one of the placed stops, tried most recent first."""
    best: PairRegistration | None = None
    # Most recent registered stops first: they are the likeliest to overlap.
    for t in reversed(placed[-config.max_parent_tries :]):
        guesses = [("identity", np.eye(4))]
        if t == placed[-1]:
            guesses.append(("previous", invert_transform(previous_motion)))
        pair = register_pair(sweep, sweeps[t], config, guesses)
        if best is None or pair.fitness > best.fitness:
            best = pair
        if accepted(pair, config):
            break
    assert best is not None
    return best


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
            if accepted(pair, config) and moved < config.loop_closure_radius_m * 0.1:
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
    o3d = load_open3d()
    parts = [transform_points(poses[s], sweeps[s].fine_xyz) for s in poses]
    if not parts:
        return np.zeros((0, 3), np.float32)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(parts)))
    return np.asarray(pcd.voxel_down_sample(config.map_voxel_m).points, dtype=np.float32)
