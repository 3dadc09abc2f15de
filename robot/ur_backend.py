"""The ``ur`` robot backend: a Universal Robots arm through ``ur_rtde`` (``rtde_control`` +
``rtde_receive``, imported when connecting).

Poses cross this module's edge as UR pose vectors ``[x, y, z, rx, ry, rz]`` (m, rad, controller base
frame); everything else is (4, 4) ``T_base_tcp``.

The client's constructors and several of its waits block inside C++ while holding the GIL, so no Python
thread can time them out. Before calling them this backend asks the controller itself, with plain
sockets and timeouts, whether it answers (RTDE, dashboard) and is ready (powered on, brakes
released, no protective stop, remote control), and turns each "no" into a one-line RobotError.

One run owns the arm: :meth:`URRobot.connect` first takes :class:`robot.arm_lock.ArmLock` for the
controller (released by :meth:`URRobot.disconnect`, dropped by the kernel when the process dies), then
reads the controller with a receive interface only and refuses (:class:`robot.arm_lock.ArmBusy`) when a
program runs or the arm moves. The control interface comes last: its constructor uploads a new control
script, which kills whatever program was running.

A lost link stops the arm on the controller's side. Every control script deftrack uploads arms the
controller's watchdog itself, as it starts: ``rtde_set_watchdog("input_int_register_0", WATCHDOG_HZ,
"stop")`` (see "A path's start" below); the backend sets it again after every upload (``setWatchdog``),
and a keep-alive thread kicks it every KICK_PERIOD_S under the client lock; while the arm moves only as
long as the move's watch loop is alive (its heartbeat younger than HANG_TIMEOUT_S), so a hung deftrack
stops the arm too.

The watchdog period is a stated budget, STALL_BUDGET_S: how long this process may go without running
(no CPU, the interpreter held elsewhere) before the controller stops the arm. Linux gives a process
without real-time priority no latency bound. On a shared 2-core PC a lone thread sleeping 5 ms woke up
to 103 ms late in 60 s under the machine's usual load; with the test, the emulator and two busy loops on
one core the kick thread went 209 ms without a kick (it woke up to 170 ms late with no lock held), and a
lone thread once woke 416 ms late. The former 0.1 s period stopped sound runs so. When deftrack dies or
loses the network the kicks stop at once, and the controller stops the program and the arm once no kick
came for STALL_BUDGET_S (a hang: HANG_TIMEOUT_S later). With the emulator's program-stop deceleration
(4 m/s^2) the arm is at rest at most STALL_BUDGET_S + one controller tick (2 ms) + v / 4 m/s^2 after the
last kick: 0.30 s at 0.2 m/s, 0.28 s at the default approach speed of 0.1 m/s, 0.26 s at the cut speed
of 0.02 m/s, having gone on at most v * 0.25 s + v^2 / 8 m/s^2 along the checked path (26 mm at 0.1 m/s,
5 mm at 0.02 m/s). After a lost link the move reconnects with a receive interface (for at most
RECONNECT_TIMEOUT_S) and reports whether the arm is stopped.

ur_rtde 1.6.5's client can end this process after a lost link: a command it sends on the dead link (the
keep-alive's kick, sent before the client has noticed the loss) fails, the client reconnects inside that
call while its own receive thread runs, and the process takes a segmentation fault (standard error:
"RTDEControlInterface: Lost connection to robot... write: Broken pipe", "Robot is disconnected,
reconnecting..."). Against the emulator dropping every link that is about 2 % of the drops (2 of 109 beside
a busy process). The controller's stop does not depend on this process (its kicks end with it); the run
then leaves what a killed run leaves: no run record, nothing half-written. Running the client in a
process of its own would keep the record; this backend does not.

A path's start. ur_rtde 1.6.5's ``moveL(path, True)`` and ``movePath(path, True)`` (one C++ call, the
interpreter released) send command 255, which ends the running control script and its watchdog; insert
the path after ``# inject move path`` and upload the whole control script again; poll every 2 ms until the
controller reports it PLAYING; then send command 45, on which the new script starts the move (a thread
running the injected ``movel``/``movej`` lines). ur_rtde's built-in script sets no watchdog until asked
(command 35), and the client allows no command between its upload and command 45, so with it the path
ran without a watchdog until the ``setWatchdog`` sent after the call returned (15-130 ms later in the
emulator's record): a death or a lost link there left the whole path running. The backend therefore gives
the client its own control script (``setCustomScriptFile``, read again at every upload): ur_rtde's
built-in script for the controller's PolyScope version (``script_client.ScriptClient.getScript``, the
text the client would send) with one statement added to its body before the main loop that reads the
commands, ``rtde_set_watchdog("input_int_register_0", WATCHDOG_HZ, "stop")``. The controller runs it as
the program starts, before it can read command 45, so every path has the watchdog from its first
instant. Until the kicks resume after the call, the client's own writes update the watched register:
command 45 reached the script 4-13 ms (median 7) after it started, the ``setWatchdog`` after the call
16-99 ms (median 56) after command 45, with a clear after each (30 paths, one core, load 8), far inside
STALL_BUDGET_S. The bound above holds from a path's first instant: deftrack killed 6-21 ms (median 10)
after a path started, every time before that ``setWatchdog``, had the arm at rest 276-283 ms after its
last write (8 runs, load 8; tests/robot/test_fault_matrix.py), and a link dropped 50 ms into a path with
no ``setWatchdog`` sent stops it 1 / WATCHDOG_HZ after the client's last write where the built-in script
runs it to its end (tests/robot/test_emulator.py). Should the client fail
to read the file it silently uploads its built-in script; the ``setWatchdog`` after the call still arms
that one.
"""

