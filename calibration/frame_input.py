"""One frame to verify a calibration on, and the flange pose it was taken at.

The frame is frame N of a recording (RealSense ``.bag`` / ``.db3``, or a ROS bag, read by the source
layer, :func:`deftrack.sources.factory.open_source`) or a frame of the live RealSense camera
(:class:`calibration.realsense_camera.RealSenseCalibrationCamera`); in both the camera's intrinsics come
with the frame. The flange pose is given (a UR pose vector) or read from the robot through its backend
(the controller reports the TCP pose; the backend's TCP offset takes it back to the flange).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration.realsense_camera import RealSenseCalibrationCamera
from deftrack.core.errors import CalibrationError
from deftrack.core.frames import Intrinsics
from deftrack.core.transforms import invert
from deftrack.sources.config import CameraConfig, SourceConfig
from deftrack.sources.factory import open_source
from robot.config import RobotConfig
from robot.factory import make_robot


@dataclass
class Frame:
    """gray (H, W) uint8; intrinsics of that image; name for the report and the PNG (``frame_000012``)."""

    gray: np.ndarray
    intrinsics: Intrinsics
    name: str


@dataclass
class _Settings:
    """What :func:`open_source` reads of the application's settings: the camera and source sections."""

    camera: CameraConfig
    source: SourceConfig


def recording_frame(path: str | Path, index: int = 0) -> Frame:
    """Frame ``index`` (from 0) of a recording, in grey; past the end is an error saying how many it has."""
    if index < 0:
        raise CalibrationError(f"--frame: expected a frame number 0, 1, ..., got {index}")
    with open_source(str(path), _Settings(CameraConfig(), SourceConfig())) as source:
        seen = 0
        for frame in source.frames():
            if seen == index:
                return Frame(cv2.cvtColor(frame.color_rgb, cv2.COLOR_RGB2GRAY), frame.intrinsics,
                             f"frame_{index:06d}")
            seen += 1
    raise CalibrationError(f"{path}: frame {index} is past the end of the recording ({seen} frames: 0 to {seen - 1})"
                           if seen else f"{path}: the recording holds no colour frame")


def live_frame(config: CameraConfig | None = None, frames: int = 1) -> Frame:
    """A grey frame of the live RealSense camera (the mean of ``frames`` consecutive ones)."""
    with RealSenseCalibrationCamera(config) as camera:
        return Frame(camera.grab(frames), camera.intrinsics, "live")


def flange_pose_from_robot(config: RobotConfig) -> np.ndarray:
    """(4, 4) T_base_flange now, as the robot's backend reads it (the TCP pose the controller reports, taken
    back to the flange by the configured TCP offset, which the backend sets when it connects)."""
    with make_robot(config) as robot:
        # A pose read while the arm moves belongs to no one frame of the camera.
        if robot.state().moving:
            raise CalibrationError(f"robot {config.backend}: the arm is moving; verify on a frame taken with the "
                                   "arm at rest")
        return robot.get_tcp_pose() @ invert(config.T_flange_tcp)
