"""deftrack-guide end to end on synthetic scenes with known geometry: dry runs, the simulated robot, the
real ur_rtde client against the UR controller emulator, faults and bad input."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from deftrack.cli.guide import build_parser, main
from deftrack.config import Config
from deftrack.core.cli import join_pose_values
from deftrack.core.errors import DeftrackError
from deftrack.core.transforms import invert
from deftrack.guide import run_guide
from deftrack.synthetic.scene import SceneSpec
from robot.cell_geometry import D415_BODY_M
from robot.config import ObstacleConfig
from robot.sim import SimRobot
from tests.helpers import demo_cell_emulator, distance_to_polyline

SLANTED = SceneSpec(width=640, height=480, groove="line", groove_angle_deg=15.0, groove_depth_m=0.010, seed=11)


def run_cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


class HeldSim:
    """A robot factory that hands out one SimRobot and keeps it, so a test can read what it did."""

    def __init__(self, fault: tuple[str, float] | None = None):
        self.robot: SimRobot | None = None
        self.fault = fault

    def __call__(self, cfg, backend=None, host=None):
        self.robot = SimRobot(cfg)
        if self.fault is not None:
            kind, at_s = self.fault
            getattr(self.robot, f"inject_{kind}")(at_s)
        return self.robot


def test_dry_run_json_path_within_1p5_mm_of_the_true_groove(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=4)
    calib = make_calibration(truth.T_base_camera)
    code, out, err = run_cli([rec, "--calibration", calib, "--json", "--runs-dir", tmp_path / "runs"], capsys)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1
    doc = json.loads(lines[0])
    assert doc["executed"] is False and doc["task"] == "cut" and doc["frame"] == 3
    names = [p["name"] for p in doc["poses"]]
    assert names[:2] == ["approach", "start"] and names[-2:] == ["end", "retreat"]
    assert set(names[2:-2]) == {"path"} and len(names) > 10
    assert all(c["ok"] for c in doc["checks"]) and {c["name"] for c in doc["checks"]} >= {
        "workspace", "table", "speed", "reach", "joint_limits", "start_distance"}
    path = np.array(doc["path_base_m"])
    err_m = distance_to_polyline(path, truth.centreline_base_m)
    assert err_m.mean() < 0.0015, f"mean {err_m.mean() * 1000:.2f} mm"
    # The path spans the groove across the sponge top (0.12 m along the sponge, 15 deg slant).
    assert np.linalg.norm(path[-1] - path[0]) > 0.09
    # The cut runs cut_depth_m below the surface along the tool z (into the object).
    start = np.array(doc["poses"][1]["pose"][:3])
    assert distance_to_polyline(start[None] + [0, 0, 0.010], truth.centreline_base_m)[0] < 0.002


def test_dry_run_moves_nothing_and_prints_a_table(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=3)
    held = HeldSim()
    run = run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), runs_dir=tmp_path, robot_factory=held)
    assert run.ok and not run.executed and run.outcome == "dry_run"
    assert len(held.robot.trajectory.t_s) == 0, "a dry run must not move the robot"
    code, out, _ = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--runs-dir", tmp_path],
                           capsys)
    assert code == 0
    assert "approach" in out and "retreat" in out and "[  ok] reach" in out and "nothing moved" in out


def test_execute_mark_on_sim_tcp_within_2_mm_of_the_true_groove(make_recording, make_calibration, tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=3)
    held = HeldSim()
    run = run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), task="mark", execute=True,
                    runs_dir=tmp_path, robot_factory=held)
    assert run.ok and run.executed and run.outcome == "done", run.message
    xyz = held.robot.trajectory.xyz_m
    on_surface = np.abs(xyz[:, 2] - truth.sponge_top_z_m) < 0.0005
    assert on_surface.sum() > 100
    err_m = distance_to_polyline(xyz[on_surface], truth.centreline_base_m)
    assert err_m.max() < 0.002, f"max {err_m.max() * 1000:.2f} mm"
    assert err_m.mean() < 0.0015
    # It passes through the retreat pose above the end of the groove, then returns to where it started.
    retreat = run.trajectory.poses[-1][1][:3, 3]
    assert np.linalg.norm(xyz - retreat, axis=1).min() < 1e-4
    assert np.abs(held.robot.trajectory.q[-1] - np.array(Config().robot.sim_start_joints)).max() < 1e-9
    assert [m["kind"] for m in run.to_dict()["moves"]] == ["joint", "linear", "linear", "linear", "joint"]


def test_eye_in_hand_calibration_gives_the_same_path(make_recording, make_eye_in_hand_calibration, tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=2)
    calib, T_base_flange = make_eye_in_hand_calibration(truth.T_base_camera)
    run = run_guide(str(rec), Config(), calib, runs_dir=tmp_path, robot_factory=HeldSim(),
                    T_base_flange_capture=T_base_flange)
    assert run.ok
    assert np.allclose(run.T_base_camera, truth.T_base_camera, atol=1e-9)
    assert distance_to_polyline(run.path_base_m, truth.centreline_base_m).mean() < 0.0015


def test_the_camera_on_the_flange_hitting_an_obstacle_fails_before_anything_moves(make_recording,
                                                                                  make_eye_in_hand_calibration,
                                                                                  tmp_path):
    """Eye in hand: the D415 rides on the flange (at the calibrated T_flange_camera) and is what would hit a
    fixture placed where the camera body passes on the joint approach; the arm and tool stay clear of it."""
    rec, truth = make_recording(SLANTED, n_frames=2)
    calib, T_base_flange = make_eye_in_hand_calibration(truth.T_base_camera)
    clear = run_guide(str(rec), Config(), calib, runs_dir=tmp_path, robot_factory=HeldSim(),
                      T_base_flange_capture=T_base_flange)
    assert clear.ok
    # Where the camera body is halfway along the approach (the joint move's midpoint), from the kinematics.
    q0 = np.array(Config().robot.sim_start_joints)
    q1 = np.array(clear.to_dict()["moves"][0]["targets"][-1]["joints_rad"])
    T_flange_camera = invert(T_base_flange) @ truth.T_base_camera
    T_camera = clear.kin.fk(0.5 * (q0 + q1)) @ T_flange_camera
    centre = T_camera[:3, 3] - T_camera[:3, 2] * 0.5 * D415_BODY_M[2]  # the body's centre, behind the lens

    def with_fixture(at):
        cfg = Config()
        cfg.safety.obstacles = (ObstacleConfig(name="fixture", center_m=tuple(float(v) for v in at),
                                               size_m=(0.03, 0.03, 0.03)),)
        return cfg

    held = HeldSim()
    run = run_guide(str(rec), with_fixture(centre), calib, execute=True, runs_dir=tmp_path, robot_factory=held,
                    T_base_flange_capture=T_base_flange)
    assert not run.ok and not run.executed and run.outcome == "checks_failed"
    assert held.robot is None or len(held.robot.trajectory.t_s) <= 1, "nothing moved"
    failed = {c.name: c.detail for c in run.checks if not c.ok}
    assert set(failed) == {"collision"}, failed
    assert failed["collision"].startswith("move 0 (current -> approach), ")
    assert 'camera overlaps obstacle "fixture"' in failed["collision"]
    # The same fixture 0.4 m further along base y, away from the arm's path: the plan passes.
    moved = run_guide(str(rec), with_fixture(centre + np.array([0.0, 0.4, 0.0])), calib, runs_dir=tmp_path,
                      robot_factory=HeldSim(), T_base_flange_capture=T_base_flange)
    assert moved.ok, [c.detail for c in moved.checks if not c.ok]


def test_protective_stop_mid_path_on_sim_is_reported(make_recording, make_calibration, tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=2)
    held = HeldSim(fault=("protective_stop", 2.0))
    run = run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), execute=True,
                    runs_dir=tmp_path, robot_factory=held)
    assert run.executed and not run.ok and run.outcome == "stopped"
    assert "protective stop" in run.message
    assert held.robot.trajectory.t_s[-1] < 2.1
    record = json.loads(open(run.record_path).read())
    assert record["outcome"] == "stopped" and record["executed"] is True


def test_target_outside_the_workspace_moves_nothing_and_names_the_waypoint(make_recording, make_calibration,
                                                                           tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=2)
    cfg = Config()
    cfg.safety.workspace_max_m = (0.8, 0.8, 0.06)  # the approach, 5 cm above the surface, is above this
    held = HeldSim()
    run = run_guide(str(rec), cfg, make_calibration(truth.T_base_camera), execute=True, runs_dir=tmp_path,
                    robot_factory=held)
    assert not run.ok and not run.executed and run.outcome == "checks_failed"
    failed = {c.name: c.detail for c in run.checks if not c.ok}
    assert set(failed) == {"workspace"}
    assert "waypoint 0 (approach)" in failed["workspace"] and "above the workspace maximum" in failed["workspace"]
    assert len(held.robot.trajectory.t_s) == 0


def test_target_out_of_reach_moves_nothing(make_recording, make_calibration, tmp_path, capsys):
    far = SceneSpec(width=640, height=480, groove="line", groove_depth_m=0.01, sponge_center_xy_m=(1.2, 0.0))
    rec, truth = make_recording(far, n_frames=2)
    cfg_path = tmp_path / "cell.yaml"
    cfg_path.write_text("safety:\n  workspace_min_m: [-2, -2, -0.05]\n  workspace_max_m: [2, 2, 1]\n"
                        "  max_start_distance_m: 2.0\n")
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--config", cfg_path,
                              "--execute", "--yes", "--json", "--runs-dir", tmp_path / "runs"], capsys)
    assert code == 1
    doc = json.loads(out)
    assert doc["executed"] is False
    failed = {c["name"]: c["detail"] for c in doc["checks"] if not c["ok"]}
    assert "reach" in failed and "waypoint" in failed["reach"]


def test_no_deformation_found_moves_nothing_and_says_so(make_recording, make_calibration, tmp_path, capsys):
    flat = SceneSpec(width=640, height=480, groove="none", seed=5)
    rec, truth = make_recording(flat, n_frames=2)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--execute", "--yes",
                              "--runs-dir", tmp_path], capsys)
    assert code == 1
    assert "no deformation found in frame 1" in out and "nothing moves" in out


def test_missing_and_invalid_calibration_are_one_line_errors(make_recording, tmp_path, capsys):
    rec, _ = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", tmp_path / "nope.yaml", "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0 and "nope.yaml: calibration file not found" in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("setup: eye_to_hand\nT_base_camera: [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    code, out, err = run_cli([rec, "--calibration", bad, "--runs-dir", tmp_path], capsys)
    assert code == 2 and "bad.yaml: T_base_camera: rotation part is not orthonormal" in err
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("setup: eye_on_hand\n")
    code, out, err = run_cli([rec, "--calibration", wrong, "--runs-dir", tmp_path], capsys)
    assert code == 2 and "setup: expected 'eye_to_hand' or 'eye_in_hand'" in err
    code, out, err = run_cli([rec, "--runs-dir", tmp_path], capsys)
    assert code == 2 and "--calibration: required" in err
    code, out, err = run_cli([rec, "--calibration", bad, "--frame", "x", "--runs-dir", tmp_path], capsys)
    assert code == 2 and "--frame" in err


def test_run_record_is_complete_and_atomic(make_recording, make_calibration, tmp_path):
    import hashlib

    rec, truth = make_recording(SLANTED, n_frames=2)
    calib = make_calibration(truth.T_base_camera)
    runs = tmp_path / "runs"
    run = run_guide(str(rec), Config(), calib, runs_dir=runs, robot_factory=HeldSim())
    stem = run.record_path.split("/")[-1][: -len(".json")]
    assert sorted(f.name for f in runs.iterdir()) == sorted(
        f"{stem}{end}" for end in (".json", "_frame.jpg", "_preview.png", "_profile.png")
    ), "the record and its pictures, no temporary files left behind"
    record = json.loads((runs / f"{stem}.json").read_text())
    assert record["calibration"]["sha256"] == hashlib.sha256(calib.read_bytes()).hexdigest()
    assert record["config"]["trajectory"]["task"] == "cut"
    assert record["tracker_result"]["found"] is True
    assert record["poses"] and record["checks"] and record["executed"] is False
    assert np.allclose(record["T_base_camera"], truth.T_base_camera, atol=1e-8)


# ---- the real ur_rtde client against the UR controller emulator (a separate process) -------------------

@pytest.fixture
def emulator():
    with demo_cell_emulator("127.0.0.41", 30141) as emu:
        yield emu


@pytest.mark.timeout(120)
def test_execute_through_the_emulator_with_the_real_ur_rtde_client(make_recording, make_calibration, tmp_path,
                                                                   emulator):
    rec, truth = make_recording(SLANTED, n_frames=2)
    cfg = Config()
    cfg.trajectory.cut_speed_mps = 0.05
    run = run_guide(str(rec), cfg, make_calibration(truth.T_base_camera), task="mark", execute=True,
                    robot_backend="ur", host=emulator.host, runs_dir=tmp_path)
    assert run.ok and run.outcome == "done", run.message
    samples = np.array([s for m in emulator.motions() for s in m["samples"]])
    xyz = samples[:, 1:4]
    on_surface = np.abs(xyz[:, 2] - truth.sponge_top_z_m) < 0.0005
    assert on_surface.sum() > 50
    err_m = distance_to_polyline(xyz[on_surface], truth.centreline_base_m)
    assert err_m.max() < 0.002, f"max {err_m.max() * 1000:.2f} mm"


@pytest.mark.timeout(120)
def test_protective_stop_through_the_emulator(make_recording, make_calibration, tmp_path, emulator, capsys):
    rec, truth = make_recording(SLANTED, n_frames=2)
    emulator.inject_protective_stop(at_fraction=0.5)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--robot", "ur",
                              "--host", emulator.host, "--execute", "--yes", "--json", "--runs-dir", tmp_path], capsys)
    assert code == 1
    doc = json.loads(out)
    assert doc["executed"] is True and doc["outcome"] == "stopped" and "protective" in doc["message"]


@pytest.mark.timeout(120)
def test_dropped_connection_through_the_emulator(make_recording, make_calibration, tmp_path, emulator):
    import threading

    rec, truth = make_recording(SLANTED, n_frames=2)

    def drop_when_moving():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if emulator.state().get("moving"):
                time.sleep(0.3)
                emulator.drop_connections(refuse_s=2.0)
                return
            time.sleep(0.05)

    dropper = threading.Thread(target=drop_when_moving, daemon=True)
    dropper.start()
    try:
        run = run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), execute=True,
                        robot_backend="ur", host=emulator.host, runs_dir=tmp_path)
        outcome, message = run.outcome, run.message
    except Exception as exc:  # a lost connection may also surface as a robot error
        outcome, message = "error", str(exc)
    dropper.join(5)
    assert outcome in ("stopped", "error")
    assert "connection" in message.lower()


@pytest.mark.timeout(60)
def test_robot_unreachable_is_a_clear_error(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--robot", "ur",
                              "--host", "127.0.0.59", "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == ""
    assert "127.0.0.59" in err and err.strip().count("\n") == 0


@pytest.mark.timeout(120)
def test_ctrl_c_during_a_move_stops_the_arm(make_recording, make_calibration, tmp_path, emulator):
    rec, truth = make_recording(SLANTED, n_frames=2)
    cmd = [sys.executable, "-c", "import sys; from deftrack.cli.guide import main; sys.exit(main())",
           str(rec), "--calibration", str(make_calibration(truth.T_base_camera)), "--robot", "ur",
           "--host", emulator.host, "--execute", "--yes", "--runs-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not emulator.state().get("moving"):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the arm never started moving"
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted (Ctrl-C): the arm was stopped at tool tip x" in err and "(robot base frame)" in err
    names = [c["name"] for c in emulator.commands()]
    assert "stopl" in names
    assert not emulator.state()["moving"]
    last = emulator.motions()[-1]
    assert last["end_reason"] in ("stopl", "program_stopped")


def test_unwritable_runs_dir_fails_before_anything_moves(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    not_a_folder = tmp_path / "runs"
    not_a_folder.write_text("a file where the runs folder should be\n")
    held = HeldSim()
    with pytest.raises(DeftrackError, match="runs: cannot write run records"):
        run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), execute=True,
                  runs_dir=not_a_folder, robot_factory=held)
    assert held.robot is None, "the robot was connected although no run record could be written"
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--execute", "--yes",
                              "--runs-dir", not_a_folder], capsys)
    assert code == 2 and out == "" and err.strip().count("\n") == 0
    assert not_a_folder.read_text() == "a file where the runs folder should be\n"


def test_negative_frame_index_is_a_usage_error(make_recording, make_calibration, tmp_path, capsys):
    rec, truth = make_recording(SLANTED, n_frames=1)
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--frame", "-1",
                              "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == ""
    assert "--frame: expected a frame index (0, 1, ...) or 'last', got '-1'" in err


def test_ctrl_c_before_any_motion_is_recorded(make_recording, make_calibration, tmp_path):
    rec, truth = make_recording(SLANTED, n_frames=1)

    def interrupted_while_connecting(cfg, backend=None, host=None):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_guide(str(rec), Config(), make_calibration(truth.T_base_camera), execute=True, runs_dir=tmp_path,
                  robot_factory=interrupted_while_connecting)
    (record,) = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert record["outcome"] == "interrupted" and record["executed"] is False
    assert record["message"] == "interrupted (Ctrl-C) before any motion"


def test_paper_mode_cannot_guide(make_recording, make_calibration, tmp_path, capsys):
    """The paper's method fits no surface, so cut depth and tool direction would be guesses: refused."""
    rec, truth = make_recording(SLANTED, n_frames=1)
    cfg = tmp_path / "paper.yaml"
    cfg.write_text("tracker:\n  mode: paper\n")
    code, out, err = run_cli([rec, "--calibration", make_calibration(truth.T_base_camera), "--config", cfg,
                              "--execute", "--yes", "--runs-dir", tmp_path], capsys)
    assert code == 2 and "tracker.mode: deftrack-guide needs 'surface'" in err