from __future__ import annotations

import logging
import math
import os
import re
import socket
import struct
import tempfile
import threading
import time

import numpy as np

from deftrack.core.transforms import check_transform, matrix_to_pose_vector, pose_vector_to_matrix, rotation_angle_deg
from robot.arm_lock import ArmBusy, ArmLock
from robot.base import ConnectionLost, MoveResult, PathSegment, ProtectiveStop, Robot, RobotError, RobotState
from robot.config import RobotConfig
from robot.kinematics import URKinematics
from robot.moves import JointMove
from robot.ur_protocol import (
    MOVABLE_SAFETY_MODES,
    RTDE_PROTOCOL_VERSION,
    Port,
    RobotMode,
    RtdeMessage,
    RuntimeState,
    SafetyMode,
    mode_name,
    pack_message,
    read_message,
)

log = logging.getLogger(__name__)

#: Deceleration of a stopL we issue (Ctrl-C, stop(), a fault seen here), m/s^2.
STOP_DECEL_MPS2 = 2.0
WATCH_PERIOD_S = 0.005
#: Below this TCP speed (m/s) the arm counts as resting when reading back the final pose.
RESTING_SPEED_MPS = 1e-4
#: Below this joint speed (rad/s) on every joint, likewise.
RESTING_JOINT_SPEED_RADPS = 1e-3
#: After a stop we issue, how long to wait for the arm to come to rest before going on (s).
STOP_WAIT_S = 2.0
#: A blend may use at most this fraction of either neighbouring segment (the controller refuses overlaps).
MAX_BLEND_FRACTION = 0.45
#: How long this process may go without running before the controller stops the arm (s): the watchdog
#: period: 2.4x the worst wake-up delay seen on a shared PC under its usual load, 1.2x the longest kick gap
#: seen with two busy loops added on the core of the test (see the module docstring).
STALL_BUDGET_S = 0.25
#: Minimum kick rate the controller's watchdog enforces (Hz): no kick for 1 / WATCHDOG_HZ stops the arm.
WATCHDOG_HZ = 1.0 / STALL_BUDGET_S
#: How often the watchdog is kicked (s): fifty kicks per watchdog period, so a stall, not the kick rate,
#: is what the budget pays for.
KICK_PERIOD_S = 0.005
#: While the arm moves, kicks stop when the move's watch loop has not run for this long (s): the same
#: stall budget, for the watch loop's thread.
HANG_TIMEOUT_S = STALL_BUDGET_S
#: The watchdog rate of the running script while ``moveL`` replaces it from rest (the call takes tens of ms
#: with the client lock held, so nothing kicks): the old program must not be stopped half way through.
UPLOAD_WATCHDOG_HZ = 1.0
#: How long connect waits for deftrack's control script to run after uploading it (s); the client's own
#: wait after its constructor's upload is 5 s.
SCRIPT_START_TIMEOUT_S = 5.0
#: The statement of ur_rtde 1.6.5's control script that begins its main loop's set-up (once in the script):
#: deftrack's control script arms the watchdog just before it.
MAIN_LOOP_START = "        keep_running = True\n"
#: How long a move tries to reconnect after a lost link to confirm that the arm is stopped (s).
RECONNECT_TIMEOUT_S = 5.0
#: How long a busy check or a reconnect waits for the receive interface's first data (s).
FIRST_DATA_TIMEOUT_S = 1.0
#: How far the receive connection's data may trail the control connection's (s): data stamped this much
#: later than the newest package when a command returned were computed after the command took effect.
RECEIVE_LAG_S = 0.01


# ---- readiness checks with plain sockets ------------------------------------------------------------------
def probe_rtde(host: str, timeout_s: float) -> None:
    """Raise RobotError unless ``host`` answers an RTDE protocol request within ``timeout_s``."""
    port = int(Port.RTDE)
    unreachable = f"robot at {host} unreachable (no answer on port {port} within {timeout_s:g} s)"
    deadline = time.monotonic() + timeout_s
    request = pack_message(RtdeMessage.REQUEST_PROTOCOL_VERSION, struct.pack(">H", RTDE_PROTOCOL_VERSION))
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            sock.settimeout(max(deadline - time.monotonic(), 0.01))
            sock.sendall(request)
            message = read_message(sock)
    except ConnectionRefusedError:
        raise RobotError(f"{unreachable}: connection refused") from None
    except (TimeoutError, OSError, ValueError, struct.error) as exc:
        raise RobotError(f"{unreachable}: {exc or type(exc).__name__}") from None
    if message is None:
        raise RobotError(f"{unreachable}: connection closed")
    msg_type, payload = message
    if msg_type != RtdeMessage.REQUEST_PROTOCOL_VERSION or not payload or payload[0] != 1:
        raise RobotError(f"robot at {host}: port {port} is not an RTDE server (protocol version refused)")


def dashboard_query(host: str, commands: list[str], timeout_s: float) -> dict[str, str]:
    """Answers of the dashboard server to ``commands``, one line each."""
    answers: dict[str, str] = {}
    try:
        with socket.create_connection((host, int(Port.DASHBOARD)), timeout=timeout_s) as sock:
            reader = sock.makefile("r", encoding="utf-8", newline="\n")
            reader.readline()  # greeting
            for command in commands:
                sock.sendall((command + "\n").encode())
                answers[command] = reader.readline().strip()
    except OSError as exc:
        raise RobotError(f"robot at {host}: dashboard server (port {int(Port.DASHBOARD)}) does not answer "
                         f"within {timeout_s:g} s ({exc or type(exc).__name__})") from None
    return answers


