"""The radar simulator with the held-out physics: physical-optics RCS, per-reflector gains and the
two-ray ground, each off by default."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.errors import ConfigError
from radcal.sim import make_config
from radcal.sim.radar import RadarSimulator
from radcal.sim.target_returns import fresnel_reflection, target_gain_offsets_db
from radcal.sim.targets import target_transform

from .conftest import lone_target_scene

WIDE = {"kind": "gaussian_floor", "beamwidth_deg": 30.0, "floor_db": -30.0}


def _quiet(cfg, **radar):
    """The quick radar without noise or clutter floor, so powers are exact."""
    spec = cfg.radar.model_copy(update={"noise_mean_counts": 1e-6, "near_field_counts": 0.0, "ground_gamma_db": -300.0})
    return type(spec).model_validate({**spec.model_dump(), **radar})


def _peak_db(scene, spec) -> float:
    radar = RadarSimulator(scene, spec, np.eye(4))
    return float(10 * np.log10(radar.power_counts(radar.row_poses(1.0), np.random.default_rng(0)).max()))


def test_new_path_with_home_physics_gives_the_home_powers(quick_scene):
    cfg, scene, T_lidar_radar = quick_scene
    home = RadarSimulator(scene, cfg.radar, T_lidar_radar, include_clutter=False)
    held = RadarSimulator(scene, cfg.radar.model_copy(update={"target_gain_spread_db": 1e-12}), T_lidar_radar, include_clutter=False)
    T_rows = home.row_poses(scene.trajectory.stops_s[0, 0] + 0.1)
    a, b = home.point_returns(T_rows), held.point_returns(T_rows)
    assert held.held_out_physics and not home.held_out_physics
    assert np.array_equal(a.row, b.row) and np.allclose(a.range_m, b.range_m)
    assert np.allclose(np.abs(a.amplitude), np.abs(b.amplitude), rtol=1e-9)


def test_gain_offsets_are_per_seed_and_spread_as_asked():
    rng = np.random.default_rng(0)
    T = np.stack([target_transform(rng.uniform(-5, 5, 3), rng.uniform(0, 6)) for _ in range(400)])
    off = target_gain_offsets_db(T, 2.0)
    assert np.array_equal(off, target_gain_offsets_db(T.copy(), 2.0))
    assert np.std(off) == pytest.approx(2.0, rel=0.1) and abs(np.mean(off)) < 0.3
    assert not np.allclose(off[:3], target_gain_offsets_db(T[1:4], 2.0))
    assert np.all(target_gain_offsets_db(T, 0.0) == 0.0)


def test_gain_spread_scales_each_reflector_by_its_offset():
    cfg = make_config("quick")
    scene = lone_target_scene(target_transform(np.array([10.0, 0.0, 1.0]), 0.3))
    off = target_gain_offsets_db(scene.T_scene_target, 3.0)[0]
    base = _peak_db(scene, _quiet(cfg, rcs_model="physical_optics"))
    spread = _peak_db(scene, _quiet(cfg, rcs_model="physical_optics", target_gain_spread_db=3.0))
    assert spread - base == pytest.approx(off, abs=1e-4)  # float32 fields


def test_physical_optics_brightness_has_its_own_shape_against_aspect():
    cfg = make_config("quick")
    spec = _quiet(cfg, rcs_model="physical_optics", elevation_pattern=WIDE)
    home = _quiet(cfg, elevation_pattern=WIDE)
    po, lobes = [], []
    for yaw in np.radians(np.arange(0.0, 120.0, 3.0)):  # one period of the catch-rain mount
        scene = lone_target_scene(target_transform(np.array([10.0, 0.0, 1.3]), yaw))
        po.append(_peak_db(scene, spec))
        lobes.append(_peak_db(scene, home))
    d = np.array(po) - np.array(lobes)
    # the same reflector on the same scale, but lobes, nulls and flashes of its own
    assert abs(np.median(d)) < 6.0
    assert np.ptp(d) > 3.0


def test_two_ray_ground_lobes_with_height_within_the_fresnel_bounds():
    cfg = make_config("quick")
    direct = _quiet(cfg, rcs_model="physical_optics", elevation_pattern=WIDE)
    ground = _quiet(cfg, rcs_model="physical_optics", elevation_pattern=WIDE, ground={"kind": "two_ray"})
    ratio = []
    for h in 0.6 + np.arange(12) * 0.003:  # the two-way lobes are lambda R / 4 h_radar = 1 cm apart in height
        scene = lone_target_scene(target_transform(np.array([20.0, 0.0, h]), 0.3))
        ratio.append(_peak_db(scene, ground) - _peak_db(scene, direct))
    ratio = np.array(ratio)
    gamma = abs(fresnel_reflection(np.array([np.arctan(1.6 / 20.0)]), ground.ground, "horizontal", 1)[0])
    assert np.ptp(ratio) > 6.0  # deep interference of the direct and the image-image path
    assert ratio.max() < 40 * np.log10(1 + gamma) + 0.1  # no more than every path in phase


def test_narrow_beam_rejects_the_ground_image_near_the_radar():
    cfg = make_config("quick")
    scene = lone_target_scene(target_transform(np.array([8.0, 0.0, 1.0]), 0.3))
    direct = _peak_db(scene, _quiet(cfg, rcs_model="physical_optics"))
    ground = _peak_db(scene, _quiet(cfg, rcs_model="physical_optics", ground={"kind": "two_ray"}))
    assert abs(ground - direct) < 0.5  # the image is 14 deg down, under the 1.8 deg beam's floor


def test_old_multipath_and_held_out_physics_do_not_mix():
    cfg = make_config("quick")
    scene = lone_target_scene(target_transform(np.array([8.0, 0.0, 1.0]), 0.3))
    with pytest.raises(ConfigError, match="radar.ground.kind=two_ray"):
        RadarSimulator(scene, _quiet(cfg, multipath=True, ground={"kind": "two_ray"}), np.eye(4))
