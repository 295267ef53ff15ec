"""What several commands print or write the same way: the ROS frame options of the exports, and a
calibration result as a JSON object for scripts (`--json`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from radcal.commands.choices import Parent

if TYPE_CHECKING:
    from radcal.types import CalibrationResult

FRAMES_PANEL = "ROS frames of the exports"
RADAR_FRAME_HELP = ("tf/URDF frame of the radar, as its driver stamps the scans (Navtech drivers: "
                    "often `navtech` or `radar`; docs/running.md, ROS frames).")
LIDAR_FRAME_HELP = ("tf/URDF frame of the lidar: the frame_id of the PointCloud2 you calibrated (ouster-ros: "
                    "`os_lidar` unless point_cloud_frame says `os_sensor`; an imported .pcap: `os_sensor`; velodyne: `velodyne`).")
PARENT_HELP = "Which sensor is the parent of the joint and of the static transform."
JSON_HELP = "Print the summary as one JSON object on stdout (progress and warnings stay on stderr)."


def radar_frame_option() -> Any:
    return typer.Option("radar", "--radar-frame", metavar="NAME", help=RADAR_FRAME_HELP, rich_help_panel=FRAMES_PANEL)


def lidar_frame_option() -> Any:
    return typer.Option("lidar", "--lidar-frame", metavar="NAME", help=LIDAR_FRAME_HELP, rich_help_panel=FRAMES_PANEL)


def parent_option() -> Any:
    return typer.Option(Parent.radar, "--parent", case_sensitive=False, help=PARENT_HELP, rich_help_panel=FRAMES_PANEL)


def export_frames(radar_frame: str, lidar_frame: str, parent: Parent | str) -> dict[str, str]:
    """write_exports' keyword arguments for these frames; a bad name fails here, before any work."""
    from radcal.io.exports import check_frame_name

    check_frame_name(radar_frame, "--radar-frame")
    check_frame_name(lidar_frame, "--lidar-frame")
    parent = Parent(parent)
    child = lidar_frame if parent is Parent.radar else radar_frame
    return {"parent_frame": radar_frame if parent is Parent.radar else lidar_frame, "child_frame": child,
            "parent": parent.value}


def write_frame_exports(result: CalibrationResult, folder: Path, frames: dict[str, str]) -> None:
    """Write the exports beside result.json with these frames (replacing write_result's defaults)."""
    from radcal.io.exports import write_exports

    write_exports(result, folder, uncertainty=result.uncertainty, force=True, **frames)  # type: ignore[arg-type]


def result_summary(result: CalibrationResult, folder: Path | None = None) -> dict[str, Any]:
    """One calibration as plain JSON values: the matrix, the six parameters (deg, m), std, status."""
    from radcal.types import PARAMETER_NAMES

    params = result.parameters
    out: dict[str, Any] = {
        "loss": result.loss,
        "T_radar_lidar": [[float(v) for v in row] for row in result.T_radar_lidar],
        "parameters": {n: float(v) for n, v in zip(PARAMETER_NAMES, params)},
        "units": {"roll": "deg", "pitch": "deg", "yaw": "deg", "x": "m", "y": "m", "z": "m"},
        "converged": bool(result.converged),
        "elapsed_s": float(result.elapsed_s) if math.isfinite(result.elapsed_s) else None,
        "warnings": list(result.warnings),
    }
    if result.uncertainty is not None:
        out["std"] = {n: float(v) for n, v in zip(PARAMETER_NAMES, result.uncertainty.std)}
        out["std_source"] = result.uncertainty.source
        out["poorly_constrained"] = list(result.uncertainty.poorly_constrained)
    if folder is not None:
        out["result_json"] = str(folder / "result.json")
    return out


def print_json(document: dict[str, Any]) -> None:
    """The document as one line of JSON on stdout (a script reads it with one json.loads)."""
    typer.echo(json.dumps(document, allow_nan=False))