#: Robot modes (dashboard ``robotmode`` names) in which the arm is not powered on.
_UNPOWERED_MODES = tuple(m.name for m in (RobotMode.POWER_OFF, RobotMode.POWER_ON, RobotMode.BOOTING,
                                          RobotMode.DISCONNECTED, RobotMode.CONFIRM_SAFETY, RobotMode.NO_CONTROLLER))


def check_ready(host: str, timeout_s: float) -> None:
    """Raise RobotError naming what to do unless the arm is powered, released, unstopped and remote."""
    answers = dashboard_query(host, ["robotmode", "safetystatus", "is in remote control"], timeout_s)
    mode = answers["robotmode"].split(":")[-1].strip().upper()
    safety = answers["safetystatus"].split(":")[-1].strip().upper()
    if "EMERGENCY" in safety:
        raise ProtectiveStop(f"robot at {host} is in an emergency stop (safety status {safety}): release the "
                             "emergency stop button and power the arm on")
    if safety == SafetyMode.PROTECTIVE_STOP.name:
        raise ProtectiveStop(f"robot at {host} is in a protective stop: find the cause, then unlock it on the "
                             "teach pendant")
    if safety not in (m.name for m in MOVABLE_SAFETY_MODES):
        raise RobotError(f"robot at {host} is not ready: safety status {safety} (expected NORMAL)")
    if mode in _UNPOWERED_MODES:
        raise RobotError(f"robot at {host} is not powered on (robot mode {mode}): power it on and release "
                         "the brakes on the teach pendant")
    if mode == RobotMode.IDLE.name:
        raise RobotError(f"robot at {host} is powered but its brakes are engaged (robot mode IDLE): release "
                         "the brakes on the teach pendant")
    if mode != RobotMode.RUNNING.name:
        raise RobotError(f"robot at {host} is not ready: robot mode {mode} (expected RUNNING)")
    if answers["is in remote control"].strip().lower() == "false":
        raise RobotError(f"robot at {host} is in local control: switch the teach pendant to Remote Control")


def polyscope_major_minor(version: str | None) -> tuple[int, int]:
    """(major, minor) of a dashboard ``PolyscopeVersion`` answer such as ``URSoftware 5.11.1.108318 (..)``;
    RobotError when it names no version."""
    m = re.search(r"(\d+)\.(\d+)\.\d+", version or "")
    if not m:
        raise RobotError(f"controller's PolyScope version {version!r} is not of the form d.d.d: cannot build the "
                         "control script for it")
    return int(m.group(1)), int(m.group(2))


def control_script(host: str, version: str | None, watchdog_hz: float) -> str:
    """deftrack's control script for the controller at ``host`` reporting PolyScope ``version``: ur_rtde's
    own control script for that version, as its client would send it, with
    ``rtde_set_watchdog("input_int_register_0", watchdog_hz, "stop")`` in its body just before the main
    loop, so that the program has the watchdog from its start (see the module docstring). The client's
    injection points (register offsets, ``# inject move path``) stay for the client to fill."""
    import script_client  # noqa: PLC0415  (hardware SDK: ur_rtde's script builder, only when connecting)

    major, minor = polyscope_major_minor(version)
    body = script_client.ScriptClient(host, major, minor).getScript()
    if body.count(MAIN_LOOP_START) != 1:
        raise RobotError("ur_rtde's control script has no single main loop start "
                         f"{MAIN_LOOP_START.strip()!r}: this backend needs ur-rtde 1.6.5")
    arm = f'        rtde_set_watchdog("input_int_register_0", {watchdog_hz!r}, "stop")\n'
    return "def rtde_control():\n" + body.replace(MAIN_LOOP_START, arm + MAIN_LOOP_START) + "end\n"


# ---- path building ----------------------------------------------------------------------------------------
def build_movel_path(segments: list[PathSegment]) -> list[list[float]]:
    """ur_rtde ``moveL`` path: one ``[x, y, z, rx, ry, rz, v, a, blend]`` row per waypoint.

    Within a segment consecutive waypoints blend with ``blend_m``, clamped to MAX_BLEND_FRACTION of the
    neighbouring segments; the last waypoint of every segment has blend 0 (the arm stops there)."""
    rows: list[list[float]] = []
    for k, seg in enumerate(segments):
        if not seg.waypoints:
            raise ValueError(f"segment {k} ({seg.name or 'unnamed'}) has no waypoints")
        if seg.speed_mps <= 0 or seg.accel_mps2 <= 0 or seg.blend_m < 0:
            raise ValueError(f"segment {k} ({seg.name or 'unnamed'}): speed_mps and accel_mps2 must be > 0 and "
                             f"blend_m >= 0, got {seg.speed_mps}, {seg.accel_mps2}, {seg.blend_m}")
        for i, T in enumerate(seg.waypoints):
            pose = matrix_to_pose_vector(check_transform(T, f"segment {k} waypoint {i}"))
            blend = seg.blend_m if i < len(seg.waypoints) - 1 else 0.0
            rows.append([*map(float, pose), float(seg.speed_mps), float(seg.accel_mps2), float(blend)])
    for i, row in enumerate(rows):
        if row[8] > 0:
            here = np.asarray(row[:3])
            gaps = [float(np.linalg.norm(np.asarray(rows[j][:3]) - here)) for j in (i - 1, i + 1)
                    if 0 <= j < len(rows)]
            row[8] = min(row[8], MAX_BLEND_FRACTION * min(gaps))
    return rows


