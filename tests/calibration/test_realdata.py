"""The public hand-eye sets: the Franka eye-in-hand set against its published answer, the ROS-Industrial
eye-to-hand set against OpenCV's methods on the same data."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from calibration.dataset import load_dataset
from calibration.solve import SolveOptions, solve_dataset
from deftrack.transforms import invert, transform_error

pytestmark = pytest.mark.timeout(180)

_spec = importlib.util.spec_from_file_location("realdata", Path(__file__).with_name("realdata.py"))
realdata = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(realdata)

OPENCV = ("tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li")


def test_franka_eye_in_hand_reproduces_published(shared_data: Path, tmp_path: Path) -> None:
    src = shared_data / "handeye" / "franka_charuco"
    if not src.is_dir():
        pytest.skip(f"{src} is absent")
    report = solve_dataset(load_dataset(realdata.franka_dataset(src, tmp_path / "franka")))
    assert report.setup == "eye_in_hand" and len(report.samples_used) == 12
    published = np.array(json.loads((src / "calibration_result.json").read_text())["T_cam_gripper"])
    # Their "T_cam_gripper" is OpenCV's cam2gripper: the camera's pose in the gripper frame, i.e. our
    # T_flange_camera (the inverse is 10 cm and 177 deg away).
    dt_m, dr_deg = transform_error(report.methods["daniilidis"].X, published)
    assert dt_m < 1e-3 and dr_deg < 0.2, (dt_m, dr_deg)
    assert transform_error(report.methods["daniilidis"].X, invert(published))[0] > 0.05
    # The chosen solution (a different method) stays close to it; the published answer is itself a
    # solver's output on this set, whose robot poses carry millimetre-level errors.
    dt_m, dr_deg = transform_error(report.X, published)
    assert dt_m < 3.5e-3 and dr_deg < 0.5, (report.method, dt_m, dr_deg)
    assert 2.0 < report.best.scatter_mm < 4.5


def test_ros_industrial_eye_to_hand_scatter_no_worse_than_opencv(shared_data: Path, tmp_path: Path) -> None:
    src = shared_data / "handeye" / "ros_industrial_charuco"
    if not src.is_dir():
        pytest.skip(f"{src} is absent")
    report = solve_dataset(load_dataset(realdata.ros_industrial_dataset(src, tmp_path / "rosi")),
                           SolveOptions(leave_one_out=False))
    assert report.setup == "eye_to_hand"
    # Image 2 shows only 4 corners: rejected with the reason, not used.
    assert [r for n, r in report.samples_rejected if n.endswith("/2.png")] == ["only 4 corners found (need 6)"]
    assert len(report.samples_used) == 15
    scatters = sorted(report.methods[m].scatter_mm for m in OPENCV)
    assert report.best.scatter_mm <= np.median(scatters)
    assert report.best.scatter_mm <= 1.05 * scatters[0]
    assert report.best.reprojection_rms_px < min(report.methods[m].reprojection_rms_px for m in OPENCV)
