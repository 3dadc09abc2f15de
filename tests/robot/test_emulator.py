"""The UR controller emulator against the real ur_rtde 1.6.5 client (emulator in a child process)."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from robot.emulator.motion import Target, group_targets, make_run
from robot.emulator.process import EmulatorError, EmulatorProcess
from robot.emulator.script import ScriptError, parse_program
from robot.motion import TrapezoidProfile
from robot.ur_backend import control_script

HOST = "127.0.0.11"
START_Q = (0.1, -1.4, 1.5, -1.6, -1.5708, 0.2)

pytestmark = pytest.mark.timeout(60, method="thread")


@pytest.fixture(scope="module")
def emulator():
    with EmulatorProcess(host=HOST, start_joints=START_Q) as emu:
        yield emu


@pytest.fixture(scope="module")
def clients(emulator):
    import rtde_control
    import rtde_receive
    receive = rtde_receive.RTDEReceiveInterface(HOST)
    control = rtde_control.RTDEControlInterface(HOST)
    yield control, receive
    control.stopScript()
    control.disconnect()
    receive.disconnect()


def wait_for(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


# ---- pure parts ------------------------------------------------------------------------------------------
def test_trapezoid_profile_reaches_length_with_bounded_speed():
    for length, v, a in [(0.1, 0.25, 1.2), (0.01, 0.25, 1.2), (0.3, 0.05, 0.5)]:
        p = TrapezoidProfile(length, v, a)
        s_end, v_end = p.at(p.duration)
        assert s_end == pytest.approx(length, abs=1e-12) and v_end == 0.0
        ts = np.linspace(0, p.duration, 2001)
        s, ds = np.array([p.at(t) for t in ts]).T
        assert ds.max() <= v + 1e-12
        assert np.all(np.diff(s) >= -1e-15)
        # The derivative of s matches the reported speed (finite differences).
        assert np.allclose(np.gradient(s, ts)[5:-5], ds[5:-5], atol=a * (ts[1] - ts[0]) * 2)
        # Analytic duration: triangular below v^2/a, trapezoidal above.
        expected = 2 * math.sqrt(length / a) if length < v * v / a else length / v + v / a
        assert p.duration == pytest.approx(expected, rel=1e-9)


def test_blended_targets_form_one_run_through_every_waypoint():
    pts = [(0.1, 0, 0.3, 0, 3.14, 0), (0.1, 0.1, 0.3, 0, 3.14, 0), (0.0, 0.1, 0.3, 0, 3.14, 0)]
    targets = [Target("l", p, 0.1, 1.0, 0.01) for p in pts[:-1]] + [Target("l", pts[-1], 0.1, 1.0, 0.0)]
    assert group_targets(targets) == [[0, 1, 2]]
    run = make_run(np.array([0.0, 0.0, 0.3, 0, 3.14, 0]), targets, [0, 1, 2])
    assert run.length == pytest.approx(0.3, abs=1e-12)
    end, speed, index = run.sample(run.duration + 1.0)
    assert np.allclose(end, pts[-1], atol=1e-9) and speed == 0.0 and index == 2
    # Unblended targets stop at each waypoint: one run each.
    assert group_targets([Target("l", p, 0.1, 1.0, 0.0) for p in pts]) == [[0], [1], [2]]


def test_parse_program_reads_offset_and_injected_path():
    text = (
        "def rtde_control():\n    global reg_offset_float = # float register offset\n"
        "24    global reg_offset_int = # int register offset\n24    global force_mode_type = 2\n"
        "    def exec_move_path():\n        # inject move path\n"
        "\tsignal_async_progress(0)\n\tmovel(p[0.1,0.2,0.3,0,3.14,0], a=1.2, v=0.25, r=0.005)\n"
        "\tsignal_async_progress(1)\n\tmovel(p[0.2,0.2,0.3,0,3.14,0], a=0.5, v=0.1, r=0)\n"
        "        signal_async_operation_finished()\n    end\nend\n"
    )
    program = parse_program(text)
    assert program.name == "rtde_control" and program.reg_offset_int == 24
    assert [t.pose[0] for t in program.path] == [0.1, 0.2]
    assert (program.path[0].speed, program.path[0].accel, program.path[0].blend_m) == (0.25, 1.2, 0.005)
    with pytest.raises(ScriptError, match="6 numbers"):
        parse_program(text.replace("p[0.1,0.2,0.3,0,3.14,0]", "p[0.1,0.2]"))


def test_parse_program_reads_a_watchdog_set_as_the_program_starts():
    # Only a call of the program's own body before its main loop runs as the program starts; the control
    # script's command 35 (inside a function and an if) runs only when the client asks for it.
    text = (
        "def rtde_control():\n    global reg_offset_int = # int register offset\n0\n"
        "    def process_cmd(cmd):\n        if cmd == 35:\n"
        '            rtde_set_watchdog("input_int_register_0", 10.0, "stop")\n        end\n    end\n'
        "    thread t():\n        while True:\n            sync()\n        end\n    end\n"
        "{start}        keep_running = True\n        while keep_running:\n"
        '            if keep_running:\n                rtde_set_watchdog("input_int_register_0", 2, "stop")\n'
        "            end\n            sync()\n        end\n{after}end\n"
    )
    assert parse_program(text.format(start="", after="")).start_watchdog is None
    after = '        rtde_set_watchdog("input_int_register_0", 4.0, "stop")\n'
    assert parse_program(text.format(start="", after=after)).start_watchdog is None   # after the loop
    start = '        rtde_set_watchdog("input_int_register_24", 4.0, "stop")  # as it starts\n'
    assert parse_program(text.format(start=start, after="")).start_watchdog == ("input_int_register_24", 4.0)
    with pytest.raises(ScriptError, match="action 'pause' is not supported"):
        parse_program(text.format(start=start.replace('"stop"', '"pause"'), after=""))


def test_real_control_scripts_start_with_or_without_a_watchdog():
    # The text ur_rtde 1.6.5 sends for controller 5.11 (its ScriptClient), as is and as the ur backend
    # uploads it: only the backend's has a watchdog from its start.
    import script_client  # noqa: PLC0415  (hardware SDK)

    builtin = "def rtde_control():\n" + script_client.ScriptClient(HOST, 5, 11).getScript() + "end\n"
    assert parse_program(builtin).start_watchdog is None
    ours = parse_program(control_script(HOST, "URSoftware 5.11.1.108318 (Mar 06 2023)", 4.0))
    assert ours.name == "rtde_control" and ours.start_watchdog == ("input_int_register_0", 4.0)


# ---- on the wire ---------------------------------------------------------------------------------------
def test_receive_interface_reads_start_joints_and_consistent_tcp(emulator):
    import rtde_receive
    receive = rtde_receive.RTDEReceiveInterface(HOST)
    try:
        assert np.allclose(receive.getActualQ(), START_Q, atol=1e-9)
        assert np.allclose(receive.getActualTCPPose(), emulator.state()["tcp_pose"], atol=1e-9)
        assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1
        assert receive.getSafetyStatusBits() == 1
        assert receive.getJointMode() == [253] * 6
        assert len(receive.getActualToolAccelerometer()) == 3
        # UR5e at zero joints: flange at (a2 + a3, -(d4 + d6), d1 - d5) from the published DH table.
        emulator.set_joints([0.0] * 6)
        expected = (-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997)
        assert wait_for(lambda: np.allclose(receive.getActualTCPPose()[:3], expected, atol=1e-4))
        emulator.set_joints(START_Q)
        t0 = receive.getTimestamp()
        time.sleep(0.2)
        assert receive.getTimestamp() - t0 == pytest.approx(0.2, abs=0.05)
    finally:
        receive.disconnect()


def test_control_interface_connects_and_runs_its_program(emulator, clients):
    control, receive = clients
    assert control.isConnected() and control.isProgramRunning()
    # The receive connection's data can trail the control connection's by a few ms: poll.
    assert wait_for(lambda: receive.getRuntimeState() == 2, 1.0)
    names = [e["command"] for e in emulator.events() if e["event"] == "dashboard"]
    assert "PolyscopeVersion" in names and "get serial number" in names
    # Not 127.0.0.1, so the client asks about remote control.
    assert "is in remote control" in names
    assert any(e["event"] == "program_started" and e["program"] == "rtde_control" for e in emulator.events())


def test_dashboard_client_answers(emulator):
    import dashboard_client
    dash = dashboard_client.DashboardClient(HOST)
    dash.connect()
    try:
        assert dash.isInRemoteControl()
        assert "5.11" in dash.polyscopeVersion()
        assert dash.robotmode() == "Robotmode: RUNNING"
        assert dash.safetystatus() == "Safetystatus: NORMAL"
        assert dash.getSerialNumber().isdigit()
    finally:
        dash.disconnect()


def test_sync_movel_follows_a_trapezoid_on_the_line(emulator, clients):
    control, receive = clients
    start = np.array(receive.getActualTCPPose())
    target = start.copy()
    target[:3] += (0.04, -0.02, 0.01)
    length, v, a = float(np.linalg.norm(target[:3] - start[:3])), 0.25, 1.2
    t0 = time.monotonic()
    assert control.moveL(target.tolist(), v, a)
    elapsed = time.monotonic() - t0
    expected_s = 2 * math.sqrt(length / a)          # triangular profile: length < v^2 / a
    assert elapsed == pytest.approx(expected_s, abs=0.1)
    motion = emulator.motions()[-1]
    assert motion["kind"] == "movel" and motion["end_reason"] == "done"
    samples = np.array(motion["samples"])
    assert samples[-1, 0] - samples[0, 0] == pytest.approx(expected_s, abs=0.02)
    direction = (target[:3] - start[:3]) / length
    rel = samples[:, 1:4] - start[:3]
    off_line = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)
    assert off_line.max() < 1e-6
    assert np.allclose(samples[-1, 1:4], target[:3], atol=1e-9)
    assert wait_for(lambda: np.allclose(receive.getActualTCPPose()[:3], target[:3], atol=1e-6))
    # The client only sees the move as done after the "done" handshake: commands in order.
    names = [c["name"] for c in emulator.commands()]
    assert names[-1] == "movel"


def test_protective_stop_stops_program_and_sync_move_returns_false(emulator, clients):
    control, receive = clients
    start = np.array(receive.getActualTCPPose())
    target = start.copy()
    target[0] += 0.08
    emulator.inject_protective_stop(at_fraction=0.4)
    assert control.moveL(target.tolist(), 0.25, 1.2) is False
    # The receive stream can be a few milliseconds behind the control stream.
    assert wait_for(receive.isProtectiveStopped)
    assert receive.getSafetyStatusBits() & 0b100
    assert not control.isProgramRunning()
    # The arm brakes for a few milliseconds after the client has given up on the move.
    assert wait_for(lambda: emulator.motions()[-1]["end_t"] is not None)
    motion = emulator.motions()[-1]
    assert motion["end_reason"] == "protective_stop"
    covered = (motion["samples"][-1][1] - start[0]) / 0.08
    assert 0.4 <= covered < 0.6   # fired at 40 %, then a short braking distance
    # Recovery as the doc prescribes: unlock on the dashboard, re-upload the script.
    import dashboard_client
    dash = dashboard_client.DashboardClient(HOST)
    dash.connect()
    dash.unlockProtectiveStop()
    dash.disconnect()
    assert wait_for(lambda: not receive.isProtectiveStopped())
    assert control.reuploadScript()
    assert wait_for(control.isProgramRunning)
    assert control.moveL(start.tolist(), 0.5, 2.0)


def test_upper_range_registers_and_movej():
    import rtde_control
    import rtde_receive
    host = "127.0.0.13"
    interface = rtde_control.RTDEControlInterface
    flags = interface.FLAG_UPLOAD_SCRIPT | interface.FLAG_UPPER_RANGE_REGISTERS
    with EmulatorProcess(host=host) as emu:
        control = interface(host, 500.0, flags)
        receive = rtde_receive.RTDEReceiveInterface(host, 500.0, [], False, True)
        try:
            programs = [e for e in emu.events() if e["event"] == "program_started"]
            assert programs[-1]["reg_offset_int"] == 24
            q_target = [0.2, -1.4, 1.4, -1.6, -1.5708, 0.3]
            assert control.moveJ(q_target, 1.0, 2.0)
            assert wait_for(lambda: np.allclose(receive.getActualQ(), q_target, atol=1e-9))
            motion = emu.motions()[-1]
            assert motion["kind"] == "movej" and motion["end_reason"] == "done"
            # The largest joint step is 0.3 rad at 1 rad/s, 2 rad/s^2: 0.3 / 1 + 1 / 2 would be the
            # trapezoid; 0.3 < 1^2 / 2 so the profile is triangular, 2 * sqrt(0.3 / 2) s.
            assert motion["end_t"] - motion["start_t"] == pytest.approx(2 * math.sqrt(0.3 / 2), abs=0.02)
            start = np.array(receive.getActualTCPPose())
            target = start.copy()
            target[2] -= 0.03
            assert control.moveL(target.tolist(), 0.25, 1.2)
            assert wait_for(lambda: np.allclose(receive.getActualTCPPose()[:3], target[:3], atol=1e-6))
        finally:
            control.stopScript()
            control.disconnect()
            receive.disconnect()


def test_control_channel_rejects_bad_requests(emulator):
    with pytest.raises(EmulatorError, match="unknown cmd"):
        emulator.request("no_such_command")
    with pytest.raises(EmulatorError, match="at_fraction must be in"):
        emulator.inject_protective_stop(at_fraction=1.5)
    with socket.create_connection((HOST, emulator.control_port), timeout=2) as sock:
        sock.sendall(b"not json\n")
        assert b'"ok": false' in sock.recv(4096)


def test_sigterm_exits_cleanly_and_bad_arguments_are_reported():
    emu = EmulatorProcess(host="127.0.0.12").start()
    proc = emu._proc
    assert proc is not None
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0
    assert time.monotonic() - t0 < 3.0
    emu.stop()
    bad = subprocess.run([sys.executable, "-m", "robot.emulator", "--start-joints", "1,2,3"],
                         capture_output=True, text=True, timeout=20)
    assert bad.returncode == 2 and "expected 6 numbers" in bad.stderr


def test_second_emulator_on_a_busy_address_fails_with_a_clear_error(emulator):
    with pytest.raises(EmulatorError, match="cannot listen on 127.0.0.11"):
        EmulatorProcess(host=HOST).start()


def test_watchdog_stops_the_program_and_the_arm_when_kicks_stop(emulator, clients):
    control, receive = clients
    emulator.clear_faults()
    if not control.isProgramRunning():
        control.reuploadScript()
    pose = receive.getActualTCPPose()
    far = [pose[0] + 0.05, *pose[1:]]
    assert control.moveL(far, 0.05, 0.5, True)
    assert control.setWatchdog(20.0)
    for _ in range(20):              # kicked: the arm moves on
        control.kickWatchdog()
        time.sleep(0.005)
    assert emulator.state()["runtime_state"] == "playing"
    kicked_t = emulator.state()["t"]
    assert wait_for(lambda: not emulator.state()["moving"], 2.0)   # no more kicks
    events = emulator.events()
    fired = [e for e in events if e["event"] == "watchdog"]
    assert len(fired) == 1 and fired[0]["register"] == "input_int_register_0"
    assert fired[0]["min_frequency_hz"] == 20.0 and fired[0]["gap_s"] >= 1.0 / 20.0
    assert fired[0]["last_write_t"] <= kicked_t
    motion = emulator.motions()[-1]
    assert motion["end_reason"] == "watchdog"
    # At rest from 0.05 m/s at the program stop's 4 m/s^2: 12.5 ms after the watchdog fired.
    assert motion["end_t"] - fired[0]["t"] == pytest.approx(0.05 / 4.0, abs=0.003)
    assert emulator.state()["runtime_state"] == "stopped"
    # The record's clock: t0_monotonic + t is this process's time.monotonic() of the same instant.
    state = emulator.state()
    assert abs(state["t0_monotonic"] + state["t"] - time.monotonic()) < 0.5
    assert motion["t0_monotonic"] == state["t0_monotonic"]
    control.reuploadScript()         # a new program starts without a watchdog
    time.sleep(0.2)
    assert control.isProgramRunning()


def test_scheduled_connection_drop_fires_at_its_fraction():
    import rtde_control  # noqa: PLC0415  (hardware SDK)

    host = "127.0.0.82"
    with EmulatorProcess(host=host, start_joints=START_Q) as emu:
        with pytest.raises(EmulatorError, match="fault must be one of"):
            emu.request("inject", fault="meteor")
        control = rtde_control.RTDEControlInterface(host)
        try:
            # Refuse reconnection for longer than the move, so the client gives up (a pulled cable).
            emu.inject_drop_connections(at_fraction=0.5, refuse_s=3.0)
            pose = emu.state()["tcp_pose"]
            assert control.moveL([pose[0] - 0.04, *pose[1:]], 0.1, 1.0, True)
            assert wait_for(lambda: any(e["event"] == "connections_dropped" for e in emu.events()), 3.0)
            fault = next(e for e in emu.events() if e["event"] == "fault" and e["kind"] == "drop_connections")
            assert 0.5 <= fault["fraction"] < 0.55
            # The controller runs on: without a watchdog the arm finishes the move (why the backend sets one).
            assert wait_for(lambda: emu.motions()[-1]["end_t"] is not None, 3.0)
            assert emu.motions()[-1]["end_reason"] == "done"
        finally:
            control.disconnect()


@pytest.mark.parametrize("script", ["builtin", "watchdog_at_start"])
def test_link_dropped_as_a_path_starts(tmp_path, script):
    # moveL(path) ends the running script, uploads the path's and starts the move by command 45; no
    # setWatchdog follows, and the link drops 50 ms into the path (by then the client has seen command 45
    # done: a drop before that leaves the client waiting for it on stale data, up to its 300 s timeout).
    # With ur_rtde's built-in script the path runs to its end; with one that sets the watchdog as it
    # starts, the controller stops it.
    import rtde_control  # noqa: PLC0415  (hardware SDK)

    host, hz = "127.0.0.83", 4.0
    with EmulatorProcess(host=host, start_joints=START_Q) as emu:
        control = rtde_control.RTDEControlInterface(host)
        try:
            if script == "watchdog_at_start":
                path = tmp_path / "rtde_control.script"
                path.write_text(control_script(host, "URSoftware 5.11.1.108318", hz))
                control.setCustomScriptFile(str(path))
                assert wait_for(control.isProgramRunning, 5.0)
            pose = emu.state()["tcp_pose"]
            emu.request("clear")
            emu.inject_drop_connections(after_s=0.05, refuse_s=3.0)
            assert control.moveL([[pose[0] - 0.08, *pose[1:], 0.1, 0.5, 0.0]], True)
            assert wait_for(lambda: emu.motions() and emu.motions()[-1]["end_t"] is not None, 5.0)
            motion, events = emu.motions()[-1], emu.events()
            started = [e for e in events if e["event"] == "program_started"]
            command = next(e for e in events if e["event"] == "command" and e["name"] == "move_path")
            dropped = next(e for e in events if e["event"] == "connections_dropped")
            assert started[-1]["path_targets"] == 1 and started[-1]["t"] < command["t"] < dropped["t"]
            assert not [e for e in events if e["event"] == "command" and e["name"] == "set_watchdog"]
            if script == "builtin":
                assert started[-1]["watchdog_hz"] is None and motion["end_reason"] == "done"
                assert motion["samples"][-1][1] == pytest.approx(pose[0] - 0.08, abs=1e-6)
                return
            assert started[-1]["watchdog_hz"] == hz and motion["end_reason"] == "watchdog"
            fired = next(e for e in events if e["event"] == "watchdog")
            # The last write on the watched register is the client's (command 45, its clear), before the drop.
            assert command["t"] - 0.01 <= fired["last_write_t"] <= dropped["t"]
            assert fired["gap_s"] >= 1.0 / hz
            # At rest from at most 0.1 m/s at the program stop's 4 m/s^2.
            assert motion["end_t"] - fired["t"] <= 0.1 / 4.0 + 0.003
            assert pose[0] - motion["samples"][-1][1] < 0.08 - 0.04   # far from the end of the path
        finally:
            control.disconnect()