def build_mixed_path(segments: list[PathSegment | JointMove], kin: URKinematics
                     ) -> tuple[list[tuple[str, list[float]]], list[list[float]]]:
    """A path of joint moves and linear moves for ur_rtde ``movePath``: ``[("j" | "l", params)]``, params
    ``[q1..q6, v rad/s, a rad/s^2, 0]`` for a joint target and the ``moveL`` row of
    :func:`build_movel_path` for a linear one; and, per entry, the TCP pose row it ends at (a joint
    target's through ``kin``'s FK) for the final-pose check."""
    entries: list[tuple[str, list[float]]] = []
    pose_rows: list[list[float]] = []
    for k, seg in enumerate(segments):
        if isinstance(seg, JointMove):
            if not seg.joints_rad:
                raise ValueError(f"segment {k} ({seg.name or 'unnamed'}) has no joint targets")
            if seg.speed_radps <= 0 or seg.accel_radps2 <= 0:
                raise ValueError(f"segment {k} ({seg.name or 'unnamed'}): speed_radps and accel_radps2 must be "
                                 f"> 0, got {seg.speed_radps}, {seg.accel_radps2}")
            for q in seg.joints_rad:
                q = np.asarray(q, dtype=float).reshape(6)
                if not np.all(np.isfinite(q)):
                    raise ValueError(f"segment {k} ({seg.name or 'unnamed'}): joint target is not finite")
                entries.append(("j", [*map(float, q), float(seg.speed_radps), float(seg.accel_radps2), 0.0]))
                pose = matrix_to_pose_vector(kin.fk_tcp(q))
                pose_rows.append([*map(float, pose), float(seg.speed_radps), float(seg.accel_radps2), 0.0])
        else:
            for row in build_movel_path([seg]):
                entries.append(("l", row))
                pose_rows.append(row)
    return entries, pose_rows


def _speed_norm(tcp_speed: list[float]) -> float:
    """Norm of the translational part of ``actual_TCP_speed`` (m/s)."""
    return math.sqrt(sum(v * v for v in tcp_speed[:3]))


def _estimate_duration_s(start: np.ndarray, rows: list[list[float]]) -> float:
    """Rest-to-rest duration of the path, generous (used only for a watchdog)."""
    total, prev = 0.0, np.asarray(start[:3])
    for row in rows:
        d = float(np.linalg.norm(np.asarray(row[:3]) - prev))
        v, a = row[6], row[7]
        total += d / v + 2.0 * v / a + 0.2
        prev = np.asarray(row[:3])
    return total


def _estimate_mixed_duration_s(start: np.ndarray, start_q: np.ndarray, entries: list[tuple[str, list[float]]]) -> float:
    """Rest-to-rest duration of a path of joint and linear entries, generous (only for a watchdog)."""
    total, prev_p, prev_q = 0.0, np.asarray(start[:3]), np.asarray(start_q, dtype=float)
    for kind, row in entries:
        v, a = row[6], row[7]
        if kind == "j":
            q = np.asarray(row[:6])
            total += float(np.abs(q - prev_q).max()) / v + 2.0 * v / a + 0.2
            prev_q = q
        else:
            total += float(np.linalg.norm(np.asarray(row[:3]) - prev_p)) / v + 2.0 * v / a + 0.2
            prev_p = np.asarray(row[:3])
    return total


def _wait_first_data(receive, timeout_s: float = FIRST_DATA_TIMEOUT_S) -> bool:
    """Wait until the receive interface has data from the controller (its timestamp moves)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if receive.getTimestamp() > 0:
            return True
        time.sleep(WATCH_PERIOD_S)
    return False


def _arm_activity(receive) -> tuple[str, str, str, float]:
    """(runtime state, robot mode, safety mode, TCP speed in m/s) as the receive interface reads them."""
    return (mode_name(RuntimeState, receive.getRuntimeState()), mode_name(RobotMode, receive.getRobotMode()),
            mode_name(SafetyMode, receive.getSafetyMode()), _speed_norm(receive.getActualTCPSpeed()))


def busy_reason(receive) -> str:
    """Why the controller is busy (a program runs, or the arm moves), or ""; names what it read."""
    runtime, robot_mode, safety_mode, speed_mps = _arm_activity(receive)
    playing = runtime in (mode_name(RuntimeState, s) for s in (RuntimeState.PLAYING, RuntimeState.RESUMING,
                                                                RuntimeState.PAUSING))
    if not playing and speed_mps <= RESTING_SPEED_MPS:
        return ""
    return (f"runtime state {runtime}, robot mode {robot_mode}, safety mode {safety_mode}, "
            f"TCP speed {speed_mps * 1000:.1f} mm/s")


def controller_info(host: str, timeout_s: float) -> dict:
    """``version``, ``serial`` and ``model`` as the controller's dashboard reports them (None if it does not)."""
    commands = ["PolyscopeVersion", "get serial number", "get robot model"]
    answers = dashboard_query(host, commands, timeout_s)

    def answer(command: str) -> str | None:
        text = answers.get(command, "").strip()
        return None if not text or text.lower().startswith("could not understand") else text

    return {"version": answer(commands[0]), "serial": answer(commands[1]), "model": answer(commands[2])}


