"""Fault matrix: ``deftrack-guide demo --robot ur --execute`` as its own process, the real ur_rtde client,
the emulator in another. Each fault hits the one cut at a known phase; what the arm did is read from the
emulator's record of executed motion, never from the tool's output, and the tool's run record must say
the same.

The stated bound (``robot/ur_backend.py``): without kicks the controller's watchdog stops the program
1 / WATCHDOG_HZ (the stall budget) after the last kick, and the arm is at rest v / 4 m/s^2 (the program
stop's deceleration) later. The controller checks once per 2 ms tick; a loaded machine may run a tick late, which the
record shows as a longer gap: TICK_SLACK_S allows for that, nothing else.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deftrack.config import Config
from robot.arm_lock import ArmLock
from robot.emulator.process import EmulatorProcess
from robot.ur_backend import WATCHDOG_HZ

pytestmark = pytest.mark.timeout(240, method="thread")

HOST, CONTROL_PORT = "127.0.0.85", 30185
CUT_SPEED_MPS, APPROACH_SPEED_MPS, ACCEL_MPS2 = 0.04, 0.1, 0.5
PROGRAM_STOP_DECEL_MPS2 = 4.0
FAULT_DECEL_MPS2 = 10.0
TICK_SLACK_S = 0.02
#: The arm rests at most this long after the last watchdog kick (at the fastest speed of the run).
STOP_BOUND_S = 1.0 / WATCHDOG_HZ + APPROACH_SPEED_MPS / PROGRAM_STOP_DECEL_MPS2 + TICK_SLACK_S
#: How long after it was sent the emulator's session thread may stamp a write (s): 88 ms was seen once on
#: this shared machine.
STAMP_LAG_S = 0.1
GUIDE = [sys.executable, "-c", "import sys; from deftrack.cli.guide import main; sys.exit(main())"]
#: The same, loaded first: it says "loaded" and waits for a line on standard input before it runs, so that
#: its start (tens of seconds on a loaded machine) is over before the moment that matters.
GUIDE_LOADED = [sys.executable, "-c", "import sys; from deftrack.cli.guide import main; print('loaded', flush=True); "
                "sys.stdin.readline(); sys.exit(main())"]


@pytest.fixture(scope="module")
def emulator():
    with EmulatorProcess(host=HOST, start_joints=Config().robot.sim_start_joints,
                         control_port=CONTROL_PORT) as emu:
        yield emu


@pytest.fixture
def arm(emulator):
    """The emulator at rest at the start joints, no faults, empty record."""
    deadline = time.monotonic() + 5.0
    while emulator.state()["moving"] and time.monotonic() < deadline:
        time.sleep(0.05)
    emulator.clear_faults()
    emulator.set_joints(Config().robot.sim_start_joints)
    emulator.request("clear")
    return emulator


def write_config(path: Path, cut_speed_mps: float = CUT_SPEED_MPS) -> Path:
    # The matrix places each fault by path length along one straight-line path (approach, cut, retreat):
    # a linear approach and no return home (the joint approach runs on the emulator in test_joint_approach).
    path.write_text(f"trajectory:\n  cut_speed_mps: {cut_speed_mps}\n  approach_speed_mps: {APPROACH_SPEED_MPS}\n"
                    f"  accel_mps2: {ACCEL_MPS2}\n  approach_move: linear\n  return_home: false\n")
    return path


@pytest.fixture
def config_file(tmp_path):
    return write_config(tmp_path / "fast.yaml")


def start_guide(config_file: Path, runs_dir: Path) -> subprocess.Popen:
    return subprocess.Popen([*GUIDE, "demo", "--config", str(config_file), "--robot", "ur", "--host", HOST,
                             "--execute", "--yes", "--runs-dir", str(runs_dir)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def start_loaded_guide(config_file: Path, runs_dir: Path) -> subprocess.Popen:
    """A guide run with its modules loaded, waiting: :func:`go` starts it."""
    proc = subprocess.Popen([*GUIDE_LOADED, "demo", "--config", str(config_file), "--robot", "ur", "--host", HOST,
                             "--execute", "--yes", "--runs-dir", str(runs_dir)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()   # bounded by the test's timeout
    assert line.strip() == "loaded", (line, proc.poll())
    return proc


def go(proc: subprocess.Popen) -> None:
    proc.stdin.write("\n")
    proc.stdin.flush()


def wait_for(predicate, timeout_s: float, proc: subprocess.Popen | None = None, what: str = ""):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"deftrack-guide exited ({proc.returncode}) before {what}: ...{out[-300:]} {err[-500:]}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def the_cut(emulator) -> dict:
    """The one path the run drove, with its phases as path-length fractions."""
    motions = [m for m in emulator.motions() if m["kind"] == "move_path"]
    assert len(motions) == 1, [m["kind"] for m in motions]
    return motions[0]


def phases(motion: dict) -> dict[str, tuple[float, float]]:
    """Path-length fractions of the approach (to the first cut point), the cut, and the retreat."""
    start = np.asarray(motion["samples"][0][1:4])
    points = [start] + [np.asarray(t["pose"][:3]) for t in motion["targets"]]
    lengths = np.cumsum([0.0] + [float(np.linalg.norm(b - a)) for a, b in zip(points[:-1], points[1:], strict=True)])
    total = lengths[-1]
    # targets: approach, start (cut depth), path..., end, retreat
    return {"approach": (0.0, lengths[2] / total), "cut": (lengths[2] / total, lengths[-2] / total),
            "retreat": (lengths[-2] / total, 1.0)}


def at_rest_end(motion: dict) -> np.ndarray:
    assert motion["end_t"] is not None, "the arm never stopped"
    return np.asarray(motion["samples"][-1])


def where_stopped(motion: dict) -> float:
    """Path-length fraction at which the arm came to rest, from the record's samples."""
    start = np.asarray(motion["samples"][0][1:4])
    points = [start] + [np.asarray(t["pose"][:3]) for t in motion["targets"]]
    seg_lengths = [float(np.linalg.norm(b - a)) for a, b in zip(points[:-1], points[1:], strict=True)]
    end = at_rest_end(motion)[1:4]
    best, best_s, s0 = np.inf, 0.0, 0.0
    for a, b, seg in zip(points[:-1], points[1:], seg_lengths, strict=True):
        u = 0.0 if seg == 0 else float(np.clip(np.dot(end - a, b - a) / seg**2, 0.0, 1.0))
        d = float(np.linalg.norm(a + u * (b - a) - end))
        if d < best:
            best, best_s = d, s0 + u * seg
        s0 += seg
    assert best < 1e-4, f"the arm left the path: {best * 1000:.2f} mm off it"
    return best_s / sum(seg_lengths)


