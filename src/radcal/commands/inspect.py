"""`radcal inspect PATH [--plot FILE.png]`: summarise a radar PNG, a lidar file or a dataset folder."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import typer

from radcal.commands.choices import Layout
from radcal.commands.help import examples
from radcal.commands.outputs import JSON_HELP, print_json

# What to do with a file inspect does not read, by suffix: the command that imports it.
_IMPORT_HINTS = {
    ".pcap": "an Ouster capture: import it with `radcal import-dataset ouster {path} -o DATASET`, then inspect DATASET",
    ".osf": "an Ouster capture: import it with `radcal import-dataset ouster {path} -o DATASET`, then inspect DATASET",
    ".bag": "a ROS bag: list its topics with `radcal import-bag {path} --list`, import it with `radcal import-bag {path} -o DATASET`",
    ".db3": "a ROS 2 bag: list its topics with `radcal import-bag {path} --list`, import it with `radcal import-bag {path} -o DATASET`",
    ".mcap": "a ROS 2 bag: list its topics with `radcal import-bag {path} --list`, import it with `radcal import-bag {path} -o DATASET`",
}


def _fmt_span(span: tuple[int, int] | None) -> str:
    if span is None:
        return "-"
    return f"{(span[1] - span[0]) * 1e-6:.3f} s ({span[0]} .. {span[1]} us)"


def _sweep_line(summary: Any) -> str:
    if summary.first_timestamp_us == summary.last_timestamp_us:  # RADIATE's PNGs carry no azimuth times
        return f"  sweep        not recorded ({summary.layout} layout: no per-azimuth timestamps)"
    return f"  sweep        {summary.sweep_s:.4f} s ({summary.first_timestamp_us} .. {summary.last_timestamp_us} us)"


def radar_lines(summary) -> list[str]:
    pct = "  ".join(f"p{p} {v:g}" for p, v in summary.power_percentiles.items())
    return [
        f"radar scan: {summary.path}",
        f"  layout       {summary.layout} (encoder {summary.encoder_min}..{summary.encoder_max} of {summary.encoder_size}, {summary.azimuth_direction})",
        f"  azimuths     {summary.num_azimuths} ({summary.num_valid} valid)",
        f"  range bins   {summary.num_bins} x {summary.range_resolution_m:g} m, max range {summary.max_range_m:.2f} m",
        _sweep_line(summary),
        f"  power        {pct}  max {summary.power_max:g}",
    ]


def lidar_lines(summary) -> list[str]:
    lo, hi = summary.xyz_min, summary.xyz_max
    lines = [
        f"lidar frame: {summary.path}",
        f"  points       {summary.num_points} (finite)",
        f"  fields       {', '.join(summary.fields)}",
        f"  timestamp    {summary.timestamp_us} us",
        f"  bounds (m)   x {lo[0]:.2f} .. {hi[0]:.2f}   y {lo[1]:.2f} .. {hi[1]:.2f}   z {lo[2]:.2f} .. {hi[2]:.2f}",
        f"  max range    {summary.max_horizontal_range_m:.2f} m (horizontal)",
    ]
    if summary.num_rings is not None:
        lines.append(f"  rings        {summary.num_rings}")
    if summary.intensity_range is not None:
        lines.append(f"  intensity    {summary.intensity_range[0]:g} .. {summary.intensity_range[1]:g}")
    if summary.time_span_s is not None:
        lines.append(f"  point times  {summary.time_span_s[0]:.6f} .. {summary.time_span_s[1]:.6f} s after the timestamp")
    return lines


def dataset_lines(summary) -> list[str]:
    lines = [
        f"dataset: {summary.root}",
        f"  radar        layout {summary.radar_layout}, {summary.range_resolution_m:g} m per bin",
        f"  lidar fields {', '.join(summary.lidar_fields)}",
        f"  ground truth {'yes' if summary.has_ground_truth else 'no'}",
        f"  scenes       {len(summary.scenes)}",
    ]
    for s in summary.scenes:
        imu = "no IMU" if s.imu_samples is None else f"IMU {s.imu_samples} samples"
        fmt = f" ({' '.join(s.lidar_formats)})" if s.lidar_formats else ""
        lines.append(f"  {s.name}: {s.num_radar} radar scans over {_fmt_span(s.radar_span_us)}; "
                     f"{s.num_lidar} lidar frames{fmt} over {_fmt_span(s.lidar_span_us)}; {imu}")
    return lines


# why long: one branch per kind of input (radar scan, lidar frame, dataset), each with its plot
def inspect_path(
    path: Path,
    plot: Path | None = None,
    layout: str = "oxford",
    range_resolution_m: float | None = None,
    fields: list[str] | None = None,
    force: bool = False,
    summary_out: dict[str, Any] | None = None,
) -> list[str]:
    """The summary lines for `path`, drawing `plot` when asked (refusing to overwrite unless force);
    summary_out, when given, receives {"kind": ..., "summary": ...} as JSON values."""
    from radcal.io import summary as s
    from radcal.io.outputs import check_output_file

    if plot is not None:
        check_output_file(plot, force, "plot file", inputs={"input": path})
    hint = _IMPORT_HINTS.get(path.suffix.lower())
    if hint is not None and path.is_file():
        from radcal.errors import SensorFileError

        raise SensorFileError(f"cannot inspect {hint.format(path=path)}", path)
    kind = s.file_kind(path)
    if kind == "radar":
        scan = s.read_radar_file(path, layout=layout, range_resolution_m=range_resolution_m)
        summary: object = s.summarize_radar_scan(scan, path, layout)
        lines = radar_lines(summary)
        if plot is not None:
            from radcal.evaluate.plots_sensors import new_figure, plot_radar_cartesian, save_figure

            fig, ax = new_figure()
            artist = plot_radar_cartesian(ax, scan, title=f"{path.name}")
            fig.colorbar(artist, ax=ax, shrink=0.8, label="power")
            save_figure(fig, plot)
    elif kind == "lidar":
        frame = s.read_lidar(path, fields=fields)
        summary = s.summarize_lidar_frame(frame, path)
        lines = lidar_lines(summary)
        if plot is not None:
            from radcal.evaluate.plots_sensors import new_figure, plot_lidar_bev, save_figure

            fig, ax = new_figure()
            artist = plot_lidar_bev(ax, frame, title=f"{path.name}")
            fig.colorbar(artist, ax=ax, shrink=0.8, label="z (m)")
            save_figure(fig, plot)
    else:
        from radcal.io.dataset import open_dataset

        ds = open_dataset(path)
        summary = s.summarize_dataset(ds)
        lines = dataset_lines(summary)
        if plot is not None:
            from radcal.evaluate.plots_sensors import new_figure, plot_dataset_timeline, save_figure

            imu_spans = []
            for scene in ds.scenes:
                imu = ds.load_imu(scene)
                imu_spans.append(None if imu is None or len(imu.t_us) == 0 else (int(imu.t_us[0]), int(imu.t_us[-1])))
            fig, ax = new_figure(9.0, 1.2 + 0.6 * len(ds.scenes))
            plot_dataset_timeline(
                ax,
                ds.scenes,
                [ds.radar_timestamps(sc) for sc in ds.scenes],
                [ds.lidar_timestamps(sc) for sc in ds.scenes],
                imu_spans,
            )
            ax.set_title(f"{path.name}: frames per scene")
            save_figure(fig, plot)
    if plot is not None:
        lines.append(f"plot written to {plot}")
    if summary_out is not None:
        summary_out.update(kind=kind, summary=_plain(summary), plot=None if plot is None else str(plot))
    return lines


EXAMPLES = examples(
    "radcal inspect ../shared/realdata/oxford_radar_1547131046353776.png --plot radar.png",
    "radcal inspect scan.png --layout radiate",
    "radcal inspect data/quick --json",
)


def register(app: typer.Typer) -> None:
    @app.command("inspect", epilog=EXAMPLES)
    def inspect_command(
        path: Path = typer.Argument(..., metavar="PATH", help="A radar .png, a lidar file (.bin .pcd .ply .npy .csv) or a dataset folder."),
        plot: Path | None = typer.Option(None, "--plot", metavar="FILE", help="Also draw it into this image (radar: Cartesian image; lidar: bird's-eye view by height; dataset: frame timeline)."),
        layout: Layout = typer.Option(Layout.oxford, "--layout", case_sensitive=False, help="Radar PNG layout: oxford (Oxford/Boreas, with metadata columns) or radiate."),
        range_resolution: float | None = typer.Option(None, "--range-resolution", metavar="M", help="Radar metres per range bin (default: 0.0438 for oxford, 0.173611 for radiate)."),
        fields: str | None = typer.Option(None, "--fields", metavar="NAMES", help="Lidar .bin/.npy/.csv columns, comma-separated (default: x,y,z,intensity); e.g. x,y,z,intensity,ring,time for Boreas."),
        force: bool = typer.Option(False, "--force", help="Overwrite an existing plot file."),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Summarise a radar scan, a lidar frame or a dataset folder; optionally draw it."""
        from radcal.errors import ConfigError

        if range_resolution is not None and not range_resolution > 0:
            raise ConfigError(f"--range-resolution must be positive, got {range_resolution}")
        field_list = [f.strip() for f in fields.split(",") if f.strip()] if fields else None
        summary: dict[str, Any] = {}
        lines = inspect_path(path, plot, layout.value, range_resolution, field_list, force, summary_out=summary)
        if as_json:
            print_json(summary)
            return
        for line in lines:
            typer.echo(line)


def _plain(value: Any) -> Any:
    """A summary dataclass as JSON values (paths as strings, tuples as lists, numpy scalars as numbers)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if hasattr(value, "sweep_s"):
            out["sweep_s"] = value.sweep_s if value.first_timestamp_us != value.last_timestamp_us else None  # type: ignore[attr-defined]  # a radar summary
        return out
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item"):
        return value.item()
    return value
