"""`radcal import-bag BAG [BAG ...] --out DATASET` and `radcal import-dataset KIND PATH --out DATASET`.

Both write dataset format v1 (docs/formats.md) through radcal.io.dataset.DatasetWriter, with a rich
progress bar, and print what each scene holds. `--list` shows a bag's topics without importing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer

from radcal.commands.choices import AzimuthDirection, DatasetKind, OxfordLidar
from radcal.commands.help import examples

_XYZ_HELP = "Initial guess of T_radar_lidar: the lidar origin in the radar frame, X Y Z in metres (required: no default is safe)."
_RPY_HELP = "Initial guess of T_radar_lidar: ROLL PITCH YAW in degrees (R = Rz Ry Rx; required)."
_SIZE_HELP = "Centre-to-tip distance of the octahedral reflectors in metres (docs/target.md; required)."


def _check_positive(value: float | None, flag: str, unit: str) -> None:
    """A non-positive or non-finite size, gap or count is one line, before any work."""
    import math

    from radcal.errors import ConfigError

    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{flag} must be a positive number of {unit}, got {value:g}")


def _check_finite(value: float | None, flag: str) -> None:
    import math

    from radcal.errors import ConfigError

    if value is not None and not math.isfinite(value):
        raise ConfigError(f"{flag} must be a finite number, got {value:g}")


def _given_keys(xyz: tuple[float, float, float] | None, rpy: tuple[float, float, float] | None,
                circumradius: float | None) -> dict[str, Any]:
    """dataset.yaml keys from the --initial-xyz, --initial-rpy and --circumradius flags."""
    import math

    from radcal.errors import ConfigError

    if (xyz is None) != (rpy is None):
        raise ConfigError("give the initial guess whole: --initial-xyz X Y Z and --initial-rpy ROLL PITCH YAW together")
    for flag, values in (("--initial-xyz", xyz), ("--initial-rpy", rpy)):
        if values is not None and not all(math.isfinite(v) for v in values):
            raise ConfigError(f"{flag} must be three finite numbers, got {' '.join(f'{v:g}' for v in values)}")
    _check_positive(circumradius, "--circumradius", "metres")
    keys: dict[str, Any] = {}
    if xyz is not None and rpy is not None:
        keys["initial_guess"] = {"xyz_m": list(xyz), "rpy_deg": list(rpy)}
    if circumradius is not None:
        keys["targets"] = {"circumradius_m": circumradius}
    return keys


def _dataset_keys(dataset_config: Path | None, flag_keys: dict[str, Any]) -> dict[str, Any]:
    """import-bag's dataset.yaml keys: --dataset-config's with the flags' on top (one level deep, as
    import_bags merges); the initial guess and the target size must be among them (a bag carries neither)."""
    from radcal.config import read_yaml
    from radcal.errors import ConfigError
    from radcal.io.dataset import check_finite_config
    from radcal.io.importers import require_given
    from radcal.io.plausibility import extrinsic_problem

    keys: dict[str, Any] = {}
    if dataset_config is not None:
        keys = read_yaml(dataset_config)
        if not isinstance(keys, dict):
            raise ConfigError("expected a mapping of dataset.yaml keys", dataset_config)
        keys.pop("format", None)
        check_finite_config(keys, dataset_config)
    for key, value in flag_keys.items():
        keys[key] = {**keys[key], **value} if isinstance(keys.get(key), dict) else value
    require_given(keys, False, None, "--dataset-config")
    guess = keys["initial_guess"]
    problem = extrinsic_problem("initial_guess", guess["xyz_m"], guess["rpy_deg"])
    if problem is not None:
        raise ConfigError(problem, dataset_config if "initial_guess" not in flag_keys else None)
    return keys


@contextmanager
def _progress(description: str) -> Iterator[Callable[[int, str, int], None]]:
    """A rich progress bar as the importers' progress(advance, description, total) callback."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from radcal.cli import err_console
    from radcal.interrupts import raise_if_interrupted

    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, transient=True, disable=not err_console.is_terminal,
    ) as progress:
        task = progress.add_task(description, total=None)

        def advance(n: int, what: str, total: int) -> None:
            raise_if_interrupted()
            progress.update(task, advance=n, total=total, description=what)

        yield advance