def fraction_at(motion: dict, t: float) -> float:
    """Path-length fraction (as :func:`where_stopped` measures it) of the last sample at or before ``t``."""
    samples = [s for s in motion["samples"] if s[0] <= t]
    return where_stopped({**motion, "samples": [motion["samples"][0], *samples[-1:]], "end_t": t})


def run_record(runs_dir: Path) -> dict:
    files = sorted(runs_dir.glob("*.json"))
    assert len(files) == 1, files
    return json.loads(files[0].read_text())


def assert_no_record(runs_dir: Path) -> None:
    """What a run that did not end by itself leaves: no run record, and no half-written one."""
    assert not [p for p in runs_dir.iterdir() if p.suffix == ".json" or p.name.endswith(".tmp")]


def assert_stopped_by_watchdog(emulator, motion: dict, last_possible_kick_t: float) -> None:
    """The controller's watchdog stopped the arm within STOP_BOUND_S of the last kick.

    The emulator checks the watchdog at its ticks; on a loaded machine a tick can come late, and the
    watchdog event records by how much (``gap_s`` beyond 1 / f). That lateness is the emulator's, not
    the controller's rule, so it is taken off the measured time, and reported when the bound fails."""
    events = emulator.events()
    fired = [e for e in events if e["event"] == "watchdog"]
    kinds: dict[str, int] = {}
    for e in events:
        kinds[e["event"]] = kinds.get(e["event"], 0) + 1
    if len(fired) != 1:
        # The whole record as text (a repr of it is cut short in the report): which of the watchdog's
        # conditions held is read from it.
        pytest.fail(f"{len(fired)} watchdog events; events {kinds}; record:\n"
                    + "\n".join(json.dumps({k: v for k, v in e.items() if k != "fields"}) for e in events
                                 if e["event"] not in ("dashboard", "script_bytes")))
    assert motion["end_reason"] == "watchdog"
    # Writes sent just before the kill sit in the socket buffer until the emulator's session thread reads
    # (and stamps) them. A dead process sends nothing, so this only bounds that stamping lag; the stop
    # itself is bounded below.
    assert fired[0]["last_write_t"] <= last_possible_kick_t + STAMP_LAG_S
    end = at_rest_end(motion)
    late_s = fired[0]["gap_s"] - 1.0 / WATCHDOG_HZ
    assert late_s >= 0.0                      # never before the watchdog period
    assert end[0] - fired[0]["last_write_t"] - late_s <= STOP_BOUND_S, (end[0], fired[0], late_s)
    assert not emulator.state()["moving"]


