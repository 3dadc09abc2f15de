"""Find the colour, depth and camera_info topics of a bag (realsense-ros names, the RealSense SDK
recording layout, or overrides from :class:`~deftrack.sources.config.SourceConfig`)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from deftrack.sources.config import SourceConfig

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"

COLOR_NAMES = (
    "/camera/camera/color/image_raw",
    "/camera/color/image_raw",
    "/color/image_raw",
    "/camera/camera/color/image_rect_raw",
    "/camera/color/image_rect_raw",
    "/camera/rgb/image_raw",
    "/camera/rgb/image_color",
)
ALIGNED_DEPTH_NAMES = (
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/aligned_depth_to_color/image_raw",
    "/aligned_depth_to_color/image_raw",
    "/camera/depth_registered/image_raw",
    "/camera/depth_registered/image_rect",
)
DEPTH_NAMES = (
    "/camera/camera/depth/image_rect_raw",
    "/camera/depth/image_rect_raw",
    "/depth/image_rect_raw",
    "/camera/camera/depth/image_raw",
    "/camera/depth/image_raw",
    "/camera/depth/image_rect",
    "/camera/depth/image",
)
#: RealSense SDK layout: /device_0/sensor_1/Color_0/image/data (and .../data/compressed since SDK 2.57).
SDK_IMAGE = re.compile(r"^(?P<stream>/device_\d+/sensor_\d+/(?P<kind>Color|Depth)_\d+)/image/data(/compressed\w*)?$")


@dataclass(frozen=True)
class BagTopics:
    color: str
    depth: str
    color_info: str
    depth_info: str  # "" if none
    #: True: the depth topic is registered to colour by name (aligned_depth_to_color, depth_registered).
    depth_named_aligned: bool
    #: Topics are in the RealSense SDK recording layout.
    sdk_layout: bool


def is_sdk_layout(topics: list[str]) -> bool:
    """Whether a bag is a RealSense SDK recording (topics under /device_N/)."""
    return any(SDK_IMAGE.match(t) for t in topics)


def _image_topics(types: dict[str, str]) -> list[str]:
    return sorted(t for t, ty in types.items() if ty in IMAGE_TYPES)


def _pick(candidates: list[str], names: tuple[str, ...]) -> str:
    for n in names:
        if n in candidates:
            return n
    return ""


def _generic(candidates: list[str], types: dict[str, str], want: tuple[str, ...], avoid: tuple[str, ...]) -> str:
    hits = [t for t in candidates if any(w in t.lower() for w in want) and not any(a in t.lower() for a in avoid)]
    # Raw images before compressed transports; short names first.
    hits.sort(key=lambda t: (types[t] != IMAGE_TYPES[0], "image_raw" not in t, len(t), t))
    return hits[0] if hits else ""


def info_topic_for(image_topic: str, types: dict[str, str]) -> str:
    """The camera_info topic that belongs to an image topic, or ""."""
    m = SDK_IMAGE.match(image_topic)
    if m:
        candidates = [m["stream"] + "/info/camera_info", m["stream"] + "/image/camera_info"]
    else:
        base = re.sub(r"/(compressed\w*)$", "", image_topic)
        candidates = [base.rsplit("/", 1)[0] + "/camera_info"]
    for c in candidates:
        if types.get(c) == INFO_TYPE:
            return c
    return ""


def find_topics(types: dict[str, str], config: SourceConfig, where: str) -> BagTopics:
    """Choose topics from ``types`` (topic -> message type). Raises ValueError with a one-line reason
    (``where`` names the bag in it) when a stream or its camera_info is missing."""
    images = _image_topics(types)
    listing = ", ".join(images) or "none"

    def checked(topic: str, field: str, wanted: tuple[str, ...]) -> str:
        if topic not in types:
            raise ValueError(f"{where}: source.{field} {topic!r} is not in the bag (image topics: {listing})")
        if types[topic] not in wanted:
            raise ValueError(f"{where}: source.{field} {topic!r} is a {types[topic]}, expected {' or '.join(wanted)}")
        return topic

    sdk = is_sdk_layout(list(types))
    if config.color_topic:
        color = checked(config.color_topic, "color_topic", IMAGE_TYPES)
    else:
        color = _pick(images, COLOR_NAMES) or next(
            (t for t in images if (m := SDK_IMAGE.match(t)) and m["kind"] == "Color"), ""
        ) or _generic(images, types, ("color", "rgb"), ("depth",))
    if not color:
        raise ValueError(f"{where}: no colour image topic found (image topics: {listing}); set source.color_topic")

    if config.depth_topic:
        depth = checked(config.depth_topic, "depth_topic", IMAGE_TYPES)
    else:
        depth = (
            _pick(images, ALIGNED_DEPTH_NAMES)
            or next((t for t in images if (m := SDK_IMAGE.match(t)) and m["kind"] == "Depth"), "")
            or _pick(images, DEPTH_NAMES)
            or _generic(images, types, ("aligned_depth",), ())
            or _generic(images, types, ("depth",), ("color", "rgb", "infra"))
        )
    if not depth:
        raise ValueError(f"{where}: no depth image topic found (image topics: {listing}); set source.depth_topic")

    if config.info_topic:
        color_info = checked(config.info_topic, "info_topic", (INFO_TYPE,))
    else:
        color_info = info_topic_for(color, types)
    if not color_info:
        infos = ", ".join(sorted(t for t, ty in types.items() if ty == INFO_TYPE)) or "none"
        raise ValueError(
            f"{where}: no camera_info for colour topic {color} (camera_info topics: {infos}); set source.info_topic"
        )
    if config.depth_info_topic:
        depth_info = checked(config.depth_info_topic, "depth_info_topic", (INFO_TYPE,))
    else:
        depth_info = info_topic_for(depth, types)
    named_aligned = any(k in depth for k in ("aligned_depth_to_color", "depth_registered"))
    return BagTopics(color, depth, color_info, depth_info, named_aligned, sdk)