def _print_summary(summary: Any, what: str) -> None:
    from radcal.cli import console

    console.print(f"imported {what} -> {summary.root}", highlight=False, soft_wrap=True)
    for scene, counts in summary.scenes.items():
        parts = [f"{counts.get(k, 0)} {k}" for k in ("radar", "lidar")]
        parts += [f"{counts[k]} {k} samples" for k in ("imu", "odometry") if counts.get(k)]
        if counts.get("skipped"):
            parts.append(f"{counts['skipped']} repeated frames skipped")
        console.print(f"  {scene}: {', '.join(parts)}  <- {summary.sources.get(scene, '')}", highlight=False, soft_wrap=True)
    for note in summary.notes:
        console.print(f"  {note}", highlight=False, soft_wrap=True)


BAG_EXAMPLES = examples(
    "radcal import-bag drive.bag --list                 # the bag's topics and types",
    "radcal import-bag yard1.bag yard2.bag -o data/yard --initial-xyz 0.5 -0.25 0.05 --initial-rpy 0 3 0 --circumradius 0.2",
)
DATASET_EXAMPLES = examples(
    "radcal import-dataset boreas boreas-2021-01-26-10-59 -o data/boreas --circumradius 0.2",
    "radcal import-dataset ouster capture.pcap -o data/ouster --initial-xyz 0 0 0.3 --initial-rpy 0 0 0 --circumradius 0.2",
)


