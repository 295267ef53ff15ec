from __future__ import annotations

import pytest

from radcal.config import DatasetConfig, RunConfig, dump_config, load_config, validate_config
from radcal.errors import ConfigError


def test_misspelt_key_names_it_and_suggests_the_nearest(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("radar:\n  sample_radius: 0.3\n")
    with pytest.raises(ConfigError) as info:
        load_config(RunConfig, path)
    assert str(info.value) == f"{path}: unknown key 'radar.sample_radius' (did you mean 'sample_radius_m'?)"


def test_impossible_value_is_refused():
    with pytest.raises(ConfigError, match="'targets.circumradius_m'"):
        validate_config(DatasetConfig, {"targets": {"circumradius_m": -1}})


def test_dump_then_load_is_equal(tmp_path):
    cfg = RunConfig()
    cfg.calib.iterations = 321
    path = tmp_path / "run.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(RunConfig, path) == cfg


def test_malformed_yaml_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("radar: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_config(RunConfig, path)
