"""Config of the RGB-D sources: a live camera (``camera``) and recordings (``source``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal


@dataclass
class FiltersConfig:
    """The RealSense SDK's depth post-processing filters, applied before alignment."""

    spatial: bool = True
    spatial_magnitude: int = 2
    spatial_alpha: float = 0.5
    spatial_delta: int = 20
    temporal: bool = True
    temporal_alpha: float = 0.4
    temporal_delta: int = 20
    hole_filling: bool = False
    hole_filling_mode: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.spatial_magnitude <= 5:
            raise ValueError(f"spatial_magnitude must be in 1..5, got {self.spatial_magnitude}")
        for name in ("spatial_alpha", "temporal_alpha"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {v}")
        if self.hole_filling_mode not in (0, 1, 2):
            raise ValueError(f"hole_filling_mode must be 0, 1 or 2, got {self.hole_filling_mode}")


@dataclass
class CameraConfig:
    """A live D415/D435 through pyrealsense2."""

    serial: str = ""
    width: int = 1280
    height: int = 720
    fps: int = 30
    visual_preset: Literal["default", "high_accuracy", "high_density", "medium_density", "hand"] = "high_accuracy"
    warmup_frames: int = 30
    timeout_s: float = 5.0
    filters: FiltersConfig = field(default_factory=FiltersConfig)

    def __post_init__(self) -> None:
        if (self.width, self.height) not in {(640, 480), (848, 480), (1280, 720), (424, 240), (640, 360)}:
            raise ValueError(f"width: {self.width}x{self.height} is not a D415/D435 colour+depth mode")
        if self.fps not in (6, 15, 30, 60, 90):
            raise ValueError(f"fps must be one of 6, 15, 30, 60, 90, got {self.fps}")
        if self.warmup_frames < 0:
            raise ValueError(f"warmup_frames must be >= 0, got {self.warmup_frames}")
        if self.timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")


@dataclass
class SourceConfig:
    """How recordings are read. Empty topic names mean: find them automatically."""

    color_topic: str = ""
    depth_topic: str = ""
    info_topic: str = ""
    depth_info_topic: str = ""
    pair_tolerance_s: float = 0.02
    #: Step (m) in which float depth images (32FC1, metres) are stored as uint16: 0.1 mm covers 0..6.5 m.
    float_depth_scale_m: float = 0.0001

    def __post_init__(self) -> None:
        if not 0.0 < self.pair_tolerance_s <= 1.0:
            raise ValueError(f"pair_tolerance_s must be in (0, 1], got {self.pair_tolerance_s}")
        if not 0.0 < self.float_depth_scale_m <= 0.01:
            raise ValueError(f"float_depth_scale_m must be in (0, 0.01], got {self.float_depth_scale_m}")
