"""``deftrack-calibrate verify``: see a calibration in the images.

Over every image of a sample set, the board corners the calibration predicts (from the robot's reported
pose, the stored transform X and the board's pose Y fitted once over all images) are drawn next to the
detected ones, with the robot base axes and the TCP axes as the calibration places them, and the image's
error in pixels and millimetres. When X is right, every image's predicted corners sit on the detected
ones; when it is wrong, they drift apart from image to image (Y cannot absorb a wrong X for all poses).
One frame (:func:`verify_frame`: of a recording or the live camera, at a given or read flange pose) is
drawn the same way, with the board's pose Y the solve stored in the calibration file.

Per image: ``error_px`` is the RMS distance between predicted and detected corners; ``error_mm`` the RMS
distance between the board's corners where the calibration puts them and where the image's own PnP
sees them (camera frame, so a depth error counts as well).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration.board import BoardSpec, board_from_dict
from calibration.calib_file import HandEyeCalibration
from calibration.dataset import Dataset, read_image_gray
from calibration.detect import BoardDetector
from calibration.model import (
    CONSTANT_NAME,
    constant_per_sample,
    mean_transform,
    predict_camera_board,
    robot_flange_pose,
    robot_motion,
)
from calibration.solve import SolveOptions, detect_samples, drop_outlier_corners
from calibration.solvers import Observation
from deftrack.core.atomic import check_writable_dir
from deftrack.core.errors import CalibrationError
from deftrack.core.frames import Intrinsics
from deftrack.core.transforms import apply, check_transform, invert

#: BGR colours: detected corners, predicted corners, and the x / y / z axes.
_DETECTED = (0, 200, 0)
_PREDICTED = (0, 0, 255)
_AXES = ((0, 0, 255), (0, 200, 0), (255, 0, 0))


@dataclass
class ImageCheck:
    name: str
    error_px: float
    error_mm: float
    png: str


@dataclass
class VerifyReport:
    setup: str
    images: list[ImageCheck]
    samples_rejected: list[tuple[str, str]]
    rms_px: float
    rms_mm: float
    max_px: float
    max_mm: float
    recalibrate: bool
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "setup": self.setup,
            "images": [{"sample": i.name, "error_px": round(i.error_px, 4), "error_mm": round(i.error_mm, 4),
                        "png": i.png} for i in self.images],
            "samples_rejected": [{"sample": n, "reason": r} for n, r in self.samples_rejected],
            "rms_px": round(self.rms_px, 4), "rms_mm": round(self.rms_mm, 4),
            "max_px": round(self.max_px, 4), "max_mm": round(self.max_mm, 4),
            "recalibrate": self.recalibrate, "reasons": list(self.reasons),
        }


def _out_folder(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        check_writable_dir(out)
    except OSError as exc:
        raise CalibrationError(f"{out}: cannot write the verify images there ({exc.strerror})") from None
    return out


def verify_calibration(calib: HandEyeCalibration, dataset: Dataset, out_dir: str | Path,
                       max_rms_px: float = 2.0, max_rms_mm: float = 2.0) -> VerifyReport:
    """Draw ``calib`` over every image of ``dataset`` into ``out_dir`` (one PNG per image); ``recalibrate``
    is set when the RMS error over the images exceeds ``max_rms_px`` or ``max_rms_mm``."""
    if calib.setup != dataset.setup:
        raise CalibrationError(f"{dataset.root}: setup {dataset.setup} does not match the calibration's {calib.setup}")
    out = _out_folder(out_dir)
    detector = BoardDetector(dataset.board, dataset.intrinsics)
    names, obs, rejected = detect_samples(dataset, detector, SolveOptions(leave_one_out=False))
    if not obs:
        raise CalibrationError(f"{dataset.root}: no usable sample to verify against")
    X = calib.T
    Y = mean_transform(constant_per_sample(X, [o.G for o in obs], [o.C for o in obs]))
    by_name = {s.name: s for s in dataset.samples}
    images = [check_image(name, read_image_gray(by_name[name].image_path), o, X, Y, dataset.setup, detector, out)
              for name, o in zip(names, obs, strict=True)]
    return summarise(dataset.setup, images, rejected, max_rms_px, max_rms_mm)


def board_pose(calib: HandEyeCalibration) -> np.ndarray:
    """(4, 4) Y, the board's pose the calibration found (``T_flange_board`` eye-to-hand: the board on the
    tool; ``T_base_board`` eye-in-hand: the board in the cell), from the file's metadata. One frame alone
    cannot tell X from Y (Y fitted to it would absorb any error of X), so a frame is verified against this."""
    key = CONSTANT_NAME[calib.setup]
    value = calib.metadata.get(key)
    where = calib.path or "calibration"
    if value is None:
        raise CalibrationError(f"{where}: {key}: missing (one frame is verified against the board pose the solve "
                               "stored; verify against a sample set instead)")
    try:
        return check_transform(value, f"{where}: {key}")
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def verify_frame(calib: HandEyeCalibration, gray: np.ndarray, intrinsics: Intrinsics, T_base_flange: np.ndarray,
                 out_dir: str | Path, name: str = "frame", board: BoardSpec | None = None,
                 T_flange_tcp: np.ndarray | None = None, max_rms_px: float = 2.0, max_rms_mm: float = 2.0
                 ) -> VerifyReport:
    """Draw ``calib`` over one (H, W) uint8 grey image taken at flange pose ``T_base_flange`` (4, 4), base
    frame, metres) by a camera of ``intrinsics``; the same drawing, figures and verdict as
    :func:`verify_calibration`, the board's pose taken from the calibration (:func:`board_pose`).

    ``board`` defaults to the one the calibration was solved with (its metadata); ``T_flange_tcp`` (4, 4)
    places the TCP axes (default: at the flange). No board in the image is an error naming ``name``."""
    Y = board_pose(calib)
    if board is None:
        board = board_from_dict(calib.metadata.get("board"), f"{calib.path or 'calibration'}: board")
    out = _out_folder(out_dir)
    detector = BoardDetector(board, intrinsics)
    det, why = detector.detect(gray)
    if det is None:
        raise CalibrationError(f"{name}: no board in the frame ({why})")
    det, pose, _ = drop_outlier_corners(detector, det, SolveOptions())
    limit = SolveOptions().max_pnp_rms_px
    if not pose.rms_px <= limit:
        raise CalibrationError(f"{name}: the board's pose fit is {pose.rms_px:.2f} px (limit {limit} px): "
                               "not a clean view of the board")
    T_flange_tcp = np.eye(4) if T_flange_tcp is None else np.asarray(T_flange_tcp, dtype=float)
    o = Observation(robot_motion(calib.setup, T_base_flange), pose.T_camera_board, det.points_board_m,
                    det.points_px, T_flange_tcp)
    return summarise(calib.setup, [check_image(name, gray, o, calib.T, Y, calib.setup, detector, out)], [],
                     max_rms_px, max_rms_mm)


def check_image(name: str, gray: np.ndarray, o: Observation, X: np.ndarray, Y: np.ndarray, setup: str,
                detector: BoardDetector, out: Path) -> ImageCheck:
    """One image's errors under (X, Y) and its PNG ``verify_<name>.png`` in ``out``."""
    T_camera_board = predict_camera_board(X, o.G, Y)
    predicted = detector.project(T_camera_board, o.points_board_m)
    error_px = float(np.sqrt(np.mean(np.sum((predicted - o.points_px) ** 2, axis=1))))
    where = apply(T_camera_board, o.points_board_m) - apply(o.C, o.points_board_m)
    error_mm = float(np.sqrt(np.mean(np.sum(where ** 2, axis=1)))) * 1000.0
    T_camera_base = invert(X) if setup == "eye_to_hand" else invert(X) @ o.G
    T_base_flange = robot_flange_pose(setup, o.G)
    image = _draw(gray, detector, o.points_px, predicted, T_camera_base,
                  T_camera_base @ T_base_flange @ o.T_flange_tcp, f"{name}: {error_px:.2f} px, {error_mm:.2f} mm RMS")
    png = out / f"verify_{Path(name).stem}.png"
    if not cv2.imwrite(str(png), image):
        raise CalibrationError(f"{png}: could not write image")
    return ImageCheck(name, error_px, error_mm, str(png))


