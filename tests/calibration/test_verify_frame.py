"""``deftrack-calibrate verify`` on one frame: of a RealSense recording written by the real pyrealsense2
recorder (synthetic board images of a cell with known truth), at the flange pose given, both set-ups, a
right calibration and one 5 mm / 1 deg off; bad input is one line and exit 2; the live form without a
camera is the source's one-line error."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibration.calib_file import HandEyeCalibration, save_calibration
from calibration.cli import _parser, join_pose_values, main
from calibration.model import CONSTANT_NAME
from calibration.readme_pictures import wrong_by
from calibration.sim_camera import SimCamera
from calibration.synthetic import default_board, default_cell, default_intrinsics, random_views
from deftrack.core.cli import parse_pose
from deftrack.core.frames import RGBDFrame
from deftrack.core.transforms import matrix_to_pose_vector
from deftrack.sources.realsense_live import attached_serials
from deftrack.synthetic.write_realsense import write_realsense_recording

pytestmark = pytest.mark.timeout(240)

FRAMES = 3


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """{setup: (recording, cell, [T_base_flange of each frame])}: three views of the board per set-up, the
    board images rendered with the calibration tests' image noise, written by the RealSense recorder."""
    board, intrinsics = default_board(), default_intrinsics()
    out = {}
    for k, setup in enumerate(("eye_to_hand", "eye_in_hand")):
        cell = default_cell(setup, board)
        camera = SimCamera(cell, board, intrinsics, seed=40 + k, noise_sigma=30.0)
        views = random_views(board, FRAMES, np.random.default_rng(7 + k))
        poses = [cell.T_base_flange_for_view(T) for T in views]
        frames = []
        for i, T_base_flange in enumerate(poses):
            gray = camera.grab(T_base_flange)
            frames.append(RGBDFrame(cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB), np.zeros(gray.shape, np.uint16), 0.001,
                                    intrinsics, 1.0 + i / 30.0, i))
        path = tmp_path_factory.mktemp(setup) / "board.db3"
        assert write_realsense_recording(path, frames) == FRAMES
        out[setup] = (path, cell, poses)
    return out


def _calibration(path, setup: str, cell, X: np.ndarray) -> str:
    Y = cell.T_flange_board if setup == "eye_to_hand" else cell.T_base_board
    save_calibration(path, HandEyeCalibration(setup, X, {CONSTANT_NAME[setup]: Y.tolist(),
                                                         "board": default_board().to_dict()}))
    return str(path)


def _pose_text(T: np.ndarray) -> str:
    return ",".join(f"{v:.9f}" for v in matrix_to_pose_vector(T))


@pytest.mark.parametrize("setup", ["eye_to_hand", "eye_in_hand"])
def test_one_recorded_frame_tells_a_right_from_a_wrong_calibration(recordings, tmp_path, capsys, setup) -> None:
    rec, cell, poses = recordings[setup]
    figures = {}
    for label, X in (("right", cell.X), ("wrong", wrong_by(cell.X))):
        calib = _calibration(tmp_path / f"{label}.yaml", setup, cell, X)
        per_frame = []
        for i, T_base_flange in enumerate(poses):
            out = tmp_path / f"{label}_{i}"
            code = main(["verify", "--calibration", calib, "--recording", str(rec), "--frame", str(i),
                         "--flange-pose", _pose_text(T_base_flange), "--out", str(out), "--json"])
            doc = json.loads(capsys.readouterr().out)
            assert [im["sample"] for im in doc["images"]] == [f"frame_{i:06d}"] and doc["setup"] == setup
            png = cv2.imread(doc["images"][0]["png"])
            assert png is not None and png.shape[1] >= 1280
            per_frame.append((code, doc))
        figures[label] = per_frame
    for code, doc in figures["right"]:
        # The true transform and board pose: the corners to their detection noise (measured 0.15-0.26 px; the
        # robot pose given is the exact one), the board within 0.05-0.35 mm of its PnP pose.
        assert code == 0 and doc["recalibrate"] is False, doc
        assert doc["rms_px"] < 0.4 and doc["rms_mm"] < 0.5, doc
    for code, doc in figures["wrong"]:
        # 5 mm / 1 deg off: measured 12.3-13.7 px and 8.2-10.3 mm in these frames, exit 1. More than over a
        # sample set (about 5 px / 4.5 mm), where the board pose fitted to all images absorbs part of the
        # error; here the board pose is the true one, so all of the 1 deg shows, about 9 mm at 0.5 m.
        assert code == 1 and doc["recalibrate"] is True, doc
        assert 9.0 < doc["rms_px"] < 18.0 and 6.0 < doc["rms_mm"] < 13.0, doc
    right_worst = max(doc["rms_px"] for _, doc in figures["right"])
    wrong_least = min(doc["rms_px"] for _, doc in figures["wrong"])
    assert wrong_least > 10 * right_worst


def test_the_table_for_people_and_the_pose_as_six_numbers(recordings, tmp_path, capsys) -> None:
    rec, cell, poses = recordings["eye_to_hand"]
    calib = _calibration(tmp_path / "c.yaml", "eye_to_hand", cell, cell.X)
    pose = [f"{v:.9f}" for v in matrix_to_pose_vector(poses[2])]
    code = main(["verify", "--calibration", calib, "--recording", str(rec), "--frame", "2", "--flange-pose", *pose,
                 "--out", str(tmp_path / "png")])
    out = capsys.readouterr().out
    assert code == 0 and "recalibrate: no, the calibration fits the images" in out
    assert "frame_000002" in out and (tmp_path / "png" / "verify_frame_000002.png").is_file()


