"""The run folder's stage files (radcal.io.run_artefacts), the one JSON sanitiser (radcal.io.jsonio)
and the typed stage summaries: each written and read back unchanged."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from radcal.errors import PipelineError, SensorFileError
from radcal.io import run_artefacts as art
from radcal.io.jsonio import plain
from radcal.io.radar_png import decode_oxford_pixels, encode_radar_png, make_radar_scan
from radcal.types import (
    CalibrateSummary,
    SceneMap,
    SceneTargets,
    Stop,
    StopsResult,
    StopsSummary,
    TargetPose,
    Uncertainty,
)


def _T(seed: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 3
    return T


def test_stops_maps_and_targets_read_back_bit_for_bit(tmp_path: Path) -> None:
    stops = {"s0": StopsResult("s0", (Stop("s0", 0, 10, 20, (11, 12), (13,)),), "imu", ((10, 20),), ("w",), ("moved",))}
    art.save_stops(tmp_path, stops)
    assert art.load_stops(tmp_path) == stops
    points = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    maps = {"s0": SceneMap("s0", (0, 2), np.stack([_T(1), _T(2)]), np.array([0.9, 0.8]), np.array([0.01, 0.02]), points,
                           ("stop 1: no overlap",), (), "small_gicp")}  # fmt: skip
    art.save_maps(tmp_path, maps)
    back = art.load_maps(tmp_path)["s0"]
    assert back.stop_index == (0, 2) and back.dropped == ("stop 1: no overlap",) and back.icp_backend == "small_gicp"
    np.testing.assert_array_equal(back.T_scene_lidar, maps["s0"].T_scene_lidar)  # unrounded floats: exact
    np.testing.assert_array_equal(back.points, points)
    assert art.load_maps(tmp_path, ["nope", "s0"]).keys() == {"s0"}
    targets = {"s0": SceneTargets("s0", (TargetPose("s0", 1, _T(3), 0.004, 321),), 3, 7, ("found 1 of 3",))}
    art.save_targets(tmp_path, targets)
    t = art.load_targets(tmp_path)["s0"]
    assert (t.expected, t.candidates, t.warnings) == (3, 7, ("found 1 of 3",))
    np.testing.assert_array_equal(t.targets[0].T_scene_target, targets["s0"].targets[0].T_scene_target)


def test_targets_json_keeps_each_targets_stated_centre_error_and_fit(tmp_path: Path) -> None:
    poses = (TargetPose("s0", 0, _T(4), 0.011, 250, 0.0031, "ray"), TargetPose("s0", 1, _T(5), 0.02, 90, float("nan"), "mesh"),
             TargetPose("s0", 2, _T(6), 0.015, 120, 0.0042, "template"))  # fmt: skip
    art.save_targets(tmp_path, {"s0": SceneTargets("s0", poses, 3, 5)})
    doc = json.loads((tmp_path / art.TARGETS_JSON).read_text())  # strict JSON: no NaN
    assert [t["apex_sigma_m"] for t in doc["s0"]["targets"]] == [0.0031, None, 0.0042]
    back = art.load_targets(tmp_path)["s0"].targets
    assert [(t.apex_sigma_m, t.fit) for t in back if t.target_id != 1] == [(0.0031, "ray"), (0.0042, "template")]
    assert math.isnan(back[1].apex_sigma_m) and back[1].fit == "mesh"
    assert [(t.target_id, t.fit_rmse_m, t.num_points) for t in back] == [(0, 0.011, 250), (1, 0.02, 90), (2, 0.015, 120)]


def test_a_targets_json_from_before_the_stated_centre_error_reads_as_no_figure(tmp_path: Path) -> None:
    old = {"s0": {"expected": 1, "candidates": 2, "warnings": [],
                  "targets": [{"target_id": 0, "T_scene_target": _T(7).tolist(), "fit_rmse_m": 0.012, "num_points": 80}]}}  # fmt: skip
    (tmp_path / art.TARGETS_JSON).write_text(json.dumps(old))
    (t,) = art.load_targets(tmp_path)["s0"].targets
    assert math.isnan(t.apex_sigma_m) and t.fit == "" and (t.fit_rmse_m, t.num_points) == (0.012, 80)
    np.testing.assert_array_equal(t.T_scene_target, _T(7))


def test_a_damaged_artefact_is_a_pipeline_error_naming_it(tmp_path: Path) -> None:
    (tmp_path / art.STOPS_JSON).write_text("{not json")
    with pytest.raises(PipelineError, match="stops.json: cannot read artefact .*re-run with --from"):
        art.load_stops(tmp_path)


def test_stage_config_hash_is_none_for_a_missing_or_damaged_stage_file(tmp_path: Path) -> None:
    assert art.stage_config_hash(tmp_path) is None
    (tmp_path / art.STAGE_FILE).write_text("{")
    assert art.stage_config_hash(tmp_path) is None
    art.write_stage_file(tmp_path, {"config_hash": "abc"})
    assert art.stage_config_hash(tmp_path) == "abc"


def test_typed_summaries_write_their_fields_in_order_then_elapsed_and_read_back() -> None:
    s = StopsSummary({"a": 2}, {"a": "imu"}, ["w"], 0.25)
    assert list(s.to_json()) == ["stops", "method", "warnings", "elapsed_s"]
    doc = {**s.to_json(), "stage": "stops", "config_hash": "x"}
    assert StopsSummary.from_json(doc) == s
    c = CalibrateSummary("energy", [0.5, 0.0, 0.1], [0.0, 1.0, 2.0], [])
    assert math.isnan(c.elapsed_s) and c.stage_warnings == []


@dataclass
class _Point:
    x: np.float64
    where: Path


def test_plain_is_json_safe_and_keeps_nan_only_when_asked() -> None:
    value = {1: (np.float64("nan"), np.int64(3)), "a": np.arange(2), "p": _Point(np.float64(2.5), Path("/x")), "i": math.inf}
    assert plain(value) == {"1": [None, 3], "a": [0, 1], "p": {"x": 2.5, "where": "/x"}, "i": None}
    json.dumps(plain(value), allow_nan=False)  # strict JSON
    kept = plain({"n": np.float64("nan")}, nonfinite_as_none=False)["n"]
    assert isinstance(kept, float) and math.isnan(kept)
    u = Uncertainty(std=np.ones(6), ci95_low=np.zeros(6), ci95_high=np.full(6, 2.0), source="curvature")
    assert plain({"u": u})["u"]["std"] == {"roll": 1.0, "pitch": 1.0, "yaw": 1.0, "x": 1.0, "y": 1.0, "z": 1.0}


def _oxford_pixels(encoder: list[int], stamps: list[int]) -> np.ndarray:
    scan = make_radar_scan(np.array(stamps), np.array(encoder), np.zeros((len(encoder), 20), np.float32), range_resolution_m=0.0438)
    from radcal.io.radar_png import _read_grey_png

    return _read_grey_png(encode_radar_png(scan))


def test_the_bag_image_decoder_has_the_png_readers_row_checks() -> None:
    """One decoder: a bag's Oxford-layout image is checked row by row like a PNG (which row, which counter)."""
    from radcal.io.rosbag_decode import radar_scan_from_image

    pixels = _oxford_pixels([0, 1, 2, 3], [100, 200, 150, 300])
    image = SimpleNamespace(encoding="mono8", height=pixels.shape[0], width=pixels.shape[1], step=pixels.shape[1],
                            data=pixels.reshape(-1), header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0)))  # fmt: skip
    with pytest.raises(SensorFileError, match=r"^bag /radar: azimuth timestamps go backwards at row 2 \(200 then 150 us\)"):
        radar_scan_from_image(image, range_resolution_m=0.0438, source="bag /radar")
    with pytest.raises(SensorFileError, match="encoder counter 3 in row 3 is not below the encoder size 3 .give --encoder-size"):
        decode_oxford_pixels(_oxford_pixels([0, 1, 2, 3], [1, 2, 3, 4]), lambda m: SensorFileError(f"bag /radar: {m}"),
                             range_resolution_m=0.0438, encoder_size=3, hints=("", "give --encoder-size"))  # fmt: skip
