"""The ``ur`` backend (URRobot over the real ur_rtde 1.6.5 client) against the emulator in a child process."""

from __future__ import annotations

import _thread
import socket
import threading
import time

import numpy as np
import pytest

from deftrack.core.transforms import make_transform, pose_vector_to_matrix, rotvec_to_matrix
from robot.arm_lock import ArmBusy
from robot.base import ConnectionLost, PathSegment, ProtectiveStop, RobotError
from robot.config import RobotConfig
from robot.emulator.process import EmulatorProcess
from robot.moves import JointMove
from robot.ur_backend import WATCHDOG_HZ, URRobot, build_movel_path
from tests.helpers import distance_to_polyline

pytestmark = pytest.mark.timeout(60, method="thread")

HOST = "127.0.0.31"
TCP_OFFSET = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def emulator():
    with EmulatorProcess(host=HOST) as emu:
        yield emu


@pytest.fixture(scope="module")
def robot(emulator):
    arm = URRobot(RobotConfig(backend="ur", host=HOST, tcp_offset=TCP_OFFSET, connect_timeout_s=3.0))
    arm.connect()
    yield arm
    arm.disconnect()


@pytest.fixture
def ready(emulator, robot):
    """A robot at rest with no fault, whatever the previous test left."""
    emulator.clear_faults()
    deadline = time.monotonic() + 2.0
    while robot.state().safety_mode != "normal" and time.monotonic() < deadline:
        time.sleep(0.01)
    return robot


def square_path(T_start: np.ndarray, side_m: float, depth_m: float) -> list[np.ndarray]:
    """Waypoints (4, 4): a square in the base xy plane, then down by ``depth_m``, same orientation."""
    offsets = [(side_m, 0, 0), (side_m, side_m, 0), (0, side_m, 0), (0, side_m, -depth_m)]
    waypoints = []
    for d in offsets:
        T = T_start.copy()
        T[:3, 3] += d
        waypoints.append(T)
    return waypoints


def test_build_movel_path_rows_and_blend_clamping():
    T0 = make_transform(rotvec_to_matrix([0, np.pi, 0]), [0.3, 0.1, 0.2])
    wps = square_path(T0, 0.01, 0.002)
    rows = build_movel_path([PathSegment(wps, 0.05, 0.5, blend_m=0.004), PathSegment([T0], 0.1, 1.0)])
    assert len(rows) == 5 and all(len(r) == 9 for r in rows)
    assert np.allclose(pose_vector_to_matrix(rows[0][:6]), wps[0], atol=1e-12)
    assert rows[0][6:8] == [0.05, 0.5]
    # Blends are clamped to 45 % of the neighbouring segments; the segment's last waypoint has none.
    assert rows[0][8] == pytest.approx(0.004)
    assert rows[2][8] == pytest.approx(0.45 * 0.002)
    assert rows[3][8] == 0.0 and rows[4][8] == 0.0
    with pytest.raises(ValueError, match="segment 0 .* speed_mps"):
        build_movel_path([PathSegment(wps, 0.0, 0.5)])
    with pytest.raises(ValueError, match="segment 1 waypoint 0"):
        build_movel_path([PathSegment(wps, 0.1, 0.5), PathSegment([np.eye(3)], 0.1, 0.5)])


def test_reads_joints_and_tcp_pose_with_the_configured_tcp(emulator, ready):
    q = ready.get_joints()
    state = emulator.state()
    assert np.allclose(q, state["q"], atol=1e-9)
    assert np.allclose(state["tcp_offset"], TCP_OFFSET, atol=1e-12)
    assert np.allclose(ready.get_tcp_pose(), pose_vector_to_matrix(state["tcp_pose"]), atol=1e-9)
    s = ready.state()
    assert s.connected and s.robot_mode == "running" and s.safety_mode == "normal" and s.program_running


def test_multi_waypoint_linear_path_follows_the_polyline(emulator, ready):
    T_start = ready.get_tcp_pose()
    wps = square_path(T_start, 0.03, 0.01)
    n_motions = len(emulator.motions())
    result = ready.move_path([PathSegment(wps, speed_mps=0.25, accel_mps2=2.5, blend_m=0.002, name="square")])
    assert result.ok, result.reason
    assert not result.stopped and result.waypoints_done == len(wps)
    motions = emulator.motions()
    assert len(motions) == n_motions + 1
    motion = motions[-1]
    assert motion["kind"] == "move_path" and motion["end_reason"] == "done" and len(motion["targets"]) == 4
    samples = np.array(motion["samples"])
    vertices = np.array([T_start[:3, 3]] + [T[:3, 3] for T in wps])
    assert distance_to_polyline(samples[:, 1:4], vertices).max() < 1e-3
    assert np.linalg.norm(samples[-1, 1:4] - wps[-1][:3, 3]) < 1e-4
    assert np.linalg.norm(result.final_T_base_tcp[:3, 3] - wps[-1][:3, 3]) < 1e-4
    assert result.extra["final_error_m"] < 1e-4 and result.extra["final_error_deg"] < 1e-3
    # Every corner was visited (the path is not cut short or straightened).
    for corner in vertices[1:]:
        assert np.linalg.norm(samples[:, 1:4] - corner, axis=1).min() < 1e-3
    # Orientation stayed the commanded one.
    assert np.allclose(samples[:, 4:7], samples[0, 4:7], atol=1e-6)
    back = ready.move_path([PathSegment([T_start], 0.25, 2.5)])
    assert back.ok, back.reason