@pytest.mark.parametrize("phase", ["approach", "cut", "retreat"])
def test_connection_dropped(arm, config_file, tmp_path, phase):
    # Where the phase lies along the path: the same plan every run (same demo, same start), about 0.39 m
    # long: approach to 0.57, cut to 0.86, then a retreat of 0.05 m at 0.1 m/s. After the drop the arm goes
    # on for at most 0.1 m/s * STOP_BOUND_S (30 mm), so the retreat's drop leaves 0.11 * 0.39 m = 43 mm.
    fraction = {"approach": 0.15, "cut": 0.72, "retreat": 0.89}[phase]
    arm.inject_drop_connections(at_fraction=fraction, refuse_s=2.0)
    proc = start_guide(config_file, tmp_path)
    out, err = proc.communicate(timeout=180)
    # The controller stops the arm whenever the run ends: read its record once the bound after the drop
    # has passed, not as soon as the run's process is gone (a process that dies at the drop is gone
    # before the watchdog's period is over).
    dropped_t = wait_for(lambda: next((e["t"] for e in arm.events() if e["event"] == "connections_dropped"), None),
                         5, None, "the dropped link in the record")
    wait_for(lambda: (state := arm.state())["t"] > dropped_t + STOP_BOUND_S and not state["moving"], 5, None,
             f"the arm at rest {STOP_BOUND_S:.2f} s after the dropped link (guide exit {proc.returncode}: "
             f"{err[-500:]})")
    motion = the_cut(arm)
    lo, hi = phases(motion)[phase]
    assert_stopped_by_watchdog(arm, motion, dropped_t)
    dropped_at, stopped_at = fraction_at(motion, dropped_t), where_stopped(motion)
    assert lo <= dropped_at <= stopped_at < hi, (phase, dropped_at, stopped_at, lo, hi)
    if proc.returncode == -signal.SIGSEGV:
        # ur_rtde 1.6.5's client dies after the lost link in about 2 % of these drops: a command it sends on
        # the dead link (the keep-alive's kick) fails, it reconnects inside that call while its own receive
        # thread runs, and the process takes a segmentation fault (see robot/ur_backend.py). The stop above
        # does not depend on the client; the run leaves what a killed run leaves: no record, nothing
        # half-written.
        assert "RTDEControlInterface: Robot is disconnected, reconnecting..." in out + err, err[-2000:]
        assert_no_record(tmp_path)
        return
    assert proc.returncode == 1, (proc.returncode, err[-2000:])
    record = run_record(tmp_path)
    assert record["executed"] is True and record["outcome"] == "stopped" and not record["ok"]
    assert record["message"].startswith("motion stopped: connection lost at t="), record["message"]
    assert "reconnected: the arm is stopped at [" in record["message"], record["message"]
    x, y, z = (float(v) for v in record["message"].split("stopped at [")[1].split("]")[0].split(","))
    assert np.allclose([x, y, z], at_rest_end(motion)[1:4], atol=1e-3)


