"""radcal.frontend.check.check_sightings: each sighting sorted by the truth (beam, line of sight)."""

from __future__ import annotations

import numpy as np

from radcal.frontend.check import check_sightings
from radcal.geometry import make_transform
from radcal.types import GroundTruth, SceneTargets, Stop, StopsResult, TargetPose

HALF_BEAM = np.radians(0.9)


def _world(heights_m: list[float]) -> tuple[dict, dict, GroundTruth]:
    """One scene, one stop with the lidar at the scene origin, the radar 0.1 m above it, targets
    20 m ahead at `heights_m` in the scene frame."""
    stop = Stop("s", 0, 0, 10, (1,), (5,))
    T_targets = {k: make_transform(np.eye(3), [20.0, 2.0 * k, h]) for k, h in enumerate(heights_m)}
    T_radar_lidar = make_transform(np.eye(3), [0.0, 0.0, -0.1])  # p_radar = p_lidar - 0.1 z: the radar is above
    gt = GroundTruth(T_radar_lidar=T_radar_lidar, T_scene_target={"s": T_targets}, T_scene_lidar={"s": {5: np.eye(4)}},
                     static_windows_us={"s": [(0, 10)]})  # fmt: skip
    targets = {"s": SceneTargets("s", tuple(TargetPose("s", k, T) for k, T in T_targets.items()), len(T_targets), len(T_targets))}
    return {"s": StopsResult("s", (stop,), "imu", ((0, 10),))}, targets, gt


def test_sightings_are_sorted_by_beam_and_line_of_sight_and_misses_named() -> None:
    # elevations seen from the radar at 0.1 m: +0.29, -0.29 (in the 0.9 deg half beam), +2.0 deg (outside)
    stops, targets, gt = _world([0.2, 0.0, 0.8])
    rows = [{"scene": "s", "stop": 0, "target": 0, "obs_id": 0},
            {"scene": "s", "stop": 0, "target": 1, "rejected": ["weak: snr 3 dB"]},
            {"scene": "s", "stop": 0, "target": 2}]  # fmt: skip
    check = check_sightings(rows, stops, targets, gt, {"s": np.eye(4)}, HALF_BEAM)
    assert (check.in_beam_visible, check.found_in_beam_visible, check.outside_beam, check.occluded) == (2, 1, 1, 0)
    assert check.missed == ["s stop 0 target 1: elevation -0.29 deg, range 20.1 m; weak: snr 3 dB"]
    assert check.summary()["found_fraction_in_beam_visible"] == 0.5


def test_an_occluded_sighting_is_not_counted_as_in_the_beam() -> None:
    stops, targets, gt = _world([0.2])
    seen: list[tuple[str, list[float], list[float]]] = []

    def behind_a_wall(scene: str, origin: np.ndarray, centre: np.ndarray) -> bool:
        seen.append((scene, origin.round(6).tolist(), centre.round(6).tolist()))
        return False

    check = check_sightings([{"scene": "s", "stop": 0, "target": 0}], stops, targets, gt, {"s": np.eye(4)}, HALF_BEAM, behind_a_wall)
    assert (check.occluded, check.in_beam_visible, check.missed) == (1, 0, [])
    assert seen == [("s", [0.0, 0.0, 0.1], [20.0, 0.0, 0.2])]  # the radar's origin in the scene frame, the true centre


def test_a_target_orientation_is_checked_modulo_the_plates_symmetry() -> None:
    """A plate-only pose is one of the plates' symmetric orientations (here a third of a turn about
    the body diagonal): its orientation error is 0, not 120 deg (bench_frontend reported 117-121 deg
    on every plate-pose build); a real tilt of 2 deg stays 2 deg."""
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from radcal.frontend.check import FrontendErrors, check_maps_and_targets
    from radcal.geometry import rotation_angle_deg

    stops, targets, gt = _world([0.2, 0.5])
    turn = Rotation.from_rotvec(np.radians(120.0) * np.ones(3) / np.sqrt(3)).as_matrix()
    tilt = Rotation.from_rotvec(np.radians([2.0, 0.0, 0.0])).as_matrix()
    T0, T1 = (np.asarray(gt.T_scene_target["s"][k]) for k in (0, 1))
    fitted = (TargetPose("s", 0, make_transform(T0[:3, :3] @ turn, T0[:3, 3])), TargetPose("s", 1, make_transform(T1[:3, :3] @ tilt, T1[:3, 3])))
    targets = {"s": SceneTargets("s", fitted, 2, 2)}
    maps = {"s": SimpleNamespace(stop_index=np.array([0]), T_scene_lidar=np.eye(4)[None])}
    out = FrontendErrors()
    check_maps_and_targets(stops, maps, targets, gt, out, "octahedral")
    assert abs(rotation_angle_deg(turn, np.eye(3)) - 120.0) < 1e-9  # the fitted frame is a third of a turn off
    assert out.targets_found == 2
    assert out.target_err_deg[0] < 1e-6 and abs(out.target_err_deg[1] - 2.0) < 1e-6


def test_the_summary_gives_the_worst_target_and_counts_a_false_one() -> None:
    """Issue 16's target checks are on the worst target and on false ones, not only on medians."""
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from radcal.frontend.check import FrontendErrors, check_maps_and_targets

    stops, _, gt = _world([0.2, 0.5])
    T0, T1 = (np.asarray(gt.T_scene_target["s"][k]) for k in (0, 1))
    tilt = Rotation.from_rotvec(np.radians([0.0, 0.0, 0.7])).as_matrix()
    fitted = (TargetPose("s", 0, make_transform(T0[:3, :3], T0[:3, 3] + [0.004, 0.0, 0.0])),
              TargetPose("s", 1, make_transform(T1[:3, :3] @ tilt, T1[:3, 3] + [0.0, 0.009, 0.0])),
              TargetPose("s", 2, make_transform(np.eye(3), [5.0, 5.0, 0.0])))  # fmt: skip
    maps = {"s": SimpleNamespace(stop_index=np.array([0]), T_scene_lidar=np.eye(4)[None])}
    out = FrontendErrors()
    check_maps_and_targets(stops, maps, {"s": SceneTargets("s", fitted, 2, 3)}, gt, out, "octahedral")
    s = out.summary()
    assert (s["targets_found"], s["false_targets"]) == (2, 1)
    assert abs(s["target_worst_m"] - 0.009) < 1e-9 and abs(s["target_median_m"] - 0.0065) < 1e-9
    assert abs(s["target_worst_deg"] - 0.7) < 1e-6