def register(app: typer.Typer) -> None:  # long only by its typer option declarations (one per CLI option)
    @app.command("import-bag", epilog=BAG_EXAMPLES)
    def import_bag(
        bags: list[Path] = typer.Argument(..., metavar="BAG", help="ROS 1 .bag, ROS 2 .db3/.mcap or ROS 2 bag folder; one scene each."),
        out: Path | None = typer.Option(None, "--out", "-o", metavar="DIR", help="Dataset folder to write (format v1)."),
        radar_topic: str | None = typer.Option(None, "--radar-topic", metavar="TOPIC", help="Radar topic (Image in the Oxford layout or navtech RadarBScanMsg)."),
        lidar_topic: str | None = typer.Option(None, "--lidar-topic", metavar="TOPIC", help="Lidar topic (PointCloud2)."),
        imu_topic: str | None = typer.Option(None, "--imu-topic", metavar="TOPIC", help="IMU topic (sensor_msgs/Imu)."),
        odom_topic: str | None = typer.Option(None, "--odom-topic", metavar="TOPIC", help="Odometry topic (nav_msgs/Odometry)."),
        range_resolution: float | None = typer.Option(None, "--range-resolution", metavar="M", help="Radar bin size in metres (default: the driver's configuration message)."),
        range_offset: float | None = typer.Option(None, "--range-offset", metavar="M", help="Radar range offset in metres."),
        encoder_size: int | None = typer.Option(None, "--encoder-size", metavar="N", help="Radar encoder counts per turn (default 5600)."),
        azimuth_direction: AzimuthDirection = typer.Option(AzimuthDirection.cw, "--azimuth-direction", case_sensitive=False, help="cw (Navtech) or ccw."),
        scene_gap: float | None = typer.Option(None, "--scene-gap", metavar="S", help="Start a new scene where radar and lidar pause longer than this (s)."),
        dataset_config: Path | None = typer.Option(None, "--dataset-config", metavar="FILE", help="YAML of dataset.yaml keys to set (targets, initial_guess, radar beamwidths, ...)."),
        initial_xyz: tuple[float, float, float] | None = typer.Option(None, "--initial-xyz", metavar="X Y Z", help=_XYZ_HELP),
        initial_rpy: tuple[float, float, float] | None = typer.Option(None, "--initial-rpy", metavar="ROLL PITCH YAW", help=_RPY_HELP),
        circumradius: float | None = typer.Option(None, "--circumradius", metavar="M", help=_SIZE_HELP),
        list_topics: bool = typer.Option(False, "--list", help="Only list each bag's topics."),
        force: bool = typer.Option(False, "--force", help="Replace an existing dataset folder."),
    ) -> None:
        """Import ROS bags (no ROS install needed) into a radcal dataset folder."""
        from radcal.cli import console
        from radcal.errors import ConfigError
        from radcal.io.rosbag import BagReader, BagReadOptions, import_bags

        if list_topics:
            for bag in bags:
                with BagReader(bag) as reader:
                    console.print(f"{bag} ({reader.kind}):", highlight=False, soft_wrap=True)
                    for info in reader.topics.values():
                        console.print(f"  {info}", highlight=False, soft_wrap=True)
            return
        if out is None:
            raise ConfigError("give the dataset folder to write with --out DATASET")
        from radcal.io.outputs import check_output_dir

        check_output_dir(out, force, "dataset folder", inputs=[("bag", b) for b in bags])  # before any work
        _check_positive(scene_gap, "--scene-gap", "seconds")
        _check_positive(range_resolution, "--range-resolution", "metres")
        _check_positive(None if encoder_size is None else float(encoder_size), "--encoder-size", "counts per turn")
        _check_finite(range_offset, "--range-offset")
        flag_keys = _given_keys(initial_xyz, initial_rpy, circumradius)
        options = BagReadOptions(
            radar_topic=radar_topic, lidar_topic=lidar_topic, imu_topic=imu_topic, odometry_topic=odom_topic,
            range_resolution_m=range_resolution, range_offset_m=range_offset, encoder_size=encoder_size,
            azimuth_direction=azimuth_direction.value, scene_gap_s=scene_gap,
        )
        overrides = _dataset_keys(dataset_config, flag_keys)
        with _progress("checking bags") as progress:
            summary = import_bags(bags, out, options, force=force, dataset_overrides=overrides or None, progress=progress)
        _print_summary(summary, f"{len(bags)} bag(s)")

    @app.command("import-dataset", epilog=DATASET_EXAMPLES)
    def import_dataset_cmd(
        kind_choice: DatasetKind = typer.Argument(..., metavar="KIND", case_sensitive=False, help="boreas, oxford, radiate or ouster."),
        path: Path = typer.Argument(..., metavar="PATH", help="Sequence folder (Boreas, Oxford, RADIATE) or Ouster .pcap/.osf."),
        out: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Dataset folder to write (format v1)."),
        calib: Path | None = typer.Option(None, "--calib", metavar="FILE", help="RADIATE calibration YAML (default: *calib*.yaml beside the sequence)."),
        meta: Path | None = typer.Option(None, "--meta", metavar="FILE", help="Ouster sensor metadata .json (default: the one beside the .pcap)."),
        lidar_choice: OxfordLidar = typer.Option(OxfordLidar.velodyne_left, "--lidar", case_sensitive=False, metavar="NAME", help="Oxford: velodyne_left or velodyne_right."),
        start: float | None = typer.Option(None, "--start", metavar="T", help="Import from this time on (epoch seconds)."),
        end: float | None = typer.Option(None, "--end", metavar="T", help="Import up to this time (epoch seconds)."),
        initial_xyz: tuple[float, float, float] | None = typer.Option(None, "--initial-xyz", metavar="X Y Z", help=_XYZ_HELP + " Default for boreas, oxford, radiate: the dataset's own calibration."),
        initial_rpy: tuple[float, float, float] | None = typer.Option(None, "--initial-rpy", metavar="ROLL PITCH YAW", help=_RPY_HELP),
        circumradius: float | None = typer.Option(None, "--circumradius", metavar="M", help=_SIZE_HELP),
        force: bool = typer.Option(False, "--force", help="Replace an existing dataset folder."),
    ) -> None:
        """Import a Boreas, Oxford Radar RobotCar or RADIATE sequence, or an Ouster capture."""
        from radcal.io.importers import import_dataset
        from radcal.io.outputs import check_output_dir

        check_output_dir(out, force, "dataset folder", inputs={"sequence": path, "--calib file": calib, "--meta file": meta})
        kind, lidar = kind_choice.value, lidar_choice.value
        options: dict[str, Any] = {"force": force, "dataset_keys": _given_keys(initial_xyz, initial_rpy, circumradius)}
        _check_finite(start, "--start")
        _check_finite(end, "--end")
        if kind != "ouster":
            options.update(start_us=None if start is None else int(start * 1e6), end_us=None if end is None else int(end * 1e6))
        if kind == "radiate" and calib is not None:
            options["calib"] = calib
        if kind == "ouster" and meta is not None:
            options["metadata"] = meta
        if kind == "oxford":
            options["lidar"] = lidar
        with _progress(f"importing {kind}") as progress:
            options["progress"] = progress
            summary = import_dataset(kind, path, out, **options)
        _print_summary(summary, f"{kind} {path}")