def summarise(setup: str, images: list[ImageCheck], rejected: list[tuple[str, str]], max_rms_px: float,
              max_rms_mm: float) -> VerifyReport:
    """The report over ``images``: RMS and worst figures, and whether they call for recalibration."""
    px = np.array([i.error_px for i in images])
    mm = np.array([i.error_mm for i in images])
    rms_px, rms_mm = float(np.sqrt(np.mean(px ** 2))), float(np.sqrt(np.mean(mm ** 2)))
    reasons = []
    if rms_px > max_rms_px:
        reasons.append(f"predicted corners {rms_px:.2f} px RMS from the detected ones (limit {max_rms_px} px)")
    if rms_mm > max_rms_mm:
        reasons.append(f"the board {rms_mm:.2f} mm RMS from where the images see it (limit {max_rms_mm} mm)")
    return VerifyReport(setup, images, rejected, rms_px, rms_mm, float(px.max()), float(mm.max()),
                        bool(reasons), reasons)


#: The PNGs are drawn at least this wide (small images are enlarged so that a pixel of error shows).
_MIN_WIDTH_PX = 1280


def _draw(gray: np.ndarray, detector: BoardDetector, detected_px: np.ndarray, predicted_px: np.ndarray,
          T_camera_base: np.ndarray, T_camera_tcp: np.ndarray, caption: str) -> np.ndarray:
    """The BGR picture: detected corners (green rings), predicted ones (red crosses) joined to them, the
    base axes (0.1 m) and the TCP axes (0.05 m; x red, y green, z blue), a caption and a legend."""
    f = max(1, round(_MIN_WIDTH_PX / gray.shape[1]))
    image = cv2.cvtColor(cv2.resize(gray, None, fx=f, fy=f, interpolation=cv2.INTER_LINEAR), cv2.COLOR_GRAY2BGR)

    def at(p: np.ndarray) -> tuple[int, int]:
        # Pixel centres stay centres when the image is enlarged f times.
        q = np.asarray(p, dtype=float) * f + (f - 1) / 2.0
        return int(round(q[0])), int(round(q[1]))

    for d, p in zip(detected_px, predicted_px, strict=True):
        cv2.line(image, at(d), at(p), _PREDICTED, 1, cv2.LINE_AA)
        cv2.circle(image, at(d), 6, _DETECTED, 2, cv2.LINE_AA)
        cv2.drawMarker(image, at(p), _PREDICTED, cv2.MARKER_CROSS, 12, 2, cv2.LINE_AA)
    _axes(image, detector, T_camera_base, 0.1, "robot base", at)
    _axes(image, detector, T_camera_tcp, 0.05, "TCP", at)
    h = image.shape[0]
    lines = ((caption, (255, 255, 255)), ("o detected corners", _DETECTED),
             ("+ corners predicted by the calibration", _PREDICTED),
             ("axes: x red, y green, z blue", (255, 255, 255)))
    cv2.rectangle(image, (0, h - 26 * len(lines) - 10), (520, h), (40, 40, 40), -1)
    for i, (text, colour) in enumerate(lines):
        cv2.putText(image, text, (10, h - 26 * (len(lines) - i) + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.65, colour, 2,
                    cv2.LINE_AA)
    return image


def _axes(image: np.ndarray, detector: BoardDetector, T_camera_frame: np.ndarray, length_m: float, label: str,
          at) -> None:
    """A frame's axes where they lie in front of the camera (a frame behind it is not drawn)."""
    pts = np.array([[0.0, 0.0, 0.0], [length_m, 0, 0], [0, length_m, 0], [0, 0, length_m]])
    if np.any(apply(T_camera_frame, pts)[:, 2] <= 0.05):
        return
    px = detector.project(T_camera_frame, pts)
    if np.any(np.abs(px) > 4 * max(detector.intrinsics.width, detector.intrinsics.height)):
        return
    for k in range(3):
        cv2.arrowedLine(image, at(px[0]), at(px[k + 1]), _AXES[k], 3, cv2.LINE_AA, tipLength=0.15)
    o = at(px[0])
    cv2.putText(image, label, (o[0] + 8, o[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(image, label, (o[0] + 8, o[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (255, 255, 255), 2, cv2.LINE_AA)


def print_verify_table(report: VerifyReport) -> None:
    print(f"setup {report.setup}: {len(report.images)} images, {len(report.samples_rejected)} rejected")
    for name, reason in report.samples_rejected:
        print(f"  rejected {name}: {reason}")
    print(f"{'sample':<28}{'error_px':>10}{'error_mm':>10}  png")
    for i in report.images:
        print(f"{i.name:<28}{i.error_px:>10.3f}{i.error_mm:>10.3f}  {i.png}")
    print(f"{'RMS':<28}{report.rms_px:>10.3f}{report.rms_mm:>10.3f}")
    print(f"{'max':<28}{report.max_px:>10.3f}{report.max_mm:>10.3f}")
    verdict = "; ".join(report.reasons) if report.recalibrate else "no, the calibration fits the images"
    print(f"recalibrate: {verdict}")