def test_killed_mid_cut(arm, config_file, tmp_path):
    proc = start_guide(config_file, tmp_path)
    try:
        wait_for(lambda: arm.state()["moving"], 120, proc, "the arm moved")
        motion = wait_for(lambda: arm.motions(), 5, proc, "the motion record")[0]
        lo, hi = phases(motion)["cut"]
        state = arm.state()
        t0 = state["t0_monotonic"]

        def mid_cut():
            m = arm.motions()[0]
            return m if where_stopped_now(m) >= 0.5 * (lo + hi) else None

        wait_for(mid_cut, 60, proc, "mid-cut")
        kill_t = time.monotonic() - t0
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    motion = wait_for(lambda: [m for m in arm.motions() if m["end_t"] is not None], 5, None, "the stop")[0]
    assert_stopped_by_watchdog(arm, motion, kill_t)
    assert lo < where_stopped(motion) < hi   # stopped inside the cut, not at its end
    # A killed run writes no record; no half-written one either.
    assert_no_record(tmp_path)


def test_killed_as_the_path_starts(arm, config_file, tmp_path):
    # SIGKILL as soon as the emulator's record shows the arm moving (polled as fast as its control channel
    # answers): as close to command 45 as this harness gets, in the window between it and the setWatchdog
    # sent after the path call, where ur_rtde's built-in script had no watchdog (6-21 ms after the start,
    # before that setWatchdog in 8 runs of 8 at load 8). The path's script must have had the watchdog from
    # its start, and the arm stops within the bound of the last write.
    proc = start_loaded_guide(config_file, tmp_path)
    try:
        t0 = arm.state()["t0_monotonic"]
        go(proc)
        deadline = time.monotonic() + GUIDE_START_TIMEOUT_S
        while not arm.state()["moving"]:
            if proc.poll() is not None:
                out, err = proc.communicate()
                pytest.fail(f"deftrack-guide exited ({proc.returncode}) before the arm moved: {err[-500:]}")
            assert time.monotonic() < deadline, "timed out waiting for the arm to move"
        proc.send_signal(signal.SIGKILL)
        kill_t = time.monotonic() - t0
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    motion = wait_for(lambda: [m for m in arm.motions() if m["end_t"] is not None], 5, None, "the stop")[0]
    events = arm.events()
    started = [e for e in events if e["event"] == "program_started"]
    assert started, (len(events), events[:20], events[-20:])
    program = started[-1]
    assert program["path_targets"] == len(motion["targets"]) and program["watchdog_hz"] == WATCHDOG_HZ
    assert program["t"] < motion["start_t"] <= kill_t
    assert_stopped_by_watchdog(arm, motion, kill_t)
    assert where_stopped(motion) < phases(motion)["approach"][1]   # stopped on the approach, near its start
    assert_no_record(tmp_path)


def where_stopped_now(motion: dict) -> float:
    """Path-length fraction of the latest sample of a motion still running."""
    return where_stopped({**motion, "end_t": motion["end_t"] or -1.0})


@pytest.mark.parametrize("fault", ["protective_stop", "emergency_stop"])
def test_safety_stop_mid_cut(arm, config_file, tmp_path, fault):
    getattr(arm, f"inject_{fault}")(at_fraction=0.72)
    proc = start_guide(config_file, tmp_path)
    out, err = proc.communicate(timeout=180)
    motion = the_cut(arm)
    lo, hi = phases(motion)["cut"]
    assert motion["end_reason"] == fault
    fired = next(e for e in arm.events() if e["event"] == fault)
    end = at_rest_end(motion)
    # Braking at 10 m/s^2 from the cut speed: at rest within CUT_SPEED / 10 of the fault.
    assert end[0] - fired["t"] <= CUT_SPEED_MPS / FAULT_DECEL_MPS2 + TICK_SLACK_S
    assert lo < fraction_at(motion, fired["t"]) <= where_stopped(motion) < hi
    assert proc.returncode == 1, (proc.returncode, err[-2000:])
    record = run_record(tmp_path)
    assert record["executed"] is True and record["outcome"] == "stopped" and not record["ok"]
    assert fault.replace("_", " ") in record["message"], record["message"]


