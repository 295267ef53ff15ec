"""Which topic of a bag is the radar, the lidar, the IMU, the odometry (radcal.io.rosbag)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from radcal.errors import SensorFileError
from radcal.io.rosbag_read import (
    IMAGE,
    IMU,
    ODOMETRY,
    POINTCLOUD2,
    RADAR_CONFIG,
    RADAR_TOPIC_HINTS,
    RADAR_TYPES,
    TopicInfo,
)

# --- topic choice -----------------------------------------------------------------------------


@dataclass(frozen=True)
class BagTopics:
    """The topics an import reads from one bag (None: the bag has none of that kind)."""

    radar: TopicInfo
    lidar: TopicInfo
    imu: TopicInfo | None = None
    odometry: TopicInfo | None = None
    radar_config: TopicInfo | None = None


def _listing(topics: dict[str, TopicInfo]) -> str:
    return "; ".join(str(t) for t in topics.values()) or "no topics"


def _pick(
    topics: dict[str, TopicInfo],
    kind: str,
    msgtypes: Sequence[str],
    override: str | None,
    option: str,
    path: Path,
    required: bool,
    hints: Sequence[str] = (),
) -> TopicInfo | None:
    if override is not None:
        if override not in topics:
            raise SensorFileError(f"{option} {override}: no such topic in the bag (it holds: {_listing(topics)})", path)
        info = topics[override]
        if info.msgtype not in msgtypes:
            raise SensorFileError(
                f"{option} {override} is of unknown message type {info.msgtype} for the {kind}"
                f" (radcal reads {', '.join(msgtypes)})",
                path,
            )
        return info
    candidates = []
    for msgtype in msgtypes:
        of_type = [t for t in topics.values() if t.msgtype == msgtype]
        if msgtype == IMAGE and hints:
            of_type = [t for t in of_type if any(h in t.topic.lower() for h in hints)]
        if of_type:
            candidates = of_type
            break
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        if not required:
            return None
        looked = " or ".join(msgtypes) + (" (an Image topic named like " + "/".join(hints) + ")" if hints else "")
        raise SensorFileError(
            f"no {kind} topic in the bag (looked for {looked}); it holds: {_listing(topics)}; name one with {option}",
            path,
        )
    raise SensorFileError(
        f"several {kind} topics, choose one with {option}: {'; '.join(str(c) for c in candidates)}", path
    )


def select_topics(
    topics: dict[str, TopicInfo],
    path: str | Path,
    *,
    radar_topic: str | None = None,
    lidar_topic: str | None = None,
    imu_topic: str | None = None,
    odometry_topic: str | None = None,
) -> BagTopics:
    """Choose the radar, lidar, IMU and odometry topics by message type (overrides win).

    A missing radar or lidar, an override naming an absent topic or an unknown message type, and
    an ambiguous choice (two lidars) are each one SensorFileError that lists what the bag holds.
    """
    path = Path(path)
    radar = _pick(topics, "radar", RADAR_TYPES, radar_topic, "--radar-topic", path, True, RADAR_TOPIC_HINTS)
    lidar = _pick(topics, "lidar", (POINTCLOUD2,), lidar_topic, "--lidar-topic", path, True)
    imu = _pick(topics, "IMU", (IMU,), imu_topic, "--imu-topic", path, False)
    odometry = _pick(topics, "odometry", (ODOMETRY,), odometry_topic, "--odom-topic", path, False)
    configs = [t for t in topics.values() if t.msgtype == RADAR_CONFIG or t.msgtype.endswith("/RadarConfigurationMessage")]
    assert radar is not None and lidar is not None
    return BagTopics(radar=radar, lidar=lidar, imu=imu, odometry=odometry, radar_config=configs[0] if configs else None)