def test_eye_in_hand_recording_with_its_capture_flange_pose(make_recording, make_calibration, tmp_path, capsys):
    """A recording taken with the arm elsewhere: the flange pose at capture time places the camera."""
    from deftrack.core.transforms import make_transform, matrix_to_pose_vector
    from deftrack.synthetic.scene import SceneSpec as Spec

    cfg = Config()
    sim = SimRobot(cfg.robot)
    sim.connect()
    T_base_flange_now = sim.get_tcp_pose() @ invert(cfg.robot.T_flange_tcp)
    T_base_flange_capture = make_transform(np.eye(3), [0.0, 0.05, 0.0]) @ T_base_flange_now
    T_flange_camera = invert(T_base_flange_now) @ SLANTED.resolved_T_base_camera()
    spec = Spec(width=640, height=480, T_base_camera=T_base_flange_capture @ T_flange_camera, groove="line",
                groove_angle_deg=15.0, groove_depth_m=0.010, sponge_center_xy_m=(0.45, 0.05), seed=12)
    rec, truth = make_recording(spec, n_frames=1)
    calib = make_calibration(T_flange_camera, setup="eye_in_hand")
    pose = ",".join(f"{v:.9f}" for v in matrix_to_pose_vector(T_base_flange_capture))
    code, out, err = run_cli([rec, "--calibration", calib, "--capture-flange-pose", pose, "--json",
                              "--runs-dir", tmp_path], capsys)
    assert code == 0, err
    path = np.array(json.loads(out)["path_base_m"])
    assert distance_to_polyline(path, truth.centreline_base_m).mean() < 0.0015
    # Without it the flange pose now would place the camera 5 cm off, and the path with it: refused.
    code, out, err = run_cli([rec, "--calibration", calib, "--json", "--runs-dir", tmp_path], capsys)
    assert code == 2 and out == "" and err.strip().count("\n") == 0
    assert "eye_in_hand calibration on a recording needs --capture-flange-pose" in err
    code, out, err = run_cli([rec, "--calibration", calib, "--capture-flange-pose", "1,2,3",
                              "--runs-dir", tmp_path], capsys)
    assert code == 2 and "--capture-flange-pose: expected 6 numbers x,y,z,rx,ry,rz" in err


def test_a_capture_flange_pose_with_a_negative_first_number_is_read() -> None:
    args = build_parser().parse_args(join_pose_values(["rec.db3", "--calibration", "c.yaml",
                                                       "--capture-flange-pose", "-0.4,0.1,0.5,3.14,0,0"]))
    assert args.capture_flange_pose == "-0.4,0.1,0.5,3.14,0,0"
