"""Real-scan artefacts of the radar simulator (issue 16, radar side), each off by default."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.sim import make_config
from radcal.sim.radar import RadarSimulator
from radcal.sim.scene import Scene, _mesh
from radcal.sim.targets import box_mesh, target_transform

from .conftest import lone_target_scene


def _spec(cfg, **artefacts):
    spec = cfg.radar.model_copy(update={"near_field_counts": 0.0, "ground_gamma_db": -300.0})
    return type(spec).model_validate({**spec.model_dump(), "artefacts": artefacts})


def _power(scene, spec, seed=0):
    radar = RadarSimulator(scene, spec, np.eye(4))
    return radar.power_counts(radar.row_poses(1.0), np.random.default_rng(seed))


def test_defaults_are_off_and_the_scan_is_unchanged(quick_scene):
    cfg, scene, T = quick_scene
    a = RadarSimulator(scene, cfg.radar, T).scan(2.0, np.random.default_rng(5)).power
    b = RadarSimulator(scene, _spec(cfg).model_copy(update={"near_field_counts": cfg.radar.near_field_counts,
                                                            "ground_gamma_db": cfg.radar.ground_gamma_db}), T)
    assert np.array_equal(a, b.scan(2.0, np.random.default_rng(5)).power)


def test_a_wall_between_radar_and_target_occludes_it():
    cfg = make_config("quick")
    lone = lone_target_scene(target_transform(np.array([10.0, 0.0, 1.0]), 0.3))
    v, t = box_mesh(np.array([5.0, -1.0, 0.0]), np.array([5.2, 1.0, 2.5]))
    walled = Scene(lone.name, [_mesh(v, t, "wall")], lone.scatterers, lone.T_scene_target, lone.trajectory, lone.circumradius_m)
    spec = _spec(cfg, occlusion_loss_db=30.0)
    rows = slice(None)
    bins = slice(int(9.5 / cfg.radar.range_resolution_m), int(10.5 / cfg.radar.range_resolution_m))
    open_db = 10 * np.log10(_power(lone, spec)[rows, bins].max())
    hidden_db = 10 * np.log10(_power(walled, spec)[rows, bins].max())
    seen_db = 10 * np.log10(_power(walled, _spec(cfg))[rows, bins].max())  # occlusion off: the wall is transparent
    assert open_db - hidden_db == pytest.approx(30.0, abs=0.5)  # 71 dB: 41 dB is still far over the noise
    assert seen_db == pytest.approx(open_db, abs=0.05)  # noise differs only


def test_noise_texture_keeps_the_mean_and_lengthens_the_tail():
    cfg = make_config("quick")
    empty = lone_target_scene(target_transform(np.array([100.0, 0.0, 1.0]), 0.0))  # out of range
    plain = _power(empty, _spec(cfg))[:, 100:]
    textured = _power(empty, _spec(cfg, noise_texture_db=3.0))[:, 100:]
    assert np.median(textured) == pytest.approx(np.median(plain), rel=0.1)
    assert np.percentile(textured, 99.9) > 1.5 * np.percentile(plain, 99.9)


def test_interference_stripes_raise_whole_rows():
    cfg = make_config("quick")
    empty = lone_target_scene(target_transform(np.array([100.0, 0.0, 1.0]), 0.0))
    p = _power(empty, _spec(cfg, interference_rows_per_scan=4.0, interference_level_db=10.0), seed=3)
    row_db = 10 * np.log10(p.mean(axis=1) / cfg.radar.noise_mean_counts)
    assert 1 <= np.sum(row_db > 6.0) <= 12  # a few striped rows, 10 dB over the floor
    assert np.median(row_db) < 1.0  # the others untouched


def test_saturation_compresses_strong_returns_only():
    cfg = make_config("quick")
    near = lone_target_scene(target_transform(np.array([3.0, 0.0, 1.0]), 0.3))
    plain = _power(near, _spec(cfg))
    sat = _power(near, _spec(cfg, saturation_db=70.0))
    assert sat.max() <= 10**7.0 and plain.max() > 10**7.5
    weak = plain < 10.0
    assert np.allclose(sat[weak], plain[weak], rtol=1e-5)