def test_set_tcp_changes_the_reported_and_moved_point(emulator, ready):
    T_base_tcp_old = ready.get_tcp_pose()
    T_flange_tcp_old = pose_vector_to_matrix(TCP_OFFSET)
    T_base_flange = T_base_tcp_old @ np.linalg.inv(T_flange_tcp_old)
    T_flange_tcp_new = make_transform(rotvec_to_matrix([0.0, 0.0, 0.3]), [0.01, -0.02, 0.2])
    try:
        ready.set_tcp(T_flange_tcp_new)
        assert any(c["name"] == "set_tcp" for c in emulator.commands())
        expected = T_base_flange @ T_flange_tcp_new
        # The first pose read after set_tcp returns is already the new TCP's.
        assert np.allclose(ready.get_tcp_pose(), expected, atol=1e-6)
        # A move now places the new TCP on the target.
        target = expected.copy()
        target[:3, 3] += (0.0, 0.02, 0.0)
        result = ready.move_path([PathSegment([target], 0.25, 2.5)])
        assert result.ok, result.reason
        assert np.linalg.norm(np.array(emulator.motions()[-1]["samples"][-1][1:4]) - target[:3, 3]) < 1e-6
        back = ready.move_path([PathSegment([expected], 0.25, 2.5)])
        assert back.ok
    finally:
        ready.set_tcp(T_flange_tcp_old)


def test_protective_stop_mid_path_stops_the_arm_and_reports_it(emulator, ready):
    T_start = ready.get_tcp_pose()
    T_end = T_start.copy()
    T_end[:3, 3] += (0.08, 0.0, 0.0)
    emulator.inject_protective_stop(at_fraction=0.5)
    result = ready.move_path([PathSegment([T_end], speed_mps=0.2, accel_mps2=2.0)])
    assert not result.ok and result.stopped
    assert "protective stop" in result.reason
    samples = np.array(emulator.motions()[-1]["samples"])
    assert emulator.motions()[-1]["end_reason"] == "protective_stop"
    travelled = samples[-1, 1] - T_start[0, 3]
    assert 0.04 <= travelled < 0.05   # half way plus the braking distance, far from the end
    assert result.final_T_base_tcp is not None
    assert abs(result.final_T_base_tcp[0, 3] - samples[-1, 1]) < 1e-4
    assert ready.state().safety_mode == "protective_stop"
    # The next move is refused with a clear message until the stop is unlocked.
    with pytest.raises(ProtectiveStop, match="protective stop.*unlock"):
        ready.move_path([PathSegment([T_start], 0.2, 2.0)])
    emulator.request("unlock_protective_stop")
    time.sleep(0.05)
    recovered = ready.move_path([PathSegment([T_start], 0.25, 2.5)])
    assert recovered.ok, recovered.reason


def test_stop_from_another_thread_issues_stopl(emulator, ready):
    T_start = ready.get_tcp_pose()
    T_end = T_start.copy()
    T_end[:3, 3] += (0.0, 0.1, 0.0)
    seen = {}

    def operator() -> None:
        seen["state"] = ready.state()      # readable while the arm moves
        ready.stop()

    timer = threading.Timer(0.2, operator)
    timer.start()
    result = ready.move_path([PathSegment([T_end], speed_mps=0.1, accel_mps2=1.0)])
    timer.join()
    assert seen["state"].moving and seen["state"].program_running
    assert not result.ok and result.stopped and "stopped by request" in result.reason
    # The watchdog is set after every script upload; apart from it, move_path then the stopl.
    names = [c["name"] for c in emulator.commands() if c["name"] != "set_watchdog"]
    assert names[-2:] == ["move_path", "stopl"]
    motion = emulator.motions()[-1]
    assert motion["end_reason"] == "stopl"
    travelled = motion["samples"][-1][2] - T_start[1, 3]
    assert 0.005 < travelled < 0.05
    back = ready.move_path([PathSegment([T_start], 0.25, 2.5)])
    assert back.ok, back.reason


