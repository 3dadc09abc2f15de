"""deftrack-guide in the cell: implausible plans refused before anything moves, the plan shown before the
first motion, a run record that says what was driven, and the pictures and replay of every run."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from deftrack.cli.guide import main
from deftrack.config import Config
from deftrack.core.errors import DeftrackError
from deftrack.core.transforms import invert, make_transform, rotvec_to_matrix
from deftrack.guide import PHYSICS_CHECKS, GuideHooks, Outcome, run_guide
from deftrack.output.replay import read_replay
from deftrack.synthetic.scene import SceneSpec
from robot.sim import SimRobot
from tests.helpers import demo_cell_emulator, distance_to_polyline

SLANTED = SceneSpec(width=640, height=480, groove="line", groove_angle_deg=15.0, groove_depth_m=0.010, seed=11)
PLAUSIBILITY = ("tool_direction", "approach_above", "surface_height", "camera_pose", "on_top_face")


def run_cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


class HeldSim:
    """A robot factory that hands out one SimRobot and keeps it, so a test can read what it did."""

    def __init__(self):
        self.robot: SimRobot | None = None

    def __call__(self, cfg, backend=None, host=None):
        self.robot = SimRobot(cfg)
        return self.robot


def _moved(held: HeldSim) -> int:
    """Samples of executed motion in the simulated robot's record (0: it never moved)."""
    return 0 if held.robot is None else len(held.robot.trajectory.t_s)


# ---- plausibility before physics ------------------------------------------------------------------

def _flipped(T_base_camera: np.ndarray) -> np.ndarray:
    """The whole camera pose turned half a turn about the base x axis: under the table, looking up."""
    return make_transform(rotvec_to_matrix([np.pi, 0.0, 0.0]), [0.0, 0.0, 0.0]) @ T_base_camera


