"""`radcal config [--effective FILE] [--section NAME] [-o FILE]`: the run configuration as YAML, to start
a config file from (kiss-icp's `kiss_icp_dump_config`).

Without --effective it is RunConfig's defaults; with it, what `radcal run --config FILE` would use
(the file's keys over the defaults). Every key carries its description as a comment above it
(docs/config.md has the full reference); what is printed loads back to the same configuration.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from radcal.commands.choices import ConfigSection
from radcal.commands.help import examples

EXAMPLES = examples(
    "radcal config > run.yaml                     # every key and its default, to edit",
    "radcal config --section calib",
    "radcal config --effective my.yaml            # what a run with my.yaml uses",
)


def config_yaml(config: Any, section: str | None = None) -> str:
    """YAML of a RunConfig (or of one of its sections, under its key), each key after a comment with its description."""
    from radcal.config import RunConfig

    names = [section] if section is not None else list(RunConfig.model_fields)
    lines = ["# radcal run configuration (docs/config.md); keep only the keys you change"]
    for name in names:
        _emit(lines, name, getattr(config, name), RunConfig.model_fields[name].description, 0)
    return "\n".join(lines) + "\n"


def _emit(lines: list[str], key: str, value: Any, description: str | None, depth: int) -> None:
    import yaml
    from pydantic import BaseModel

    pad = "  " * depth
    if description:
        lines.append(f"{pad}# {' '.join(description.split())}")
    if isinstance(value, BaseModel):
        lines.append(f"{pad}{key}:")
        for name, info in type(value).model_fields.items():
            _emit(lines, name, getattr(value, name), info.description, depth + 1)
        return
    plain = value.model_dump(mode="json") if isinstance(value, BaseModel) else _jsonable(value)
    text = yaml.safe_dump({key: plain}, default_flow_style=True, sort_keys=False, width=10_000).strip()
    lines.append(pad + text.removeprefix("{").removesuffix("}"))


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    return value


def register(app: typer.Typer) -> None:
    @app.command("config", epilog=EXAMPLES)
    def config_cmd(
        effective: Path | None = typer.Option(None, "--effective", metavar="FILE", help="A run config YAML: print what a run with it uses (its keys over the defaults)."),
        section: ConfigSection | None = typer.Option(None, "--section", case_sensitive=False, metavar="NAME", help="Only this section: stops, map, targets, radar, calib, monte_carlo or report."),
        out: Path | None = typer.Option(None, "--out", "-o", metavar="FILE", help="Write the YAML to this file instead of stdout."),
        force: bool = typer.Option(False, "--force", help="Overwrite --out."),
    ) -> None:
        """Print the run configuration (defaults, or the effective one of a file) as YAML to start a config file from."""
        from radcal.config import RunConfig
        from radcal.errors import OutputExistsError

        if out is not None and out.exists() and not force:
            raise OutputExistsError("file exists; pass --force to overwrite it", out)
        if effective is not None:
            from radcal.pipeline import load_run_config

            config = load_run_config(effective)
        else:
            config = RunConfig()
        text = config_yaml(config, None if section is None else section.value)
        if out is None:
            typer.echo(text, nl=False)
            return
        from radcal.io.atomic import write_text_atomic

        write_text_atomic(out, text)
        typer.echo(f"wrote {out}")