# ---- the backend ------------------------------------------------------------------------------------------
class URRobot(Robot):
    """A UR e-series arm at ``config.host`` (ur_rtde 1.6.5)."""

    def __init__(self, config: RobotConfig) -> None:
        self.config = config
        self._control = None
        self._receive = None
        self._lost_reason = ""
        self._stop_requested = threading.Event()
        self._moving = False
        self._lock = threading.RLock()   # ur_rtde interfaces are not thread safe
        # The TCP last set, for the FK of joint targets (the final-pose check of a path with joint moves).
        self._T_flange_tcp = config.T_flange_tcp
        # Its kinematics, given every new TCP. Built here: the guide builds the backend before the frame
        # and connects after it, so this is off the frame-to-command path (~2 ms); and before any script
        # with a watchdog runs, as a process's first kinematics loads compiled kernels for up to seconds
        # with the interpreter held, which would starve the kicks during a move.
        self._kin = URKinematics(config.model, self._T_flange_tcp)
        self._arm_lock: ArmLock | None = None
        self._info: dict = {}
        self._keepalive: threading.Thread | None = None
        self._keepalive_stop = threading.Event()
        self._heartbeat_t = 0.0   # time.monotonic() of the move's watch loop's last pass
        self._script_path = ""    # deftrack's control script, which the client reads at every upload

    # ---- connection ---------------------------------------------------------------------------------------
    def connect(self) -> None:
        if self.is_connected:
            return
        if self._control is not None or self._receive is not None:
            self.disconnect()   # a lost connection: release the old interfaces first
        host = self.config.host
        arm_lock = ArmLock(host)
        arm_lock.acquire()   # first of all: one run owns the arm
        try:
            self._connect_owned(host)
        except BaseException:
            self.disconnect()
            arm_lock.release()
            raise
        self._arm_lock = arm_lock

    def _connect_owned(self, host: str) -> None:
        timeout_s = self.config.connect_timeout_s
        probe_rtde(host, timeout_s)
        check_ready(host, timeout_s)
        import rtde_control  # noqa: PLC0415  (hardware SDK: imported only when connecting)
        import rtde_receive  # noqa: PLC0415

        try:
            self._receive = rtde_receive.RTDEReceiveInterface(host)
        except RuntimeError as exc:
            raise RobotError(f"robot at {host}: receive interface failed: {exc}") from None
        # Read the arm BEFORE the control interface exists: its constructor kills a running program.
        if not _wait_first_data(self._receive):
            raise RobotError(f"robot at {host}: no RTDE data within {FIRST_DATA_TIMEOUT_S:g} s")
        busy = busy_reason(self._receive)
        if busy:
            raise ArmBusy(f"robot at {host} is busy ({busy}): another client drives it; refusing to take it over")
        self._info = controller_info(host, timeout_s)
        try:
            self._control = rtde_control.RTDEControlInterface(host)
        except RuntimeError as exc:
            self._disconnect_receive()
            text = str(exc)
            if "remote control" in text.lower():
                raise RobotError(f"robot at {host} is in local control: switch the teach pendant to Remote "
                                 "Control") from None
            raise RobotError(f"robot at {host}: control script did not start ({text.strip()}); check that "
                             "the arm is powered on, brakes released and not stopped") from None
        self._lost_reason = ""
        # The constructor started the client's built-in script; replace it with deftrack's, which arms the
        # watchdog as it starts, and kick from now on (the kicks must reach it within 1 / WATCHDOG_HZ).
        self._use_control_script(self._control, host)
        self._keepalive_stop.clear()
        self._keepalive = threading.Thread(target=self._keep_alive, name="ur-watchdog-kick", daemon=True)
        self._keepalive.start()
        self._wait_script_running(self._control, host)
        self.set_tcp(self.config.T_flange_tcp)
        self._set_watchdog(self._control)
        log.info("connected to robot at %s (%s)", host, self._info.get("version"))

    def info(self) -> dict:
        """``backend`` "ur", ``model`` (configured), ``host``, and the controller's reported ``version``
        (dashboard ``PolyscopeVersion``), ``serial`` (``get serial number``) and
        ``controller_model`` (``get robot model``); the last three are None before connecting."""
        return {"backend": "ur", "model": self.config.model, "host": self.config.host,
                "version": self._info.get("version"), "serial": self._info.get("serial"),
                "controller_model": self._info.get("model")}

    # ---- the watchdog -------------------------------------------------------------------------------------
    def _use_control_script(self, control, host: str) -> None:
        """Write deftrack's control script (:func:`control_script`) to a file of its own and make the client
        upload it now and at every later upload (``setCustomScriptFile``)."""
        text = control_script(host, self._info.get("version"), WATCHDOG_HZ)
        fd, path = tempfile.mkstemp(prefix="deftrack-rtde-control-", suffix=".script")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        self._script_path = path
        with self._lock:
            control.setCustomScriptFile(path)

    def _wait_script_running(self, control, host: str) -> None:
        """Wait (at most SCRIPT_START_TIMEOUT_S) until the uploaded control script runs."""
        deadline = time.monotonic() + SCRIPT_START_TIMEOUT_S
        while True:
            with self._lock:
                if control.isProgramRunning():
                    return
            if time.monotonic() > deadline:
                raise RobotError(f"robot at {host}: deftrack's control script did not start within "
                                 f"{SCRIPT_START_TIMEOUT_S:g} s; check the controller's log")
            time.sleep(WATCH_PERIOD_S)

    def _set_watchdog(self, control) -> None:
        """Make the running control script stop the arm when no kick comes for 1 / WATCHDOG_HZ."""
        with self._lock:
            if not control.setWatchdog(WATCHDOG_HZ):
                raise RobotError(f"robot at {self.config.host} refused setWatchdog (control script not running)")

    def _kick(self, control) -> None:
        """Kick the watchdog (call with the client lock held)."""
        if control.isConnected():
            control.kickWatchdog()

    def _keep_alive(self) -> None:
        """Kick the watchdog every KICK_PERIOD_S while connected; during a move only while its watch loop
        is alive (a hung watch loop must stop the arm)."""
        while not self._keepalive_stop.wait(KICK_PERIOD_S):
            if self._moving and time.monotonic() - self._heartbeat_t > HANG_TIMEOUT_S:
                continue
            with self._lock:
                control = self._control
                if control is None or self._lost_reason:
                    continue
                try:
                    self._kick(control)
                except RuntimeError as exc:
                    log.debug("kickWatchdog: %s", exc)

    def _disconnect_receive(self) -> None:
        if self._receive is not None:
            try:
                self._receive.disconnect()
            except RuntimeError:
                pass
            self._receive = None

    def disconnect(self) -> None:
        self._keepalive_stop.set()
        if self._keepalive is not None and self._keepalive is not threading.current_thread():
            self._keepalive.join(timeout=2.0)
        self._keepalive = None
        with self._lock:
            if self._control is not None:
                try:
                    if not self._lost_reason and self._control.isConnected():
                        self._control.stopScript()
                    self._control.disconnect()
                except RuntimeError as exc:
                    log.debug("control disconnect: %s", exc)
                self._control = None
            self._disconnect_receive()
        if self._script_path:
            try:
                os.unlink(self._script_path)
            except OSError as exc:
                log.debug("control script file: %s", exc)
            self._script_path = ""
        if self._arm_lock is not None:
            self._arm_lock.release()
            self._arm_lock = None

    @property
    def is_connected(self) -> bool:
        return self._control is not None and self._receive is not None and not self._lost_reason

    def _require(self):
        if self._lost_reason:
            raise ConnectionLost(f"connection to robot at {self.config.host} lost ({self._lost_reason}); "
                                 "reconnect")
        if self._control is None or self._receive is None:
            raise RobotError(f"robot at {self.config.host} is not connected: call connect() first")
        if not (self._receive.isConnected() and self._control.isConnected()):
            self._lost_reason = "RTDE connection closed"
            raise ConnectionLost(f"connection to robot at {self.config.host} lost; reconnect")
        return self._control, self._receive

    # ---- reading ------------------------------------------------------------------------------------------
    def get_tcp_pose(self) -> np.ndarray:
        with self._lock:
            _, receive = self._require()
            return pose_vector_to_matrix(np.asarray(receive.getActualTCPPose(), dtype=float))

    def get_joints(self) -> np.ndarray:
        with self._lock:
            _, receive = self._require()
            return np.asarray(receive.getActualQ(), dtype=float)

    def state(self) -> RobotState:
        with self._lock:
            if not self.is_connected:
                return RobotState(connected=False)
            try:
                control, receive = self._require()
            except ConnectionLost:
                return RobotState(connected=False)
            return RobotState(
                connected=True,
                robot_mode=mode_name(RobotMode, receive.getRobotMode()),
                safety_mode=mode_name(SafetyMode, receive.getSafetyMode()),
                program_running=bool(control.isProgramRunning()),
                moving=self._moving,
            )

    # ---- commands -----------------------------------------------------------------------------------------
    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        T = check_transform(T_flange_tcp, "T_flange_tcp")
        with self._lock:
            control, receive = self._require()
            if not control.setTcp([float(v) for v in matrix_to_pose_vector(T)]):
                raise RobotError(f"robot at {self.config.host} refused setTcp (control script not running)")
            self._T_flange_tcp = T
            self._kin.set_tcp(T)
            after_s = receive.getTimestamp() + RECEIVE_LAG_S
        # The receive connection may still hold a package from before the new offset: a TCP pose read next
        # (a flange pose taken back from it, a start pose) must be one computed with the new TCP.
        deadline = time.monotonic() + FIRST_DATA_TIMEOUT_S
        while True:
            with self._lock:
                _, receive = self._require()
                if receive.getTimestamp() >= after_s:
                    return
            if time.monotonic() > deadline:
                raise RobotError(f"robot at {self.config.host}: no RTDE data within {FIRST_DATA_TIMEOUT_S:g} s "
                                 "after setTcp")
            time.sleep(WATCH_PERIOD_S)

    def stop(self) -> None:
        """stopL now. During :meth:`move_path` the moving thread issues it (the client is not thread safe)."""
        if self._moving:
            self._stop_requested.set()
            return
        with self._lock:
            if self.is_connected:
                try:
                    self._control.stopL(STOP_DECEL_MPS2)
                except RuntimeError as exc:
                    log.debug("stopL: %s", exc)

    def _fault_reason(self, control, receive, t_s: float) -> str:
        """Why the move must end now, or ""."""
        if not (receive.isConnected() and control.isConnected()):
            return f"connection lost at t={t_s:.2f} s"
        if receive.isEmergencyStopped():
            return f"emergency stop at t={t_s:.2f} s"
        if receive.isProtectiveStopped():
            return f"protective stop at t={t_s:.2f} s"
        safety = receive.getSafetyMode()
        if safety not in MOVABLE_SAFETY_MODES:
            return f"safety mode {mode_name(SafetyMode, safety)} at t={t_s:.2f} s"
        if not control.isProgramRunning():
            # The control stream can be a few ms ahead of the receive stream: a stop that halted the
            # program shows there shortly after.
            deadline = time.monotonic() + 0.1
            while time.monotonic() < deadline:
                if receive.isEmergencyStopped():
                    return f"emergency stop at t={t_s:.2f} s"
                if receive.isProtectiveStopped():
                    return f"protective stop at t={t_s:.2f} s"
                time.sleep(WATCH_PERIOD_S)
            return f"control program stopped at t={t_s:.2f} s"
        return ""

    def move_path(self, segments: list[PathSegment | JointMove]) -> MoveResult:
        """Linear segments only go as one ``moveL`` path; with joint moves the whole list goes as one
        ``movePath`` of movej and movel entries, the controller running them in order."""
        mixed = any(isinstance(seg, JointMove) for seg in segments)
        if mixed:
            entries, rows = build_mixed_path(segments, self._kin)
        else:
            entries, rows = [], build_movel_path(segments)
        if not rows:
            raise ValueError("move_path needs at least one segment with waypoints")
        # The lock is held per exchange with the client, not for the whole move, so other threads can
        # read state() or call stop() while the arm moves.
        with self._lock:
            control, receive = self._require()
            safety = receive.getSafetyMode()
            if safety not in MOVABLE_SAFETY_MODES:
                # moveL would re-upload the script and wait for it without a timeout: refuse first.
                name = mode_name(SafetyMode, safety)
                raise ProtectiveStop(f"robot at {self.config.host} is in {name.replace('_', ' ')}: "
                                     "unlock it on the teach pendant before moving")
            mode = receive.getRobotMode()
            if mode != RobotMode.RUNNING:
                raise RobotError(f"robot at {self.config.host} is not ready to move (robot mode "
                                 f"{mode_name(RobotMode, mode)})")
            start = np.asarray(receive.getActualTCPPose(), dtype=float)
            start_q = np.asarray(receive.getActualQ(), dtype=float)
            self._stop_requested.clear()
            self._heartbeat_t = time.monotonic()
            self._moving = True
        t0 = time.monotonic()
        try:
            if mixed:
                return self._run_path(control, receive, rows, start, t0, lambda: self._send_mixed(control, entries),
                                      _estimate_mixed_duration_s(start, start_q, entries))
            return self._run_path(control, receive, rows, start, t0)
        except KeyboardInterrupt:
            self._stop_now(control, receive)
            raise
        finally:
            self._moving = False

    def _stop_now(self, control, receive=None) -> None:
        """stopL; with ``receive``, sent without waiting for it to finish and then waited for here (at most
        STOP_WAIT_S) until the arm rests, so that what follows (the pose read back as where it stopped, a
        disconnect) comes after the stop, not during it. A joint move at speed takes a few hundred ms to
        brake: a stopL waited for inside the client would hold the client's lock that long and starve the
        watchdog's kicks (the watchdog, not the stop, would end the motion)."""
        with self._lock:
            try:
                if control.isConnected():
                    control.stopL(STOP_DECEL_MPS2, receive is not None)
            except RuntimeError as exc:
                log.debug("stopL after fault: %s", exc)
                return
        if receive is None:
            return
        deadline = time.monotonic() + STOP_WAIT_S
        time.sleep(WATCH_PERIOD_S)
        while time.monotonic() < deadline:
            self._heartbeat_t = time.monotonic()
            try:
                with self._lock:
                    resting = (_speed_norm(receive.getActualTCPSpeed()) < RESTING_SPEED_MPS
                               and max(abs(v) for v in receive.getActualQd()) < RESTING_JOINT_SPEED_RADPS)
            except RuntimeError:
                return
            if resting:
                return
            time.sleep(WATCH_PERIOD_S)

    @staticmethod
    def _send_mixed(control, entries: list[tuple[str, list[float]]]) -> bool:
        import rtde_control  # noqa: PLC0415  (hardware SDK: its Path type, only for a path with joint moves)

        path = rtde_control.Path()
        E = rtde_control.PathEntry
        for kind, params in entries:
            if kind == "j":
                path.addEntry(E(E.MoveJ, E.PositionJoints, params))
            else:
                path.addEntry(E(E.MoveL, E.PositionTcpPose, params))
        return control.movePath(path, True)

    def _run_path(self, control, receive, rows: list[list[float]], start: np.ndarray, t0: float,
                  send=None, estimate_s: float | None = None) -> MoveResult:
        n = len(rows)
        try:
            with self._lock:
                # The arm rests: relax the running script's watchdog for the call (the client lock is held
                # through it, so nothing kicks). The call ends that script and starts the path on a new one,
                # which armed the full watchdog as it started (see the module docstring); set it again, for
                # a client that could not read deftrack's script and uploaded its built-in one.
                control.setWatchdog(UPLOAD_WATCHDOG_HZ)
                sent = control.moveL(rows, True) if send is None else send()
                if sent:
                    control.setWatchdog(WATCHDOG_HZ)
        except RuntimeError as exc:
            self._lost_reason = str(exc)
            return self._lost_link(f"connection lost while sending the path ({exc})", 0, t0)
        if not sent:
            with self._lock:
                reason = self._fault_reason(control, receive, time.monotonic() - t0)
            if reason.startswith("connection lost"):
                self._lost_reason = reason
                return self._lost_link(reason, 0, t0)
            return self._result(False, reason or "controller refused the path", 0, t0, receive)
        watchdog_s = (_estimate_duration_s(start, rows) if estimate_s is None else estimate_s) * 2.0 + 5.0
        seen_running, progress = False, 0
        while True:
            t = time.monotonic() - t0
            try:
                with self._lock:
                    reason = self._fault_reason(control, receive, t)
                    if not reason:
                        status = control.getAsyncOperationProgressEx()
                self._heartbeat_t = time.monotonic()
            except RuntimeError as exc:
                reason, status = f"connection lost at t={t:.2f} s ({exc})", None
            if reason:
                if reason.startswith("connection lost"):
                    self._lost_reason = reason
                    return self._lost_link(reason, progress, t0)
                else:
                    self._stop_now(control, receive)
                return self._result(False, reason, progress, t0, receive)
            if status.isAsyncOperationRunning():
                seen_running = True
                progress = max(progress, int(status.progress()))
            elif seen_running or t > 1.0:
                break
            if self._stop_requested.is_set():
                self._stop_now(control, receive)
                return self._result(False, f"stopped by request at t={t:.2f} s", progress, t0, receive)
            if t > watchdog_s:
                self._stop_now(control, receive)
                return self._result(False, f"move did not finish within {watchdog_s:.1f} s", progress, t0, receive)
            time.sleep(WATCH_PERIOD_S)
        return self._check_final(receive, rows[-1], n, t0)

    def _check_final(self, receive, last_row: list[float], n: int, t0: float) -> MoveResult:
        """The pose read back must reach the last waypoint (receive data can lag a few ms: poll)."""
        target = np.asarray(last_row[:3])
        tolerance = self.config.final_pose_tolerance_m
        deadline = time.monotonic() + 0.5
        while True:
            with self._lock:
                T = pose_vector_to_matrix(np.asarray(receive.getActualTCPPose(), dtype=float))
                resting = _speed_norm(receive.getActualTCPSpeed()) < RESTING_SPEED_MPS
            error_m = float(np.linalg.norm(T[:3, 3] - target))
            if (error_m <= tolerance and resting) or time.monotonic() > deadline:
                break
            time.sleep(WATCH_PERIOD_S)
        if error_m > tolerance:
            return MoveResult(ok=False, stopped=False, final_T_base_tcp=T, waypoints_done=n - 1,
                              duration_s=time.monotonic() - t0,
                              reason=f"final pose {error_m * 1000:.1f} mm from the last waypoint "
                                     f"(tolerance {tolerance * 1000:.1f} mm)")
        R_target = pose_vector_to_matrix(np.asarray(last_row[:6]))[:3, :3]
        return MoveResult(ok=True, final_T_base_tcp=T, waypoints_done=n, duration_s=time.monotonic() - t0,
                          extra={"final_error_m": error_m,
                                 "final_error_deg": rotation_angle_deg(R_target.T @ T[:3, :3])})

    def _lost_link(self, reason: str, progress: int, t0: float) -> MoveResult:
        """After a lost link: reconnect with a receive interface (at most RECONNECT_TIMEOUT_S), wait for the
        arm to rest, and say what it saw. Without the kicks the controller's watchdog stops the arm."""
        seen, T = self._check_stopped_after_loss()
        log.warning("move stopped: %s; %s", reason, seen)
        return MoveResult(ok=False, stopped=True, reason=f"{reason}; {seen}", final_T_base_tcp=T,
                          waypoints_done=progress, duration_s=time.monotonic() - t0,
                          extra={"link_lost": reason, "after_reconnect": seen})

    def _check_stopped_after_loss(self) -> tuple[str, np.ndarray | None]:
        import rtde_receive  # noqa: PLC0415  (hardware SDK: imported only when connecting)

        host = self.config.host
        deadline = time.monotonic() + RECONNECT_TIMEOUT_S
        bound_ms = 1000.0 / WATCHDOG_HZ
        while time.monotonic() < deadline:
            try:
                probe_rtde(host, max(min(0.5, deadline - time.monotonic()), 0.05))
                receive = rtde_receive.RTDEReceiveInterface(host)
            except (RobotError, RuntimeError):
                time.sleep(0.1)
                continue
            try:
                if not _wait_first_data(receive):
                    continue
                rest_deadline = time.monotonic() + 1.0
                while (_speed_norm(receive.getActualTCPSpeed()) > RESTING_SPEED_MPS
                       and time.monotonic() < rest_deadline):
                    time.sleep(WATCH_PERIOD_S)
                runtime, robot_mode, safety_mode, speed_mps = _arm_activity(receive)
                T = pose_vector_to_matrix(np.asarray(receive.getActualTCPPose(), dtype=float))
            finally:
                try:
                    receive.disconnect()
                except RuntimeError:
                    pass
            where = "[" + ", ".join(f"{v:.4f}" for v in T[:3, 3]) + "] m"
            state = f"runtime state {runtime}, safety mode {safety_mode}, TCP speed {speed_mps * 1000:.1f} mm/s"
            if speed_mps <= RESTING_SPEED_MPS and runtime != mode_name(RuntimeState, RuntimeState.PLAYING):
                return f"reconnected: the arm is stopped at {where} ({state})", T
            return f"reconnected: the arm is NOT stopped, at {where} ({state})", T
        return (f"could not reconnect within {RECONNECT_TIMEOUT_S:g} s: the controller's watchdog stops the "
                f"arm within {bound_ms:.0f} ms of the last kick"), None

    def _result(self, ok: bool, reason: str, progress: int, t0: float, receive) -> MoveResult:
        T = None
        if receive is not None and not self._lost_reason:
            try:
                # Give the stop time to settle so the pose read back is where the arm rests.
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    with self._lock:
                        if _speed_norm(receive.getActualTCPSpeed()) <= RESTING_SPEED_MPS:
                            break
                    time.sleep(WATCH_PERIOD_S)
                with self._lock:
                    T = pose_vector_to_matrix(np.asarray(receive.getActualTCPPose(), dtype=float))
            except RuntimeError:
                T = None
        log.warning("move stopped: %s", reason)
        return MoveResult(ok=ok, stopped=True, reason=reason, final_T_base_tcp=T, waypoints_done=progress,
                          duration_s=time.monotonic() - t0)