def test_emergency_stop_after_a_delay_is_reported(emulator, ready):
    T_start = ready.get_tcp_pose()
    T_end = T_start.copy()
    T_end[:3, 3] += (0.0, 0.0, -0.06)
    emulator.inject_emergency_stop(after_s=0.15)
    result = ready.move_path([PathSegment([T_end], speed_mps=0.2, accel_mps2=2.0)])
    assert not result.ok and result.stopped and "emergency stop" in result.reason
    motion = emulator.motions()[-1]
    assert motion["end_reason"] == "emergency_stop"
    assert motion["end_t"] - motion["start_t"] == pytest.approx(0.15 + 0.02, abs=0.03)  # + braking
    assert ready.state().safety_mode == "robot_emergency_stop"
    with pytest.raises(ProtectiveStop, match="robot emergency stop"):
        ready.move_path([PathSegment([T_start], 0.2, 2.0)])
    emulator.clear_faults()
    time.sleep(0.05)
    assert ready.move_path([PathSegment([T_start], 0.25, 2.5)]).ok


def test_ctrl_c_during_a_move_stops_the_arm_and_propagates(emulator, ready):
    T_start = ready.get_tcp_pose()
    T_end = T_start.copy()
    T_end[:3, 3] += (-0.1, 0.0, 0.0)
    timer = threading.Timer(0.2, _thread.interrupt_main)
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        ready.move_path([PathSegment([T_end], speed_mps=0.1, accel_mps2=1.0)])
    timer.join()
    assert [c["name"] for c in emulator.commands()][-1] == "stopl"
    deadline = time.monotonic() + 1.0
    while emulator.motions()[-1]["end_t"] is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert emulator.motions()[-1]["end_reason"] == "stopl"
    assert not ready.state().moving
    assert ready.move_path([PathSegment([T_start], 0.25, 2.5)]).ok


def test_dropped_connection_mid_path_is_reported():
    host = "127.0.0.32"
    with EmulatorProcess(host=host) as emu:
        arm = URRobot(RobotConfig(backend="ur", host=host, connect_timeout_s=3.0))
        arm.connect()
        try:
            T_end = arm.get_tcp_pose()
            T_end[:3, 3] += (0.05, 0.0, 0.0)
            # Refuse reconnection for a while, as a cable pulled out would.
            emu.inject_drop_connections(after_s=0.2, refuse_s=2.0)
            result = arm.move_path([PathSegment([T_end], speed_mps=0.05, accel_mps2=0.5)])
            assert not result.ok and result.stopped
            assert result.reason.startswith("connection lost")
            assert "reconnected: the arm is stopped at [" in result.reason, result.reason
            assert not arm.is_connected
            # The controller's watchdog stopped the arm, not a client command: read it from the record.
            motion = emu.motions()[-1]
            events = emu.events()
            dropped_t = next(e["t"] for e in events if e["event"] == "connections_dropped")
            watchdog = next(e for e in events if e["event"] == "watchdog")
            assert motion["end_reason"] == "watchdog"
            assert watchdog["last_write_t"] <= dropped_t
            assert watchdog["gap_s"] <= 1.0 / WATCHDOG_HZ + 0.02
            # Stopping from 0.05 m/s at the program stop's 4 m/s^2 takes 12.5 ms after the watchdog fires.
            assert motion["end_t"] - watchdog["t"] <= 0.05 / 4.0 + 0.002
            travelled_m = motion["samples"][-1][1] - motion["samples"][0][1]
            assert travelled_m < 0.05 - 0.01   # far from the end of the path
            assert result.final_T_base_tcp is not None
            assert abs(result.final_T_base_tcp[0, 3] - motion["samples"][-1][1]) < 1e-4
            with pytest.raises(ConnectionLost, match="lost"):
                arm.get_tcp_pose()
        finally:
            arm.disconnect()


def test_unreachable_host_fails_fast_with_a_clear_message():
    arm = URRobot(RobotConfig(backend="ur", host="127.0.0.39", connect_timeout_s=1.0))
    t0 = time.monotonic()
    with pytest.raises(RobotError, match=r"robot at 127\.0\.0\.39 unreachable \(no answer on port 30004"):
        arm.connect()
    assert time.monotonic() - t0 < 1.5
    assert not arm.is_connected


def test_silent_host_times_out_instead_of_hanging():
    # A listener that accepts but never answers: the client itself would wait forever.
    listener = socket.socket()
    listener.bind(("127.0.0.38", 30004))
    listener.listen(1)
    try:
        arm = URRobot(RobotConfig(backend="ur", host="127.0.0.38", connect_timeout_s=0.5))
        t0 = time.monotonic()
        with pytest.raises(RobotError, match=r"unreachable \(no answer on port 30004 within 0.5 s\)"):
            arm.connect()
        assert time.monotonic() - t0 < 1.5
    finally:
        listener.close()