@pytest.mark.parametrize("wrong", ["flipped", "inverted"])
def test_an_implausible_calibration_is_refused_before_the_physics_and_nothing_moves(
        wrong, make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    T = _flipped(truth.T_base_camera) if wrong == "flipped" else invert(truth.T_base_camera)
    calib = make_calibration(T)
    held = HeldSim()
    run = run_guide(str(rec), Config(), calib, execute=True, runs_dir=tmp_path, robot_factory=held)
    assert run.outcome == Outcome.CHECKS_FAILED and not run.executed and not run.ok
    assert _moved(held) == 0, "an implausible plan moved the arm"
    failed = {c.name for c in run.checks if not c.ok}
    assert failed and failed <= set(PLAUSIBILITY), failed
    assert [c.name for c in run.checks] == list(PLAUSIBILITY), "the physics checks must not have run"
    assert run.not_run == list(PHYSICS_CHECKS)
    assert run.message.startswith("the plan is implausible, nothing moved:")
    if wrong == "flipped":
        assert "tool_direction" in failed and "upwards" in next(c.detail for c in run.checks
                                                                 if c.name == "tool_direction")
    # The same through the command line: the table and the JSON list every check, the skipped ones too.
    code, out, err = run_cli([rec, "--calibration", calib, "--execute", "--yes", "--json", "--runs-dir", tmp_path],
                             capsys)
    assert code == 1, err
    doc = json.loads(out)
    assert [c["name"] for c in doc["checks"]] == list(PLAUSIBILITY) + list(PHYSICS_CHECKS)
    assert all(c["ok"] is None and c["detail"].startswith("not run: the plan is implausible")
               for c in doc["checks"][len(PLAUSIBILITY):])
    record = json.loads(open(doc["record_path"]).read())
    assert record["executed"] is False and record["outcome"] == "checks_failed"
    code, out, err = run_cli([rec, "--calibration", calib, "--runs-dir", tmp_path], capsys)
    assert code == 1 and "[skip] reach" in out and "[FAIL]" in out


def test_a_millimetre_calibration_is_refused_at_load_before_any_connection(make_recording, make_calibration,
                                                                           tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    T_mm = truth.T_base_camera.copy()
    T_mm[:3, 3] *= 1000.0
    calib = make_calibration(T_mm)
    held = HeldSim()
    with pytest.raises(DeftrackError, match="translations must be in metres"):
        run_guide(str(rec), Config(), calib, execute=True, runs_dir=tmp_path, robot_factory=held)
    assert held.robot is None, "the robot was connected for a calibration in millimetres"
    code, out, err = run_cli([rec, "--calibration", calib, "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == "" and err.strip().count("\n") == 0 and "not millimetres" in err


def test_eye_in_hand_on_a_recording_without_its_capture_pose_is_refused(make_recording,
                                                                        make_eye_in_hand_calibration,
                                                                        tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    calib, _ = make_eye_in_hand_calibration(truth.T_base_camera)
    held = HeldSim()
    with pytest.raises(DeftrackError, match="needs --capture-flange-pose"):
        run_guide(str(rec), Config(), calib, execute=True, runs_dir=tmp_path, robot_factory=held)
    assert held.robot is None
    code, out, err = run_cli([rec, "--calibration", calib, "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 2 and err.strip().count("\n") == 0
    assert "an eye_in_hand calibration on a recording needs --capture-flange-pose" in err


def test_a_plausible_plan_runs_every_check_in_order(make_recording, make_calibration, tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=2)
    run = run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), runs_dir=tmp_path,
                    robot_factory=HeldSim())
    assert run.ok and run.not_run == []
    assert [c.name for c in run.checks] == list(PLAUSIBILITY) + list(PHYSICS_CHECKS)


# ---- the operator sees the plan first -------------------------------------------------------------

def test_the_plan_is_shown_before_the_first_motion_and_a_no_moves_nothing(make_recording, make_calibration,
                                                                          tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=2)
    calib = make_calibration(truth.T_base_camera)
    seen = []

    def confirm_no(run):
        seen.append((_moved(held), len(run.checks), run.files.get("preview")))
        return False

    held = HeldSim()
    run = run_guide(str(rec), Config(), calib, execute=True, runs_dir=tmp_path, robot_factory=held,
                    hooks=GuideHooks(confirm=confirm_no, confirmed_by="operator at the terminal"))
    assert seen and seen[0][0] == 0 and seen[0][1] == len(PLAUSIBILITY) + len(PHYSICS_CHECKS)
    assert seen[0][2] and cv2.imread(seen[0][2]) is not None, "the preview exists when the operator is asked"
    assert run.outcome == Outcome.DECLINED and not run.executed and _moved(held) == 0
    record = json.loads(open(run.record_path).read())
    assert record["outcome"] == "declined" and record["confirmed_by"] == "operator at the terminal"

    progress = []
    held = HeldSim()
    run = run_guide(str(rec), Config(), calib, execute=True, runs_dir=tmp_path, robot_factory=held,
                    hooks=GuideHooks(confirm=lambda r: _moved(held) == 0, confirmed_by="--yes",
                                     progress=lambda k, n: progress.append((k, n))))
    assert run.outcome == Outcome.DONE and _moved(held) > 0
    assert json.loads(open(run.record_path).read())["confirmed_by"] == "--yes"
    n = len(run.trajectory.poses)
    assert run.waypoint_reached == n
    assert all(b == n for _, b in progress) and [k for k, _ in progress] == sorted(k for k, _ in progress)


def test_execute_without_a_terminal_needs_yes(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--execute",
                              "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == "" and err.strip().count("\n") == 0
    assert "--execute without a terminal to confirm on: add --yes" in err
    assert not list(tmp_path.glob("*.json")), "refused before the run started"


def test_execute_prints_the_plan_once_then_the_outcome(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--task", "mark",
                              "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 0, err
    lines = out.splitlines()
    header = "target poses: tool tip x y z in the robot base frame, mm; tool direction"
    assert lines.count(header) == 1
    done = next(i for i, line in enumerate(lines) if line.startswith("mark executed:"))
    assert done > lines.index(header)
    assert any("pointing down, tilted" in line or "pointing straight down" in line for line in lines)
    assert "robot: simulated robot (ur5e, driven)" in out and " sim " not in out
    assert "preview (the plan on the camera image): " in out


def test_each_move_reports_its_clearance_to_the_cell_and_between_the_arms_own_parts(make_recording,
                                                                                   make_calibration, tmp_path,
                                                                                   capsys):
    """The base and the upper arm sit 33 mm apart whatever the arm does; that must not hide how close each
    move comes to the cell: the dry run's lines and the record's moves and checks carry both apart."""
    rec, truth = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--runs-dir", tmp_path],
                             capsys)
    assert code == 0, err
    (record,) = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    cell_parts = {"table", "camera", "camera_mount", "object"}
    lines = out.splitlines()
    move_lines = lines[next(k for k, x in enumerate(lines) if x.startswith("moves (")) + 1:]
    for i, m in enumerate(record["moves"]):
        assert m["cell_clearance_m"] is not None and m["self_clearance_m"] is not None
        assert m["clearance_m"] == pytest.approx(min(m["cell_clearance_m"], m["self_clearance_m"]), abs=1e-5)
        assert any(f'"{p}"' in m["cell_closest"] or "the object" in m["cell_closest"] for p in cell_parts), m
        assert m["self_closest"].count("_link") + m["self_closest"].count("tool_") == 2, m
        line = move_lines[i]
        assert line.startswith(f"  {i:>3} {m['name']}")
        assert f"cell {m['cell_clearance_m'] * 1000:.0f} mm" in line
        assert f"own {m['self_clearance_m'] * 1000:.0f} mm" in line
    collision = next(c for c in record["checks"] if c["name"] == "collision")
    for c in collision["clearances"]:
        assert c["to_cell"]["other"] in cell_parts and c["to_self"]["other"] not in cell_parts
        assert c["clearance_m"] == min(c["to_cell"]["clearance_m"], c["to_self"]["clearance_m"])
    # The approach's closest approach to the cell is the camera or the table, not the base's 33 mm.
    assert collision["clearances"][0]["to_cell"]["link"] != "base_link"


# ---- the record is the truth ----------------------------------------------------------------------

def test_the_record_holds_the_effective_config_and_named_timings(make_recording, make_calibration, tmp_path,
                                                                 capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--task", "mark",
                              "--execute", "--yes", "--json", "--runs-dir", tmp_path], capsys)
    assert code == 0, err
    record = json.loads(open(json.loads(out)["record_path"]).read())
    assert record["config"]["trajectory"]["task"] == "mark" and record["task"] == "mark"
    robot = record["robot"]
    assert (robot["backend"], robot["driven"], robot["host"], robot["model"]) == ("sim", "simulated robot", None,
                                                                                  "ur5e")
    assert isinstance(robot["controller"], dict) and "serial" not in robot["controller"]
    t = record["timings_ms"]
    assert {"track_ms", "connect_ms", "plan_ms", "checks_ms", "frame_to_first_command_ms", "motion_ms"} <= set(t)
    assert "frame_to_command" not in t and "trajectory" not in t
    # From the frame in memory to the first command: tracking, connecting, planning and checking are in it.
    assert t["frame_to_first_command_ms"] >= t["track_ms"] + t["connect_ms"] + t["plan_ms"] + t["checks_ms"]


@pytest.fixture
def emulator():
    with demo_cell_emulator("127.0.0.43", 30143) as emu:
        yield emu


@pytest.mark.timeout(120)
def test_the_record_names_the_ur_controller_driven(make_recording, make_calibration, tmp_path, emulator, capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--robot", "ur",
                              "--host", emulator.host, "--json", "--runs-dir", tmp_path], capsys)
    assert code == 0, err
    doc = json.loads(out)
    record = json.loads(open(doc["record_path"]).read())
    assert record["config"]["robot"]["backend"] == "ur" and record["config"]["robot"]["host"] == emulator.host
    assert record["robot"]["backend"] == "ur" and record["robot"]["host"] == emulator.host
    assert record["robot"]["driven"] == f"UR arm at {emulator.host}"
    controller = record["robot"]["controller"]
    assert controller.get("version") and controller.get("serial"), controller
    assert emulator.motions() == [], "a dry run against the controller moved it"


def test_a_malformed_host_is_one_line_and_recorded_as_an_error(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--robot", "ur",
                              "--host", "192.168..10", "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == "" and err.strip().count("\n") == 0
    assert "'192.168..10': not an IP address or host name" in err
    (record,) = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert record["outcome"] == "error" and record["executed"] is False


def test_runs_dir_in_a_config_file_is_relative_to_that_file(make_recording, make_calibration, tmp_path,
                                                            monkeypatch, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    cell = tmp_path / "cell"
    cell.mkdir()
    (cell / "deftrack.yaml").write_text("guide:\n  runs_dir: records\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--config",
                              cell / "deftrack.yaml"], capsys)
    assert code == 0, err
    assert len(list((cell / "records").glob("*.json"))) == 1 and not list(elsewhere.iterdir())
    assert f"run record: {cell / 'records'}/" in out
    # Without a config file naming one: the user's data folder, whatever the current folder.
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera)], capsys)
    assert code == 0, err
    assert len(list((tmp_path / "data" / "deftrack" / "runs").glob("*.json"))) == 1


# ---- what the operator sees: preview, profile, show, replay ---------------------------------------

def test_every_run_writes_its_preview_and_show_draws_it_again_identically(make_recording, make_calibration,
                                                                          tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=3)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--json",
                              "--runs-dir", tmp_path / "runs"], capsys)
    assert code == 0, err
    doc = json.loads(out)
    preview, profile = doc["files"]["preview"], doc["files"]["profile"]
    original = cv2.imread(preview)
    assert original is not None and original.shape[1] >= 1280
    assert cv2.imread(profile) is not None
    code, out, err = run_cli(["show", doc["record_path"], "--out", tmp_path / "again.png"], capsys)
    assert code == 0, err
    again = cv2.imread(str(tmp_path / "again.png"))
    assert again.shape == original.shape and np.array_equal(again, original), "show drew a different preview"
    assert "target poses: tool tip x y z in the robot base frame, mm" in out and "dry run" in out
    # The preview was drawn from the data kept in the record: its line is the tracked line (kept to 2
    # decimals in the tracker result).
    record = json.loads(open(doc["record_path"]).read())
    np.testing.assert_allclose(record["preview"]["line_px"], record["tracker_result"]["line_px"], atol=0.006)
    code, out, err = run_cli(["show", tmp_path / "missing.json"], capsys)
    assert code == 2 and "cannot read the run record" in err


def test_guide_rerun_replay_holds_the_plan(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    rrd = tmp_path / "run.rrd"
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--task", "mark",
                              "--execute", "--yes", "--json", "--rerun", rrd, "--runs-dir", tmp_path], capsys)
    assert code == 0, err
    doc = json.loads(out)
    rows = read_replay(rrd)
    strip = np.array(rows["/world/plan/surface_path"][0]["LineStrips3D:strips"][0])
    np.testing.assert_allclose(strip[0], doc["path_base_m"][0], atol=1e-6)
    assert len(rows["/world/camera/image"]) == 1
    poses = [k for k in rows if k.startswith("/world/plan/poses/")]
    assert len(poses) == len(doc["poses"])
    tcp = rows["/world/robot/tcp"]
    assert len(tcp) > 10, "the simulated arm's motion is in the replay"
    assert "ok   tool_direction" in "\n".join(rows["/world/plan/checks"][0]["TextDocument:text"])
    assert distance_to_polyline(np.array(doc["path_base_m"]), truth.centreline_base_m).mean() < 0.0015

