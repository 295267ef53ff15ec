from __future__ import annotations

import numpy as np
import pytest

from radcal.cli import main
from radcal.commands import COMMAND_MODULES
from radcal.config import DatasetConfig
from radcal.io.dataset import DatasetWriter
from radcal.io.lidar_files import write_lidar_bin
from radcal.io.radar_png import make_radar_scan
from radcal.types import ImuData, LidarFrame


def _run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["inspect", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_inspect_is_registered():
    assert "inspect" in COMMAND_MODULES


def test_inspect_oxford_radar_with_plot(realdata, tmp_path, capsys):
    plot = tmp_path / "radar.png"
    code, out, err = _run(capsys, realdata / "oxford_radar_1547131046353776.png", "--plot", plot)
    assert code == 0, err
    assert "azimuths     400 (400 valid)" in out
    assert "range bins   3768 x 0.0438 m, max range 165.04 m" in out
    assert "sweep        0.2525 s (1547131046353776 .." in out
    assert "power        p1 " in out
    assert plot.stat().st_size > 10_000
    from PIL import Image

    assert Image.open(plot).size[0] > 400
    code, _, err = _run(capsys, realdata / "oxford_radar_1547131046353776.png", "--plot", plot)
    assert code == 2 and "pass --force" in err


def test_inspect_radiate_radar(realdata, capsys):
    code, out, err = _run(capsys, realdata / "radiate_navtech_polar_000001.png", "--layout", "radiate")
    assert code == 0, err
    assert "azimuths     400" in out and "range bins   576 x 0.173611 m, max range 100.00 m" in out


def test_inspect_radiate_as_oxford_is_one_line_error(realdata, capsys):
    # 400 columns wide: reads as Oxford, but its first rows' 'timestamps' are power bytes
    code, out, err = _run(capsys, realdata / "radiate_navtech_polar_000001.png")
    assert code == 2
    assert err.count("\n") == 1 and "radiate_navtech_polar_000001.png" in err


def test_inspect_pcd_with_plot(realdata, tmp_path, capsys):
    plot = tmp_path / "bev.png"
    code, out, err = _run(capsys, realdata / "pjlab_lidar.pcd", "--plot", plot)
    assert code == 0, err
    assert "points       94816 (finite)" in out
    assert "fields       x, y, z, intensity, ring, time_s" in out
    assert "rings        64" in out
    assert plot.exists()


def test_inspect_boreas_bin_with_fields(tmp_path, rng, capsys):
    frame = LidarFrame(5, rng.normal(size=(40, 3)), rng.random(40), rng.integers(0, 4, 40), rng.random(40) * 0.1)
    path = write_lidar_bin(tmp_path / "1000.bin", frame, ("x", "y", "z", "intensity", "ring", "time"))
    code, out, err = _run(capsys, path, "--fields", "x,y,z,intensity,ring,time")
    assert code == 0, err
    assert "points       40" in out and "timestamp    1000 us" in out and "rings        4" in out
    code, out, err = _run(capsys, path)  # default 4 fields: 40*24 bytes is a multiple of 16, but ring/time land in x, y, z
    assert code == 2 and "read as float32 records of 4 fields (x, y, z, intensity) the points look wrong" in err


def _dataset(tmp_path, rng):
    writer = DatasetWriter(tmp_path / "ds", DatasetConfig())
    for k in range(3):
        writer.add_radar("scene_00", make_radar_scan(1_000_000 + 250_000 * k + np.arange(8) * 100, np.arange(8) * 700,
                                                     rng.integers(0, 255, (8, 20)), range_resolution_m=0.0438))
        writer.add_lidar("scene_00", LidarFrame(1_000_000 + 100_000 * k, rng.normal(size=(10, 3)), rng.random(10)))
    writer.add_lidar("scene_01", LidarFrame(5, rng.normal(size=(10, 3)), rng.random(10)))
    writer.write_imu("scene_00", ImuData(np.arange(4) * 5000, np.zeros((4, 3)), np.zeros((4, 3))))
    return writer.close()


def test_inspect_dataset_with_plot(tmp_path, rng, capsys):
    root = _dataset(tmp_path, rng)
    code, out, err = _run(capsys, root, "--plot", tmp_path / "timeline.png")
    assert code == 0, err
    assert "scenes       2" in out and "ground truth no" in out
    assert "scene_00: 3 radar scans over 0.500 s (1000000 .. 1500000 us); 3 lidar frames (.bin) over 0.200 s" in out
    assert "IMU 4 samples" in out
    assert "scene_01: 0 radar scans over -; 1 lidar frames (.bin) over 0.000 s (5 .. 5 us); no IMU" in out
    assert (tmp_path / "timeline.png").exists()


def _narrow_png() -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.zeros((400, 10), np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("bad.png", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", "damaged or truncated"),
        ("empty.png", b"", "empty"),
        ("narrow.png", _narrow_png(), "PNG is 10 columns wide"),
        ("odd.bin", b"\0" * 10, "not a multiple of the 16-byte record"),
        ("x.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA zip\n", "unknown PCD encoding"),
        ("notes.txt", b"hi", "cannot inspect a '.txt' file"),
    ],
)
def test_malformed_inputs_give_one_line_and_exit_2(tmp_path, capsys, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    code, out, err = _run(capsys, path)
    assert code == 2
    assert err.startswith("radcal: error: ") and err.count("\n") == 1
    assert str(path) in err and problem in err
    assert "Traceback" not in err


def test_dataset_errors_from_cli(tmp_path, rng, capsys):
    root = _dataset(tmp_path, rng)
    (root / "dataset.yaml").write_text((root / "dataset.yaml").read_text().replace("encoder_size", "encoder_sise"))
    code, _, err = _run(capsys, root)
    assert code == 2 and err.count("\n") == 1
    assert f"{root / 'dataset.yaml'}: unknown key 'radar.encoder_sise' (did you mean 'encoder_size'?)" in err
    (root / "dataset.yaml").unlink()
    code, _, err = _run(capsys, root)
    assert code == 2 and "no dataset.yaml here" in err
    code, _, err = _run(capsys, tmp_path / "ds" / "missing")
    assert code == 2 and "no such file or folder" in err


def test_inspect_radiate_says_the_sweep_is_not_recorded(realdata, capsys):
    code, out, err = _run(capsys, realdata / "radiate_navtech_polar_000001.png", "--layout", "RADIATE")  # any case
    assert code == 0, err
    assert "  sweep        not recorded (radiate layout: no per-azimuth timestamps)" in out.splitlines()
    assert "0.0000 s" not in out


@pytest.mark.parametrize("name, command", [
    ("capture.pcap", "radcal import-dataset ouster {path} -o DATASET"),
    ("capture.osf", "radcal import-dataset ouster {path} -o DATASET"),
    ("drive.bag", "radcal import-bag {path} --list"),
    ("drive.mcap", "radcal import-bag {path} --list"),
])
def test_inspect_points_a_capture_or_bag_to_its_importer(tmp_path, capsys, name, command):
    path = tmp_path / name
    path.write_bytes(b"\0" * 64)
    code, out, err = _run(capsys, path)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"radcal: error: {path}: cannot inspect ")
    assert f"`{command.format(path=path)}`" in err


def test_inspect_json_is_one_object_of_the_summary(tmp_path, rng, capsys):
    import json

    root = _dataset(tmp_path, rng)
    code, out, err = _run(capsys, root, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["kind"] == "dataset" and doc["plot"] is None
    scenes = {s["name"]: s for s in doc["summary"]["scenes"]}
    assert scenes["scene_00"]["num_radar"] == 3 and scenes["scene_00"]["radar_span_us"] == [1000000, 1500000]
    assert scenes["scene_01"]["imu_samples"] is None


def test_dataset_whose_body_mesh_is_missing_is_one_line_exit_2(tmp_path, rng, capsys):
    import yaml

    root = _dataset(tmp_path, rng)
    doc = yaml.safe_load((root / "dataset.yaml").read_text())
    doc["targets"] = {"type": "octahedral_reflector", "circumradius_m": 0.2, "body_mesh": {"file": "foam.ply", "radar_centre_m": [0, 0, 0]}}
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    code, out, err = _run(capsys, root)
    assert code == 2
    assert err.strip().splitlines() == [f"radcal: error: {root / 'dataset.yaml'}: targets.body_mesh.file 'foam.ply' not found in the dataset folder"]