def refused_after_s(config_file: Path, runs_dir: Path) -> float:
    """Seconds a loaded guide run takes, on this machine as loaded now, from :func:`go` to being refused
    the arm (its lock held here): how long the first run's cut must outlast the second run's start."""
    proc = start_loaded_guide(config_file, runs_dir)
    with ArmLock(HOST):
        t0 = time.monotonic()
        go(proc)
        _, err = proc.communicate(timeout=GUIDE_START_TIMEOUT_S)
        elapsed_s = time.monotonic() - t0
    assert proc.returncode == 2 and f"is in use by pid {os.getpid()}" in err, err
    return elapsed_s


#: The demo cut's length (0.117 m of path in its run record) and the plunge before it, at cut speed (m).
DEMO_CUT_M, DEMO_PLUNGE_M = 0.11, 0.06
#: The first run's cut lasts this many times the second run's measured time to refusal (the second one
#: runs beside the first run and the moving arm, the measured one beside an idle emulator).
REFUSAL_MARGIN = 3.0
#: How long a guide run may take to start and reach the arm on a loaded machine (s).
GUIDE_START_TIMEOUT_S = 120


@pytest.mark.timeout(600, method="thread")
def test_second_run_mid_cut_is_refused_and_the_first_finishes(arm, config_file, tmp_path):
    first_dir, second_dir, probe_dir = tmp_path / "first", tmp_path / "second", tmp_path / "probe"
    for folder in (first_dir, second_dir, probe_dir):
        folder.mkdir()
    # A cut slow enough (0.005 m/s, 22 s, or slower on a loaded machine) that the second run reaches the
    # arm while the first one still cuts: a loaded guide run's time to refusal is measured first, as the
    # machine is loaded now, and the second run is loaded before the cut and started at its start.
    refusal_s = refused_after_s(config_file, probe_dir)
    cut_speed_mps = min(0.005, DEMO_CUT_M / (REFUSAL_MARGIN * refusal_s))
    second = start_loaded_guide(config_file, second_dir)
    first = start_guide(write_config(tmp_path / "slow.yaml", cut_speed_mps=cut_speed_mps), first_dir)
    try:
        wait_for(lambda: arm.state()["moving"], GUIDE_START_TIMEOUT_S, first, "the arm moved")
        motion = arm.motions()[0]
        lo, hi = phases(motion)["cut"]
        wait_for(lambda: where_stopped_now(arm.motions()[0]) >= lo, 2.0 * DEMO_PLUNGE_M / cut_speed_mps + 10.0,
                 first, "the cut")
        go(second)
        out2, err2 = second.communicate(timeout=GUIDE_START_TIMEOUT_S)
        assert first.poll() is None, ("the first run ended while the second one ran", first.communicate(),
                                      [e for e in arm.events() if e["event"] in ("watchdog", "program_stopped")])
        assert arm.motions()[0]["end_t"] is None, "the first run's cut ended before the second run was refused"
        out1, err1 = first.communicate(timeout=2.0 * DEMO_CUT_M / cut_speed_mps + 60.0)
    finally:
        for proc in (first, second):
            if proc.poll() is None:
                proc.kill()
    assert second.returncode == 2, (out2, err2)
    lines = err2.strip().splitlines()
    assert len(lines) == 1 and f"the arm at {HOST} is in use by pid {first.pid}" in lines[0], err2
    assert first.returncode == 0, err1
    motion = the_cut(arm)   # the second run drove nothing
    assert motion["end_reason"] == "done"
    assert np.linalg.norm(at_rest_end(motion)[1:4] - np.asarray(motion["targets"][-1]["pose"][:3])) < 1e-6
    assert not [e for e in arm.events() if e["event"] in ("watchdog", "program_stopped")
                and motion["start_t"] <= e["t"] <= motion["end_t"]]
    record = run_record(first_dir)
    assert record["executed"] is True and record["outcome"] == "done" and record["ok"]
    assert record["message"] == f"cut executed: {len(motion['targets'])} waypoints"
