"""`radcal simulate OUT [--preset quick|paper] [--seed N] [--problem] [--force] [--set KEY=VALUE ...]`.

The preset defaults to quick: a bare `radcal simulate OUT` takes seconds, the paper's experiment is asked for.

Writes a simulated dataset (format v1, with ground_truth.yaml) or, with --problem, a calibration
problem (format v1, with the true extrinsic in problem.yaml). `--set scene.stops=5` overrides any
simulator parameter (see radcal.sim.presets); the value is read as YAML.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from radcal.commands.choices import Preset
from radcal.commands.help import examples


def parse_overrides(items: list[str]) -> dict[str, object]:
    """`a.b=value` strings -> nested dict; the value is parsed as YAML (numbers, lists, true/false)."""
    import yaml

    from radcal.errors import ConfigError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects KEY=VALUE (like scene.stops=5), got '{item}'")
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: '{part}' is set to a value and used as a section")
        try:
            node[parts[-1]] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}: cannot read value '{value}'") from None
    return out


EXAMPLES = examples(
    "radcal simulate data/quick                     # the quick preset: 2 scenes, about 10 s",
    "radcal simulate data/sim --preset paper --seed 1   # the paper's experiment: 5 scenes x 20 stops, minutes",
    "radcal simulate runs/p --problem --set scene.stops=10",
)


def register(app: typer.Typer) -> None:
    @app.command("simulate", epilog=EXAMPLES)
    def simulate(
        out: Path = typer.Argument(..., metavar="OUT", help="Folder to write (refused when it holds files, unless --force)."),
        preset_choice: Preset = typer.Option(Preset.quick, "--preset", case_sensitive=False, help="quick (2 scenes, seconds) or paper (the paper's experiment: 5 scenes x 20 stops, full-size OS1-128, minutes)."),
        seed: int = typer.Option(0, "--seed", metavar="N", help="Seed: same seed, same bytes."),
        problem: bool = typer.Option(False, "--problem", help="Write a calibration problem instead of a dataset."),
        force: bool = typer.Option(False, "--force", help="Replace what is in OUT."),
        set_: list[str] | None = typer.Option(None, "--set", metavar="KEY=VALUE", help="Override a simulator parameter (radcal.sim.presets), e.g. scene.stops=5; repeatable; the value is read as YAML."),
    ) -> None:
        """Simulate a radar-lidar-IMU recording of corner reflectors with known truth."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        from radcal.cli import console, err_console
        from radcal.interrupts import raise_if_interrupted

        preset = preset_choice.value
        from radcal.io.atomic import prepare_output_dir
        from radcal.sim import make_config, simulate_dataset, simulate_problem

        overrides = parse_overrides(set_ or [])
        make_config(preset, overrides)  # a bad key or preset fails here, before any work
        prepare_output_dir(out, force, what="simulation output folder")
        t0 = time.perf_counter()
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=err_console, transient=True, disable=not err_console.is_terminal) as bar:
            task = bar.add_task("simulating", total=None)

            def progress(what: str, done: int, total: int) -> None:
                raise_if_interrupted()
                bar.update(task, description=f"simulating {what}", completed=done, total=total)

            if problem:
                result = simulate_problem(out, preset, seed, force=True, progress=progress, **overrides)
            else:
                simulate_dataset(out, preset, seed, force=True, progress=progress, **overrides)
        elapsed = time.perf_counter() - t0
        if problem:
            n_samples = 0 if result.sample_energy is None else len(result.sample_energy)
            console.print(
                f"wrote problem {out}: {result.num_observations} observations, {n_samples} energy samples"
                f" ({preset}, seed {seed}, {elapsed:.1f} s)"
            )
        else:
            from radcal.io.dataset import open_dataset

            ds = open_dataset(out)
            n_radar = sum(len(ds.radar_timestamps(s)) for s in ds.scenes)
            n_lidar = sum(len(ds.lidar_timestamps(s)) for s in ds.scenes)
            n_stops = sum(len(w) for w in ds.ground_truth.static_windows_us.values()) if ds.ground_truth else 0
            console.print(
                f"wrote dataset {out}: {len(ds.scenes)} scenes, {n_stops} stops, {n_radar} radar scans,"
                f" {n_lidar} lidar frames ({preset}, seed {seed}, {elapsed:.1f} s)"
            )
