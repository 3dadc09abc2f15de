"""What a fresh ``deftrack-calibrate`` process loads: solve, check and verify of a sample set need numpy,
OpenCV and YAML, not the robot's kinematics (Pinocchio, coal, numba), SciPy, or the camera and recording
readers (pyrealsense2, rosbags), which cost about a second of start-up (see ``calibration.cli.COMMAND_MODULES``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[2]
#: Top-level modules a solve, check or verify of a sample set must not load.
NOT_NEEDED = ("scipy", "numba", "pinocchio", "coal", "pyrealsense2", "rosbags")

#: Runs ``deftrack-calibrate`` with argv[1] (JSON list) in this fresh process, then prints its exit code and
#: the top-level modules loaded.
_RUN_MAIN = """
import json, sys
from calibration.cli import main
code = main(json.loads(sys.argv[1]))
print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def _fresh(argv: list[str], cwd: Path) -> tuple[int, set[str]]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", _RUN_MAIN, json.dumps(argv)], env=env, capture_output=True,
                         text=True, timeout=150, cwd=cwd, check=True)
    out = json.loads(run.stdout.strip().splitlines()[-1])
    return out["code"], set(out["modules"])


def test_solve_check_and_verify_load_nothing_they_do_not_use(small_set, tmp_path) -> None:
    folder, _ = small_set
    calib = tmp_path / "calib.yaml"
    code, solve_modules = _fresh(["solve", str(folder), "--out", str(calib), "--json"], tmp_path)
    assert code == 0 and calib.is_file()
    code, check_modules = _fresh(["check", str(folder), "--calibration", str(calib), "--json"], tmp_path)
    assert code == 0
    code, verify_modules = _fresh(["verify", str(folder), "--calibration", str(calib), "--out",
                                   str(tmp_path / "pngs"), "--json"], tmp_path)
    assert code == 0 and len(list((tmp_path / "pngs").glob("*.png"))) == 8
    for name, modules in (("solve", solve_modules), ("check", check_modules), ("verify", verify_modules)):
        assert {"numpy", "cv2", "yaml", "calibration"} <= modules, name
        assert not modules & set(NOT_NEEDED), f"{name} loaded {sorted(modules & set(NOT_NEEDED))}"


def test_the_hover_test_loads_the_robot(tmp_path) -> None:
    # The check above would pass on a process that never got as far: the hover test's module does load
    # the robot's kinematics, in the same kind of process.
    run = subprocess.run([sys.executable, "-c", "import sys, calibration.commands.hover; "
                                               "print(sorted({m.split('.')[0] for m in sys.modules}))"],
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=150,
                         cwd=tmp_path, check=True)
    assert "'pinocchio'" in run.stdout and "'numba'" in run.stdout
