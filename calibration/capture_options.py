"""The options of ``deftrack-calibrate capture`` (:mod:`calibration.capture`), on their own so that reading the
config file's ``calibration`` section (:mod:`calibration.config`) does not load the robot."""

from __future__ import annotations

from dataclasses import dataclass

from calibration.model import setup_error
from deftrack.core.errors import CalibrationError


@dataclass
class CaptureOptions:
    setup: str = "eye_to_hand"
    #: ``auto``, ``manual``, or a YAML file with a list of UR pose vectors (TCP, base frame).
    poses: str = "auto"
    count: int = 20
    rotation_deg: float = 25.0
    translation_m: float = 0.1
    #: Rotations turn about this point on the tool z axis (m from the TCP): the board (eye-to-hand, TCP on
    #: the board) or the point the camera looks at (eye-in-hand). None: 0 eye-to-hand, 0.4 eye-in-hand.
    pivot_m: float | None = None
    speed_mps: float = 0.1
    accel_mps2: float = 0.3
    settle_s: float = 0.3
    frames: int = 3
    #: No joint may turn further than this from the start configuration (rad).
    max_joint_excursion_rad: float = 1.5
    model: str = "ur5e"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.setup not in ("eye_to_hand", "eye_in_hand"):
            raise setup_error(self.setup, CalibrationError)
        if not 0 < self.speed_mps <= 0.25:
            raise CalibrationError(f"speed_mps must be in (0, 0.25] m/s, got {self.speed_mps}")
        if self.count < 3:
            raise CalibrationError(f"count must be at least 3, got {self.count}")
        if self.frames < 1:
            raise CalibrationError(f"frames must be at least 1, got {self.frames}")
