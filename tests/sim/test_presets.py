from __future__ import annotations

import pytest

from radcal.errors import ConfigError
from radcal.sim import make_config


def test_paper_preset_is_the_papers_experiment():
    cfg = make_config("paper")
    assert (cfg.scene.scenes, cfg.scene.targets, cfg.scene.stops) == (5, 3, 20)
    assert (cfg.lidar.columns, cfg.lidar.beam_stride) == (2048, 1)
    assert (cfg.radar.num_azimuths, cfg.radar.encoder_size, cfg.radar.range_resolution_m) == (400, 5600, 0.0438)
    assert cfg.mount.rpy_deg[1] == pytest.approx(3.0)


def test_overrides_are_nested_and_strict():
    cfg = make_config("quick", {"scene": {"stops": 7}, "radar": {"elevation_pattern": {"kind": "gaussian_floor"}}})
    assert cfg.scene.stops == 7 and cfg.scene.scenes == 2
    assert cfg.radar.elevation_pattern.kind == "gaussian_floor"
    with pytest.raises(ConfigError, match="unknown key 'scene.stopz'"):
        make_config("quick", {"scene": {"stopz": 7}})
    with pytest.raises(ConfigError, match="unknown simulator preset 'fast'"):
        make_config("fast")
