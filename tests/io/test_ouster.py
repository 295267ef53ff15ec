"""Ouster captures through ouster-sdk (the optional extra radcal[ouster])."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from radcal.errors import MissingDependencyError, SensorFileError

PCAP = "ouster_OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
META = "ouster_OS-1-128_v2.3.0_1024x10.json"
HAVE_SDK = importlib.util.find_spec("ouster") is not None and importlib.util.find_spec("ouster.sdk") is not None
needs_sdk = pytest.mark.skipif(not HAVE_SDK, reason="ouster-sdk is not installed (pip install 'radcal[ouster]')")


@needs_sdk
def test_real_capture_gives_three_frames_of_128_by_1024(realdata: Path, tmp_path: Path) -> None:
    from radcal.io.dataset import open_dataset
    from radcal.io.importers import import_ouster

    keys = {"initial_guess": {"xyz_m": [0.5, -0.25, 0.05], "rpy_deg": [0, 0, 0]}, "targets": {"circumradius_m": 0.2}}
    summary = import_ouster(realdata / PCAP, tmp_path / "ds", dataset_keys=keys)  # metadata found beside the capture
    assert summary.notes[-1] == "3 frames of 128 x 1024 (beams x columns)"
    assert summary.notes[0].startswith("radar: none imported, so dataset.yaml's radar section holds radcal's defaults (")
    ds = open_dataset(tmp_path / "ds")
    stamps = ds.lidar_timestamps("scene_00")
    assert len(stamps) == 3
    np.testing.assert_allclose(np.diff(stamps), 100_000, atol=1_000)  # 10 Hz
    for t in stamps:
        frame = ds.load_lidar("scene_00", int(t))
        assert 100_000 < frame.num_points <= 128 * 1024  # about 107,500 returns each
        assert set(np.unique(frame.ring)) == set(range(128))
        assert 0.0 <= frame.time_s.min() and frame.time_s.max() < 0.1
        assert np.all(np.isfinite(frame.xyz)) and np.linalg.norm(frame.xyz, axis=1).max() < 300


@needs_sdk
def test_missing_metadata_is_named(realdata: Path, tmp_path: Path) -> None:
    from radcal.io.ouster import open_ouster

    lonely = tmp_path / "capture.pcap"
    lonely.write_bytes((realdata / PCAP).read_bytes()[:1000])
    with pytest.raises(SensorFileError, match="no sensor metadata for this capture; give it with --meta"):
        open_ouster(lonely)


@pytest.mark.skipif(HAVE_SDK, reason="ouster-sdk is installed; this checks the hint shown without it")
def test_without_sdk_the_error_says_how_to_install(realdata: Path) -> None:
    from radcal.io.ouster import open_ouster

    with pytest.raises(MissingDependencyError, match=r"pip install 'radcal\[ouster\]'"):
        open_ouster(realdata / PCAP, realdata / META)
