"""Exports of a calibration: YAML, JSON, URDF joint, ROS 1/ROS 2 static transform commands, Boreas txt.

Every file names the direction: T_radar_lidar maps lidar points into the radar frame
(p_radar = T_radar_lidar @ p_lidar), i.e. it is the pose of the lidar in the radar frame.
tf and URDF want the pose of the child frame in the parent frame, T_parent_child: with the radar
as parent (the default) that is T_radar_lidar, with the lidar as parent it is T_lidar_radar.
Euler angles are (roll, pitch, yaw) with R = Rz(yaw) Ry(pitch) Rx(roll) (URDF's and tf's
convention), in degrees in YAML/JSON and radians in URDF/tf. Floats are written in full (repr)
so read_transform gives the matrix back exactly. Every file is written atomically.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from radcal.errors import ConfigError, OutputExistsError, RadcalError
from radcal.geometry import check_transform, invert_transform, matrix_to_euler, matrix_to_quaternion
from radcal.io.atomic import write_text_atomic
from radcal.types import PARAMETER_NAMES, CalibrationResult, Uncertainty

EXPORT_FORMAT = "radcal-calibration/1"
EULER_CONVENTION = "R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (intrinsic z-y'-x'', as URDF rpy and tf yaw-pitch-roll)"
EXPORT_FILES = {
    "yaml": "calibration.yaml",
    "json": "calibration.json",
    "urdf": "urdf_joint.xml",
    "ros1": "static_transform_ros1.sh",
    "ros2": "static_transform_ros2.sh",
    "boreas": "T_radar_lidar.txt",
}
_UNITS = {"roll": "deg", "pitch": "deg", "yaw": "deg", "x": "m", "y": "m", "z": "m"}


def _rows(T: NDArray[np.float64]) -> list[list[float]]:
    return [[float(v) for v in row] for row in T]


def _pose(T: NDArray[np.float64]) -> dict[str, Any]:
    rpy = matrix_to_euler(T[:3, :3])
    return {
        "translation_m": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3])},
        "quaternion_xyzw": [float(v) for v in matrix_to_quaternion(T[:3, :3])],
        "euler_deg": {"roll": float(np.degrees(rpy[0])), "pitch": float(np.degrees(rpy[1])), "yaw": float(np.degrees(rpy[2]))},
    }


def _uncertainty(u: Uncertainty) -> dict[str, Any]:
    def named(values: ArrayLike) -> dict[str, float]:
        return {f"{n}_{_UNITS[n]}": float(v) for n, v in zip(PARAMETER_NAMES, np.asarray(values, dtype=float))}

    out: dict[str, Any] = {
        "source": u.source,
        "parameters_of": "T_radar_lidar",
        "std": named(u.std),
        "ci95_low": named(u.ci95_low),
        "ci95_high": named(u.ci95_high),
        "poorly_constrained": list(u.poorly_constrained),
    }
    if u.covariance is not None:
        out["covariance_order"] = [f"{n}_{_UNITS[n]}" for n in PARAMETER_NAMES]
        out["covariance"] = _rows(np.asarray(u.covariance, dtype=float))
    return out


def calibration_document(
    T_radar_lidar: ArrayLike,
    parent_frame: str = "radar",
    child_frame: str = "lidar",
    parent: Literal["radar", "lidar"] = "radar",
    uncertainty: Uncertainty | None = None,
    result: CalibrationResult | None = None,
) -> dict[str, object]:
    """The content of calibration.yaml / calibration.json."""
    T = check_transform(T_radar_lidar, "T_radar_lidar")
    T_inv = invert_transform(T)
    doc: dict[str, Any] = {
        "format": EXPORT_FORMAT,
        "convention": "T_a_b maps points in frame b into frame a: p_a = T_a_b @ p_b (pose of b in a)",
        "euler_convention": EULER_CONVENTION,
        "frames": {
            "radar": parent_frame if parent == "radar" else child_frame,
            "lidar": child_frame if parent == "radar" else parent_frame,
            "parent": parent_frame,
            "child": child_frame,
        },
        "T_radar_lidar": _rows(T),
        "T_lidar_radar": _rows(T_inv),
        "radar_lidar": _pose(T),  # pose of the lidar in the radar frame
        "lidar_radar": _pose(T_inv),
    }
    if uncertainty is not None:
        doc["uncertainty"] = _uncertainty(uncertainty)
    if result is not None:
        doc["result"] = {
            "loss": result.loss,
            "iterations": int(result.iterations),
            "converged": bool(result.converged),
            "final_losses": {k: float(v) for k, v in result.final_losses.items()},
            "T_radar_lidar_initial": _rows(np.asarray(result.T_radar_lidar_initial, dtype=float)),
            "warnings": list(result.warnings),
        }
    return doc


def _fmt(v: float) -> str:
    return repr(float(v))


def urdf_joint(T_parent_child: NDArray[np.float64], parent_frame: str, child_frame: str) -> str:
    t = T_parent_child[:3, 3]
    rpy = matrix_to_euler(T_parent_child[:3, :3])
    return (
        f"<!-- radcal: pose of {child_frame} in {parent_frame}; rpy in radians, R = Rz(yaw) Ry(pitch) Rx(roll) -->\n"
        f'<joint name="{parent_frame}_to_{child_frame}" type="fixed">\n'
        f'  <parent link="{parent_frame}"/>\n'
        f'  <child link="{child_frame}"/>\n'
        f'  <origin xyz="{" ".join(_fmt(v) for v in t)}" rpy="{" ".join(_fmt(v) for v in rpy)}"/>\n'
        "</joint>\n"
    )


def ros1_command(T_parent_child: NDArray[np.float64], parent_frame: str, child_frame: str) -> str:
    """tf2_ros static_transform_publisher (ROS 1): x y z qx qy qz qw frame_id child_frame_id."""
    t = T_parent_child[:3, 3]
    q = matrix_to_quaternion(T_parent_child[:3, :3])
    args = " ".join(_fmt(v) for v in (*t, *q))
    return (
        "#!/bin/sh\n"
        f"# radcal: publishes the pose of {child_frame} in {parent_frame} (parent -> child), quaternion x y z w\n"
        f"exec rosrun tf2_ros static_transform_publisher {args} {parent_frame} {child_frame}\n"
    )


def ros2_command(T_parent_child: NDArray[np.float64], parent_frame: str, child_frame: str) -> str:
    """tf2_ros static_transform_publisher (ROS 2, Humble and later): named arguments."""
    t = T_parent_child[:3, 3]
    q = matrix_to_quaternion(T_parent_child[:3, :3])
    named = " ".join(f"--{k} {_fmt(v)}" for k, v in zip(("x", "y", "z", "qx", "qy", "qz", "qw"), (*t, *q)))
    return (
        "#!/bin/sh\n"
        f"# radcal: publishes the pose of {child_frame} in {parent_frame} (parent -> child)\n"
        f"exec ros2 run tf2_ros static_transform_publisher {named} --frame-id {parent_frame} --child-frame-id {child_frame}\n"
    )


def boreas_txt(T_radar_lidar: NDArray[np.float64]) -> str:
    """Boreas calib/T_radar_lidar.txt: four lines of four numbers."""
    return "".join(" ".join(f"{v:.17g}" for v in row) + "\n" for row in T_radar_lidar)


def check_frame_name(name: str, flag: str = "frame name") -> None:
    """A tf frame name goes into XML, shell scripts and YAML: no spaces, quotes or shell characters."""
    if not name or any(c.isspace() for c in name) or any(c in name for c in "\"'<>&;$`|\\"):
        raise ConfigError(f"{flag} {name!r} must be non-empty, without spaces, quotes or shell characters")


def write_exports(
    result_or_T: CalibrationResult | ArrayLike,
    folder: str | Path,
    parent_frame: str = "radar",
    child_frame: str = "lidar",
    uncertainty: Uncertainty | None = None,
    *,
    parent: Literal["radar", "lidar"] = "radar",
    force: bool = False,
) -> dict[str, Path]:
    """Write every export of T_radar_lidar into `folder`; returns {kind: path} (kinds of EXPORT_FILES).

    parent_frame, child_frame: the tf/URDF frame names of the parent and the child; `parent` says
    which sensor is the parent (default the radar, so the radar's frame is parent_frame).
    Refuses to overwrite earlier exports unless force.
    """
    result = result_or_T if isinstance(result_or_T, CalibrationResult) else None
    T = check_transform(result.T_radar_lidar if result is not None else cast(ArrayLike, result_or_T), "T_radar_lidar")
    if uncertainty is None and result is not None:
        uncertainty = result.uncertainty
    for name in (parent_frame, child_frame):
        check_frame_name(name)
    if parent not in ("radar", "lidar"):
        raise ConfigError(f"parent must be 'radar' or 'lidar', got {parent!r}")
    folder = Path(folder)
    paths = {kind: folder / name for kind, name in EXPORT_FILES.items()}
    existing = [p for p in paths.values() if p.exists()]
    if existing and not force:
        raise OutputExistsError("exports already written here; pass --force to overwrite them", existing[0])

    T_parent_child = T if parent == "radar" else invert_transform(T)
    doc = calibration_document(T, parent_frame, child_frame, parent, uncertainty, result)
    write_text_atomic(paths["yaml"], yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200))
    write_text_atomic(paths["json"], json.dumps(doc, indent=2) + "\n")
    write_text_atomic(paths["urdf"], urdf_joint(T_parent_child, parent_frame, child_frame))
    write_text_atomic(paths["ros1"], ros1_command(T_parent_child, parent_frame, child_frame))
    write_text_atomic(paths["ros2"], ros2_command(T_parent_child, parent_frame, child_frame))
    write_text_atomic(paths["boreas"], boreas_txt(T))
    return paths


def read_transform(path: str | Path) -> NDArray[np.float64]:
    """T_radar_lidar from an export: calibration.yaml/.json, or a 4x4 text file (Boreas-style).

    A text file holds whatever matrix its name says (T_radar_lidar.txt for radcal's); it is
    returned as it is.
    """
    path = Path(path)
    if not path.is_file():
        raise RadcalError("calibration file not found", path)
    text = path.read_text(encoding="utf-8")
    suffix = path.suffix.lower()
    try:
        if suffix in (".yaml", ".yml", ".json"):
            doc = json.loads(text) if suffix == ".json" else yaml.safe_load(text)
            if not isinstance(doc, dict) or "T_radar_lidar" not in doc:
                raise RadcalError("no T_radar_lidar in this calibration file", path)
            T = np.asarray(doc["T_radar_lidar"], dtype=np.float64)
        else:
            T = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except RadcalError:
        raise
    except (ValueError, TypeError, yaml.YAMLError) as exc:
        raise RadcalError(f"cannot read a 4x4 transform ({str(exc).splitlines()[0]})", path) from None
    try:
        return check_transform(T, "the transform")
    except RadcalError as exc:
        raise RadcalError(exc.reason, path) from None
