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


def test_old_dataset_yaml_with_type_octahedral_reflector_still_reads():
    from radcal.config import DatasetConfig

    old = validate_config(DatasetConfig, {"targets": {"type": "octahedral_reflector", "count": 2, "circumradius_m": 0.25}})
    assert (old.targets.kind, old.targets.count, old.targets.circumradius_m) == ("octahedral", 2, 0.25)
    assert "type" not in dump_config(old.targets)  # written back in today's keys
    assert validate_config(DatasetConfig, {"targets": {"type": "octahedral_reflector", "kind": "octahedral"}}).targets.kind == "octahedral"


@pytest.mark.parametrize("targets,message", [  # noqa: E501
    ({"type": "trihedral_reflector"}, "'targets': Value error, unknown targets.type 'trihedral_reflector' (write kind: octahedral or trihedral)"),
    ({"type": "octahedral_reflector", "kind": "trihedral"},
     "'targets': Value error, targets.type 'octahedral_reflector' contradicts kind 'trihedral' (drop type)"),
    ({"kind": "dihedral"}, "'targets.kind': Input should be 'octahedral' or 'trihedral'"),
    ({"foam_boxes": [{"centre_m": [0, 0, 0], "size_m": [0.1, -0.1, 0.1]}]},
     "'targets.foam_boxes.0.size_m': Value error, every size must be > 0, got [0.1, -0.1, 0.1]"),
    ({"body_mesh": {"file": "foam.ply"}}, "missing required key 'targets.body_mesh.radar_centre_m'"),
])  # fmt: skip
def test_bad_target_description_is_one_line_naming_the_file(targets, message):
    from radcal.config import DatasetConfig

    with pytest.raises(ConfigError) as info:
        validate_config(DatasetConfig, {"targets": targets}, "ds/dataset.yaml")
    assert str(info.value) == f"ds/dataset.yaml: {message}"
