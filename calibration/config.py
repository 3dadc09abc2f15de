"""The ``calibration`` section of the config file, and reading the sections ``deftrack-calibrate`` uses.

The command's option defaults are the fields of :class:`CalibrationConfig` (capture, solve and check)
and of :class:`robot.config.RobotConfig` (``--robot``, ``--host``, ``--model``); a command-line option
overrides the file. The file is the same one ``deftrack-track`` and ``deftrack-guide`` read; this package
reads only the sections it uses (``robot``, ``calibration``; ``safety`` and ``trajectory`` for the hover
test), so it does not depend on the application.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal

from calibration.capture_options import CaptureOptions
from calibration.solve import SolveOptions
from deftrack.core.errors import CalibrationError, ConfigError
from deftrack.core.sections import read_sections, section_from_mapping
from robot.config import RobotConfig, SafetyConfig, TrajectoryConfig

_CAPTURE, _SOLVE = CaptureOptions(), SolveOptions()


@dataclass
class CalibrationConfig:
    """Hand-eye calibration settings; capture and solve defaults are those of their option classes."""

    #: ``sim`` (a rendered board around the simulated arm) or ``realsense`` (the D415's colour stream).
    camera: Literal["sim", "realsense"] = "sim"
    setup: Literal["eye_to_hand", "eye_in_hand"] = "eye_to_hand"
    #: Board file (YAML); empty: the 10x7 ChArUco board.
    board: str = ""
    poses: str = _CAPTURE.poses
    count: int = _CAPTURE.count
    rotation_deg: float = _CAPTURE.rotation_deg
    translation_m: float = _CAPTURE.translation_m
    #: None: 0 eye-to-hand, 0.4 eye-in-hand.
    pivot_m: float | None = _CAPTURE.pivot_m
    speed_mps: float = _CAPTURE.speed_mps
    settle_s: float = _CAPTURE.settle_s
    frames: int = _CAPTURE.frames
    seed: int = _CAPTURE.seed
    robot_sigma_mm: float = _SOLVE.robot_sigma_mm
    robot_sigma_deg: float = _SOLVE.robot_sigma_deg
    max_scatter_mm: float = 2.0
    max_moved_mm: float = 2.0
    max_moved_deg: float = 0.2

    def __post_init__(self) -> None:
        # The capture options validate themselves; one set of rules for the file and the command line.
        try:
            self.capture_options()
        except CalibrationError as exc:
            raise ValueError(str(exc)) from None
        for name in ("robot_sigma_mm", "robot_sigma_deg", "max_scatter_mm", "max_moved_mm", "max_moved_deg"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    def capture_options(self, model: str = _CAPTURE.model) -> CaptureOptions:
        """The :class:`CaptureOptions` these settings give, for the arm ``model``."""
        shared = {f.name for f in fields(CaptureOptions)} & {f.name for f in fields(self)}
        return CaptureOptions(model=model, **{name: getattr(self, name) for name in shared})


def load_calibration_settings(path: str | Path | None) -> tuple[RobotConfig, CalibrationConfig]:
    """The ``robot`` and ``calibration`` sections of the config file ``path`` (None: the defaults).

    Other sections belong to the other commands and are left to them. Errors name ``file: section.key``.
    """
    return _typed_sections(path, {"robot": RobotConfig, "calibration": CalibrationConfig})


def load_motion_settings(path: str | Path | None) -> tuple[SafetyConfig, TrajectoryConfig]:
    """The ``safety`` and ``trajectory`` sections of the config file ``path`` (None: the defaults): the limits
    and speeds the hover test is checked and flown with, the same ``deftrack-guide`` uses."""
    return _typed_sections(path, {"safety": SafetyConfig, "trajectory": TrajectoryConfig})


def _typed_sections(path: str | Path | None, sections: dict[str, type]) -> tuple:
    """The named sections of the config file ``path`` as their dataclasses, in the order given (None: the
    defaults); a bad value is one ``file: section.key`` error."""
    if path is None:
        return tuple(cls() for cls in sections.values())
    data = read_sections(path)
    try:
        return tuple(section_from_mapping(cls, data.get(name) or {}, name) for name, cls in sections.items())
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
