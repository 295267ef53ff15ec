"""docs/config.md is generated from radcal.config; this fails when it is stale or misses a field."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel

from radcal import config as cfg

ROOT = Path(__file__).resolve().parents[2]


def test_config_md_is_current(docs_script) -> None:
    expected = docs_script("gen_config_reference").config_reference_markdown()
    current = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    assert current == expected, "docs/config.md is stale: run .venv/bin/python docs/gen_config_reference.py"


def _models(model: type[BaseModel], seen: list[type[BaseModel]], gen) -> list[type[BaseModel]]:
    seen.append(model)
    for info in model.model_fields.values():
        sub = gen._submodel(info.annotation)
        if sub is not None and sub not in seen:
            _models(sub, seen, gen)
    return seen


def test_every_field_is_documented(docs_script) -> None:
    gen = docs_script("gen_config_reference")
    text = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    for root in (cfg.RunConfig, cfg.DatasetConfig):
        for model in _models(root, [], gen):
            assert f"({model.__name__})" in text
            for name in model.model_fields:
                rows = [ln for ln in text.splitlines() if ln.startswith(f"| `{name}` |")]
                assert rows, f"{model.__name__}.{name} missing from docs/config.md"
                assert all(not ln.rstrip().endswith("|  |") for ln in rows), f"{model.__name__}.{name} has no text"
