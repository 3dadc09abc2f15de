"""``deftrack-calibrate capture``: move the robot through views of the board and record each image with
the pose the controller reports, as a dataset folder (:mod:`calibration.dataset`).

Auto poses follow easy_handeye's set: from the start pose, rotations of +-``rotation_deg`` about each tool
axis (about a pivot ``pivot_m`` along the tool z axis, so the board stays in view) and translations of
+-``translation_m`` along each base axis; more poses combine two rotations with a translation. Each pose is
checked for reach, joint limits and joint excursion with the guidance kinematics before the arm moves.
A view in which the board is not found is dropped together with its pose.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import yaml

from calibration.board import BoardSpec, load_board
from calibration.capture_options import CaptureOptions
from calibration.dataset import DatasetWriter
from calibration.detect import BoardDetector
from calibration.realsense_camera import RealSenseCalibrationCamera
from calibration.sim_camera import RobotSimCamera, SimCamera
from calibration.synthetic import cell_around_robot, default_board, default_intrinsics
from deftrack.core.errors import CalibrationError
from deftrack.core.frames import Intrinsics
from deftrack.core.transforms import invert, make_transform, pose_vector_to_matrix, rotvec_to_matrix
from deftrack.core.yamlio import read_yaml
from robot.base import PathSegment, Robot
from robot.config import RobotConfig
from robot.factory import make_robot
from robot.kinematics import URKinematics
from robot.reach import walk_line

log = logging.getLogger(__name__)

#: The move to each view is checked at samples this far apart (m, rad).
_CHECK_STEP_M, _CHECK_STEP_RAD = 0.01, 0.05
#: A larger joint change between neighbouring samples is a change of arm configuration (rad).
_MAX_SAMPLE_STEP_RAD = 0.5


class CaptureCamera(Protocol):
    """A camera for calibration: ``grab(frames)`` returns an (H, W) uint8 grey image averaged over frames."""

    intrinsics: Intrinsics

    def grab(self, frames: int = 1) -> np.ndarray: ...


@dataclass
class CaptureResult:
    folder: Path
    stored: int = 0
    dropped: int = 0
    skipped: int = 0


def auto_poses(T_base_tcp: np.ndarray, count: int, rotation_deg: float, translation_m: float,
               pivot_m: float) -> list[np.ndarray]:
    """``count`` target TCP poses (4, 4) around ``T_base_tcp``, the start pose first."""
    a = np.radians(rotation_deg)
    pivot = make_transform(np.eye(3), [0.0, 0.0, pivot_m])

    def rotated(rotvec_tool: np.ndarray) -> np.ndarray:
        # Turn about the pivot on the tool z axis, in tool axes.
        return T_base_tcp @ pivot @ make_transform(rotvec_to_matrix(rotvec_tool), np.zeros(3)) @ invert(pivot)

    def shifted(T: np.ndarray, d_base: np.ndarray) -> np.ndarray:
        out = T.copy()
        out[:3, 3] += d_base
        return out

    axes = np.eye(3)
    poses = [T_base_tcp.copy()]
    poses += [rotated(s * a * axes[i]) for i in range(3) for s in (1.0, -1.0)]
    poses += [shifted(T_base_tcp, s * translation_m * axes[i]) for i in range(3) for s in (1.0, -1.0)]
    # More poses: two rotations at once (at 70 % so the board stays in view), with half a translation.
    combos = itertools.cycle(itertools.product([(0, 1), (0, 2), (1, 2)], [(1, 1), (1, -1), (-1, 1), (-1, -1)]))
    k = 0
    while len(poses) < count:
        (i, j), (si, sj) = next(combos)
        rv = 0.7 * a * (si * axes[i] + sj * axes[j])
        d = 0.5 * translation_m * axes[k % 3] * (1 if (k // 3) % 2 == 0 else -1)
        poses.append(shifted(rotated(rv), d))
        k += 1
    return poses[:count]


def check_reachable(kin: URKinematics, q_from: np.ndarray, T_from: np.ndarray, T_to: np.ndarray,
                    q_start: np.ndarray, max_excursion_rad: float) -> tuple[np.ndarray | None, str]:
    """(joints at ``T_to``, "") when the linear move from ``T_from`` is reachable inside the joint limits
    without a configuration jump and no joint leaves ``q_start`` by more than ``max_excursion_rad``;
    else (None, why)."""
    q = np.asarray(q_from, dtype=float)
    for sample in walk_line(kin, q, T_from, T_to, _CHECK_STEP_M, _CHECK_STEP_RAD):
        if sample.q is None:
            return None, "out of reach"
        if sample.step_rad > _MAX_SAMPLE_STEP_RAD:
            return None, "the arm would change configuration on the way"
        if float(np.max(np.abs(sample.q - q_start))) > max_excursion_rad:
            return None, f"a joint would turn more than {max_excursion_rad:.2f} rad from the start"
        q = sample.q
    return q, ""


def _load_pose_file(path: str) -> list[np.ndarray]:
    p = Path(path)
    data = read_yaml(p, "poses file", CalibrationError)
    if isinstance(data, dict):
        data = data.get("poses")
    if not isinstance(data, list) or not data:
        raise CalibrationError(f"{p}: expected a list of [x, y, z, rx, ry, rz] TCP poses (or 'poses:' with one)")
    out = []
    for i, v in enumerate(data):
        a = np.asarray(v, dtype=float) if isinstance(v, list) else np.zeros(0)
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise CalibrationError(f"{p}: poses[{i}]: expected 6 numbers [x, y, z, rx, ry, rz], got {v!r}")
        out.append(pose_vector_to_matrix(a))
    return out


def capture(robot: Robot, camera: CaptureCamera, board: BoardSpec, folder: str | Path, options: CaptureOptions,
            T_flange_tcp: np.ndarray | None = None, wait_for_operator: Callable[[int], bool] | None = None
            ) -> CaptureResult:
    """Record a dataset with a connected ``robot``. ``T_flange_tcp`` (default identity) is made the active TCP
    and written to the dataset. ``wait_for_operator(i)`` (manual mode) returns False to finish."""

    T_flange_tcp = np.eye(4) if T_flange_tcp is None else np.asarray(T_flange_tcp, dtype=float)
    robot.set_tcp(T_flange_tcp)
    detector = BoardDetector(board, camera.intrinsics)
    writer = DatasetWriter(folder, options.setup, board, camera.intrinsics, T_flange_tcp)
    result = CaptureResult(Path(folder))

    def take() -> None:
        time.sleep(options.settle_s)
        image = camera.grab(options.frames)
        T_reported = robot.get_tcp_pose()
        det, why = detector.detect(image)
        if det is None:
            result.dropped += 1
            log.warning("view %d dropped: %s", result.stored + result.dropped, why)
            return
        writer.add(image, T_reported)
        result.stored += 1
        log.info("sample %d stored (%d corners)", result.stored, len(det.ids))

    if options.poses == "manual":
        if wait_for_operator is None:
            raise CalibrationError("manual capture needs an operator (run it in a terminal)")
        i = 0
        while wait_for_operator(i):
            take()
            i += 1
        return result

    kin = URKinematics(options.model, T_flange_tcp)
    q_start = robot.get_joints()
    T_start = robot.get_tcp_pose()
    if options.poses == "auto":
        pivot = options.pivot_m if options.pivot_m is not None else (0.0 if options.setup == "eye_to_hand" else 0.4)
        targets = auto_poses(T_start, options.count, options.rotation_deg, options.translation_m, pivot)
    else:
        targets = _load_pose_file(options.poses)
    for i, T_target in enumerate(targets):
        T_now, q_now = robot.get_tcp_pose(), robot.get_joints()
        q, why = check_reachable(kin, q_now, T_now, T_target, q_start, options.max_joint_excursion_rad)
        waypoints = [T_target]
        if q is None and not np.allclose(T_now, T_start, atol=1e-6):
            # Try again through the start pose.
            q_mid, why = check_reachable(kin, q_now, T_now, T_start, q_start, options.max_joint_excursion_rad)
            if q_mid is not None:
                q, why = check_reachable(kin, q_mid, T_start, T_target, q_start, options.max_joint_excursion_rad)
                waypoints = [T_start, T_target]
        if q is None:
            result.skipped += 1
            log.warning("pose %d skipped: %s", i, why)
            continue
        move = robot.move_path([PathSegment(waypoints, options.speed_mps, options.accel_mps2, name=f"view {i}")])
        if not move.ok:
            raise CalibrationError(f"move to pose {i} failed: {move.reason}")
        take()
    return result


def write_sim_truth(folder: str | Path, cell: object) -> None:
    """Store a simulated cell's ground truth next to its dataset (``sim_truth.yaml``)."""
    doc = {"setup": cell.setup}
    for name in ("T_base_camera", "T_flange_board", "T_flange_camera", "T_base_board"):
        T = getattr(cell, name)
        if T is not None:
            doc[name] = [[float(v) for v in row] for row in T]
    (Path(folder) / "sim_truth.yaml").write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def capture_from_cli(robot_backend: str, host: str | None, camera_kind: str, out: str | Path,
                     options: CaptureOptions, board_path: str | None = None,
                     tcp_offset: list[float] | None = None) -> CaptureResult:
    """What ``deftrack-calibrate capture`` runs: builds the robot and the camera, then :func:`capture`.

    With the ``sim`` camera the cell is laid out around the robot's start pose (see
    :func:`calibration.synthetic.cell_around_robot`) and its truth is written to ``sim_truth.yaml``.
    """

    board = load_board(board_path) if board_path else default_board()
    cfg = RobotConfig(backend=robot_backend, model=options.model, host=host or "127.0.0.1",
                      tcp_offset=(0.0,) * 6)
    with make_robot(cfg, robot_backend, host) as robot, contextlib.ExitStack() as stack:
        robot.set_tcp(np.eye(4))
        T_base_flange_start = robot.get_tcp_pose()
        if camera_kind == "sim":
            cell = cell_around_robot(options.setup, T_base_flange_start, board)
            if tcp_offset is None and options.setup == "eye_to_hand":
                # Turn about the board's centre so it stays in view.
                T_flange_tcp = cell.T_flange_board @ make_transform(np.eye(3), board.center_board_m)
            else:
                T_flange_tcp = pose_vector_to_matrix(tcp_offset or [0.0] * 6)
            T_tcp_flange = invert(T_flange_tcp)
            camera = RobotSimCamera(SimCamera(cell, board, default_intrinsics(), seed=options.seed),
                                    lambda: robot.get_tcp_pose() @ T_tcp_flange)
        elif camera_kind == "realsense":

            camera = stack.enter_context(RealSenseCalibrationCamera())
            T_flange_tcp = pose_vector_to_matrix(tcp_offset or [0.0] * 6)
            cell = None
        else:
            raise CalibrationError(f"camera: expected 'realsense' or 'sim', got {camera_kind!r}")

        def ask(i: int) -> bool:
            answer = input(f"sample {i + 1}: move the arm, then press Enter (q then Enter to finish) ")
            return answer.strip().lower() != "q"

        result = capture(robot, camera, board, out, options, T_flange_tcp, ask)
        if cell is not None:
            write_sim_truth(out, cell)
    return result