@pytest.mark.parametrize(
    ("host", "kwargs", "error", "message"),
    [
        ("127.0.0.33", {"power_off": True}, RobotError, r"127\.0\.0\.33 is not powered on \(robot mode POWER_OFF\)"),
        ("127.0.0.34", {"local_control": True}, RobotError, r"is in local control: switch the teach pendant"),
    ],
)
def test_wrong_mode_gives_a_clear_error(host, kwargs, error, message):
    with EmulatorProcess(host=host, **kwargs) as emu:
        arm = URRobot(RobotConfig(backend="ur", host=host, connect_timeout_s=2.0))
        with pytest.raises(error, match=message):
            arm.connect()
        assert not arm.is_connected
        if kwargs.get("power_off"):
            emu.inject_protective_stop()
            emu.set_robot_mode("running")
            with pytest.raises(ProtectiveStop, match="is in a protective stop"):
                arm.connect()


def test_every_script_has_the_watchdog_before_its_path_starts(emulator, ready):
    # A moveL path, then a movePath with a joint move: each call uploads a new control script. Each of
    # them has the watchdog from its start, before the command that starts its path; the backend sets it
    # again after the call.
    emulator.request("clear")
    T_start = ready.get_tcp_pose()
    q_start = ready.get_joints()
    T_end = T_start.copy()
    T_end[:3, 3] += (0.0, 0.0, 0.01)
    assert ready.move_path([PathSegment([T_end], 0.25, 2.5)]).ok
    assert ready.move_path([JointMove([q_start], 1.0, 2.0), PathSegment([T_start], 0.25, 2.5)]).ok
    events = emulator.events()
    started = [e for e in events if e["event"] == "program_started"]
    commands = [e for e in events if e["event"] == "command" and e["name"] in ("move_path", "set_watchdog")]
    assert [e["path_targets"] for e in started] == [1, 2]
    for k, program in enumerate(started):
        assert program["watchdog_hz"] == WATCHDOG_HZ
        after = [e for e in commands if e["t"] >= program["t"]
                 and (k + 1 == len(started) or e["t"] < started[k + 1]["t"])]
        # (then, before the next call, the relaxed watchdog for the upload)
        assert [e["name"] for e in after[:2]] == ["move_path", "set_watchdog"]
        assert after[1]["min_frequency_hz"] == WATCHDOG_HZ
    assert not [e for e in events if e["event"] == "watchdog"], [   # kicked all along
        e for e in events if e["event"] in ("program_started", "program_stopped", "watchdog")
        or e["event"] == "command" and e["name"] != "cmd_11"]
    info = ready.info()
    assert info["backend"] == "ur" and info["host"] == HOST and info["model"] == "ur5e"
    assert info["version"].startswith("URSoftware 5.11.1") and info["serial"] == "20185500000"
    assert info["controller_model"] == "UR5"


def test_one_run_owns_the_arm(emulator, robot):
    # The module's robot holds the arm: a second one in any process is refused by the lock.
    second = URRobot(RobotConfig(backend="ur", host=HOST, connect_timeout_s=2.0))
    with pytest.raises(ArmBusy, match=r"the arm at 127\.0\.0\.31 is in use by pid \d+"):
        second.connect()
    assert not second.is_connected


def test_refuses_an_arm_another_client_drives():
    import rtde_control  # noqa: PLC0415  (hardware SDK)

    host = "127.0.0.81"
    with EmulatorProcess(host=host) as emu:
        other = rtde_control.RTDEControlInterface(host)   # a client that is not deftrack
        try:
            pose = list(emu.state()["tcp_pose"])
            far = [pose[0] + 0.1, *pose[1:]]
            assert other.moveL([[*far, 0.02, 0.5, 0.0]], True)
            time.sleep(0.3)
            arm = URRobot(RobotConfig(backend="ur", host=host, connect_timeout_s=2.0))
            with pytest.raises(ArmBusy, match=r"is busy \(runtime state playing, .*TCP speed 20\.0 mm/s\)"):
                arm.connect()
            # Refused before a control interface existed: the other client's path runs on.
            assert emu.state()["moving"]
            events = emu.events()
            last_start = max(i for i, e in enumerate(events) if e["event"] == "program_started")
            assert not [e for e in events[last_start:] if e["event"] == "program_stopped"]
            assert not arm.is_connected and not arm._arm_lock
            other.stopL(2.0)
        finally:
            other.disconnect()