def _one_line_exit_2(argv: list[str], capsys, expected: str) -> None:
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and expected in err[0], err
    assert "Traceback" not in err[0]


def test_bad_input_is_one_line_and_exit_2(recordings, tmp_path, capsys) -> None:
    rec, cell, poses = recordings["eye_in_hand"]
    calib = _calibration(tmp_path / "c.yaml", "eye_in_hand", cell, cell.X)
    pose = _pose_text(poses[0])
    base = ["verify", "--calibration", calib, "--out", str(tmp_path / "png")]
    _one_line_exit_2([*base, "--recording", str(rec), "--frame", "3", "--flange-pose", pose], capsys,
                     f"{rec}: frame 3 is past the end of the recording (3 frames: 0 to 2)")
    _one_line_exit_2([*base, "--recording", str(rec), "--flange-pose", "1,2,3"], capsys,
                     "--flange-pose: expected 6 numbers x,y,z,rx,ry,rz (m, rad, robot base frame), got '1,2,3'")
    _one_line_exit_2([*base, "--recording", str(rec), "--flange-pose", "1,2,3,a,0,0"], capsys,
                     "--flange-pose: expected 6 numbers")
    _one_line_exit_2([*base, "--recording", str(rec)], capsys,
                     "verify on one frame: give the flange pose it was taken at (--flange-pose")
    _one_line_exit_2([*base, str(tmp_path), "--recording", str(rec), "--flange-pose", pose], capsys,
                     "verify: give one of a sample set folder, --recording FILE or --camera realsense (got a sample "
                     "set and --recording)")
    _one_line_exit_2(base, capsys, "verify: give one of a sample set folder, --recording FILE or --camera realsense")
    _one_line_exit_2([*base, "--recording", str(rec), "--frame", "-1", "--flange-pose", pose], capsys,
                     "--frame: expected a frame number 0, 1, ..., got -1")
    _one_line_exit_2([*base, "--recording", str(tmp_path / "none.db3"), "--flange-pose", pose], capsys,
                     "recording not found")
    # A frame without the board: the same recording's camera looking at nothing (an empty grey frame).
    blank = tmp_path / "blank.db3"
    intr = default_intrinsics()
    write_realsense_recording(blank, [RGBDFrame(np.full((intr.height, intr.width, 3), 128, np.uint8),
                                                np.zeros((intr.height, intr.width), np.uint16), 0.001, intr, 1.0, 0)])
    _one_line_exit_2([*base, "--recording", str(blank), "--flange-pose", pose], capsys,
                     "frame_000000: no board in the frame (no ChArUco corners found (0 markers))")
    # A calibration written without the board pose (by hand): one frame cannot be verified against it.
    bare = tmp_path / "bare.yaml"
    save_calibration(bare, HandEyeCalibration("eye_in_hand", cell.X))
    _one_line_exit_2(["verify", "--calibration", str(bare), "--out", str(tmp_path / "png"), "--recording", str(rec),
                      "--flange-pose", pose], capsys, "T_base_board: missing")


def test_the_live_camera_without_a_device_is_the_sources_one_line_error(tmp_path, capsys) -> None:
    if attached_serials():
        pytest.skip("a RealSense camera is attached")
    cell = default_cell("eye_to_hand")
    calib = _calibration(tmp_path / "c.yaml", "eye_to_hand", cell, cell.X)
    _one_line_exit_2(["verify", "--calibration", calib, "--camera", "realsense", "--flange-pose", "0.4,0,0.4,3.1,0,0",
                      "--out", str(tmp_path / "png")], capsys, "no RealSense camera attached")
    # The pose read from the robot instead (the simulated arm here): the camera is still the one missing.
    _one_line_exit_2(["verify", "--calibration", calib, "--camera", "realsense", "--robot", "sim",
                      "--out", str(tmp_path / "png")], capsys, "no RealSense camera attached")


def test_a_pose_with_a_negative_first_number_in_the_comma_form_is_read() -> None:
    argv = ["verify", "--calibration", "c.yaml", "--recording", "r.db3", "--flange-pose",
            "-0.4,0.1,0.5,3.14,0,0", "--tcp-offset", "-0.01,0,0.2,0,0,0", "--out", "o"]
    args = _parser().parse_args(join_pose_values(argv))
    T = parse_pose(args.flange_pose)
    T_tcp = parse_pose(args.frame_tcp_offset, "--tcp-offset")
    assert np.allclose(matrix_to_pose_vector(T), [-0.4, 0.1, 0.5, 3.14, 0, 0], atol=1e-12)
    assert np.allclose(T_tcp[:3, 3], [-0.01, 0.0, 0.2], atol=1e-12)
    # Six words, the first negative, are read as before.
    args = _parser().parse_args(join_pose_values(["verify", "--calibration", "c.yaml", "--flange-pose", "-0.4",
                                                  "0.1", "0.5", "3.14", "0", "0"]))
    assert np.allclose(matrix_to_pose_vector(parse_pose(args.flange_pose)), [-0.4, 0.1, 0.5, 3.14, 0, 0])
