"""The emulated controller: robot and safety state, the ``rtde_control`` command handshake, motion in
real time, the record of executed motions and fault injection.

Every public method takes the lock; a tick thread (:meth:`Controller.run`) advances the state at about
500 Hz and publishes the RTDE output values as one dict that the stream threads read without locking.
Times are seconds since the controller started (the RTDE ``timestamp``); the start itself is
``t0_monotonic``, a ``time.monotonic()`` reading (CLOCK_MONOTONIC is system wide, so another process can
turn a record time into its own clock: ``t0_monotonic + t``).

The watchdog acts as the one the ur_rtde 1.6.5 control script sets (command 35 ``setWatchdog`` runs
``rtde_set_watchdog("input_int_register_0", f, "stop")``, register 24 with the upper offset): once set,
an RTDE input gap on that register longer than ``1 / f`` stops the program, and the arm with it, as a
program stop. A new program starts without a watchdog, unless its own body sets one before its main loop
(``Program.start_watchdog``): then it has that one from its start.
"""

from __future__ import annotations

import enum
import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from deftrack.core.transforms import matrix_to_pose_vector, pose_vector_to_matrix
from robot.emulator.arm import ArmModel
from robot.emulator.motion import Run, Target, group_targets, make_run
from robot.emulator.script import Program
from robot.motion import move_length_m
from robot.ur_protocol import RobotMode, RobotStatusBits, RuntimeState, SafetyMode, SafetyStatusBits, mode_name

log = logging.getLogger(__name__)

#: The PolyScope version the emulator reports (major, minor, bugfix, build), on RTDE and the dashboard.
CONTROLLER_VERSION = (5, 11, 1, 108318)
JOINT_RUNNING_MODE, JOINT_POWER_OFF_MODE = 253, 239



class ScriptCommand(enum.IntEnum):
    """Command ids of the ur_rtde 1.6.5 control script (``input_int_register_0``)."""

    CLEAR = 0
    MOVEJ = 1
    MOVEJ_IK = 2
    MOVEL = 3
    MOVEL_FK = 4
    SET_PAYLOAD = 17
    SET_TCP = 29
    PROTECTIVE_STOP = 31
    STOPL = 33
    STOPJ = 34
    SET_WATCHDOG = 35
    MOVE_PATH = 45
    IS_STEADY = 47
    STOP_SCRIPT = 255


READY, DONE = 1, 2
#: Deceleration of a protective or emergency stop, and of a stopl/stopj sent without one (m/s^2 along
#: the path, rad/s^2 for joints).
FAULT_DECEL = 10.0
PROGRAM_STOP_DECEL = 4.0
PROGRAM_START_DELAY_S = 0.03
#: RTDE output fields that never change: the emulated arm has no currents, forces or temperatures to report.
STATIC_OUTPUTS: dict[str, object] = {
    "target_qdd": [0.0] * 6, "target_current": [0.0] * 6, "target_moment": [0.0] * 6,
    "actual_current": [0.0] * 6, "joint_control_output": [0.0] * 6,
    "actual_TCP_force": [0.0] * 6, "ft_raw_wrench": [0.0] * 6, "actual_current_as_torque": [0.0] * 6,
    "actual_current_window": [0.0] * 6, "joint_temperatures": [30.0] * 6,
    "actual_execution_time": 0.05, "speed_scaling": 1.0, "target_speed_fraction": 1.0,
    "actual_momentum": 0.0, "actual_main_voltage": 48.0,
    "actual_tool_accelerometer": [0.0, 0.0, 9.81], "payload": 0.0, "payload_cog": [0.0, 0.0, 0.0],
    "payload_inertia": [0.0] * 6, "elbow_velocity": [0.0, 0.0, 0.0],
}
OUT_INT_NAMES = tuple(f"output_int_register_{i}" for i in range(48))
OUT_DOUBLE_NAMES = tuple(f"output_double_register_{i}" for i in range(48))
MAX_SAMPLES = 200_000
MAX_EVENTS = 10_000


@dataclass
class Motion:
    """One executed motion as the emulator recorded it."""

    id: int
    kind: str                      # "move_path", "movel", "movej"
    targets: list[Target]
    asynchronous: bool
    start_t: float
    end_t: float | None = None
    #: "done", "protective_stop", "emergency_stop", "stopl", "stopj", "program_stopped", "watchdog",
    #: "ik_failed"
    end_reason: str = ""
    samples: list[list[float]] = field(default_factory=list)  # [t, x, y, z, rx, ry, rz] TCP in base
    # internal
    groups: list[list[int]] = field(default_factory=list)
    run: Run | None = None
    run_index: int = -1
    run_start_t: float = 0.0
    total_length: float = 0.0
    length_done: float = 0.0
    progress_index: int = 0
    run_s: float = 0.0             # arc length of the current run at the last tick

    def to_dict(self) -> dict:
        return {
            "id": self.id, "kind": self.kind, "asynchronous": self.asynchronous,
            "targets": [
                {"kind": t.kind, "pose": list(t.pose), "speed": t.speed, "accel": t.accel, "blend_m": t.blend_m}
                for t in self.targets
            ],
            "start_t": self.start_t, "end_t": self.end_t, "end_reason": self.end_reason,
            "samples": self.samples,
        }


def _time_at(run: Run, s_m: float, t_max_s: float) -> float:
    """Time into ``run`` (s) at which its profile reaches arc length ``s_m``, by bisection on [0, t_max_s]."""
    lo, hi = 0.0, t_max_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if run.profile.at(mid)[0] < s_m:
            lo = mid
        else:
            hi = mid
    return hi


#: Kinds of injectable faults. ``drop_connections`` closes every client connection (the controller runs
#: on) and refuses new ones for ``refuse_s``.
FAULT_KINDS = ("protective_stop", "emergency_stop", "drop_connections")


@dataclass
class Fault:
    """A pending injected fault (one of FAULT_KINDS), fired ``after_s`` into the next (or current)
    motion, or when that motion has covered ``at_fraction`` of its path length."""

    kind: str
    after_s: float | None = None
    at_fraction: float | None = None
    armed_t: float | None = None   # start time of the motion it watches
    refuse_s: float = 2.0          # drop_connections only


@dataclass
class Watchdog:
    """An active ``rtde_set_watchdog``: ``register`` must be written at least at ``min_frequency_hz``."""

    register: str
    min_frequency_hz: float
    set_t: float
    #: Controller time the watchdog was last held off by unread input bytes (``_check_watchdog``), or None.
    deferred_since_t: float | None = None


class Controller:
    """State of one emulated UR controller."""

    def __init__(self, model: str = "ur5e", start_joints: np.ndarray | None = None,
                 T_flange_tcp: np.ndarray | None = None, rate_hz: float = 500.0) -> None:
        self.lock = threading.RLock()
        self.t0 = time.monotonic()
        self.period_s = 1.0 / rate_hz
        self.arm = ArmModel(model, T_flange_tcp)
        self.q = np.asarray(
            start_joints if start_joints is not None else (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0), dtype=float
        )
        self.pose = matrix_to_pose_vector(self.arm.fk_tcp(self.q))
        self.qd = np.zeros(6)
        self.tcp_speed = np.zeros(6)
        self.robot_mode = RobotMode.RUNNING
        self.safety_mode = SafetyMode.NORMAL
        self.safety_bits = SafetyStatusBits.NORMAL
        self.remote_control = True
        self.runtime_state = RuntimeState.STOPPED
        self.program: Program | None = None
        self._pending_program: tuple[Program, float] | None = None
        self.program_name = ""
        self.inputs: dict[str, object] = {}
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.executing_cmd = False
        self.pending_done = False      # a synchronous command is running; signal done when it ends
        self.async_wr_count = 0
        self.async_op_id = 0
        self.motion: Motion | None = None
        self.motions: list[Motion] = []
        self.events: list[dict] = []
        self.faults: list[Fault] = []
        self.watchdog: Watchdog | None = None
        #: Controller time of the last RTDE write of each input register.
        self.input_t: dict[str, float] = {}
        #: Sockets of RTDE sessions that write inputs (registered by the sessions).
        self.input_sockets: set = set()
        #: Called with ``refuse_s`` to drop every client connection (set by the server).
        self.drop_connections_hook: Callable[[float], object] | None = None
        self._stopping_for: str = ""
        self._last_tick_t = 0.0
        self.outputs: dict[str, object] = {}
        self._elbow_pose: list[float] = []     # the TCP pose the elbow position below was computed for
        self._elbow: list[float] = []
        self._publish(0.0)

    # ---- time, records -------------------------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() - self.t0

    def event(self, kind: str, /, **details: object) -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append({"t": round(self.now(), 4), "event": kind, **details})
        log.info("%s %s", kind, details)

    # ---- registers -----------------------------------------------------------------------------------
    @property
    def reg_offset(self) -> int:
        return self.program.reg_offset_int if self.program else 0

    def _in_int(self, i: int) -> int:
        return int(self.inputs.get(f"input_int_register_{i + self.reg_offset}", 0))

    def _in_double(self, i: int) -> float:
        return float(self.inputs.get(f"input_double_register_{i + self.reg_offset}", 0.0))

    def _set_out_int(self, i: int, value: int) -> None:
        self.out_int[i + self.reg_offset] = int(value)

    def set_inputs(self, values: dict[str, object], arrival_t: float | None = None) -> None:
        """Apply an RTDE input package that arrived at controller time ``arrival_t`` (s; now if None)."""
        # The write time is the arrival (the kernel's, from the session), taken before the lock: a tick
        # thread that holds the lock for a while on a busy machine must not make a timely write look late
        # to the watchdog.
        now = self.now() if arrival_t is None else min(arrival_t, self.now())
        for name in values:
            self.input_t[name] = now
        with self.lock:
            self.inputs.update(values)

    def _write_async_progress(self, value: int) -> None:
        # Same bit layout as the control script: op id in bits 24-30, write count 16-23, running bit 15.
        self.async_wr_count = (self.async_wr_count + 1) % 128
        if value == 0:
            self.async_op_id = (self.async_op_id + 1) % 128
        word = self.async_wr_count * 65536 + self.async_op_id * 16777216
        if value >= 0:
            word += min(value, 32767) + 32768
        self._set_out_int(2, word)

    # ---- program life ----------------------------------------------------------------------------------
    def start_program(self, program: Program) -> str:
        """Accept an uploaded program; it starts PROGRAM_START_DELAY_S later (the controller compiles it
        first, which also lets the client's "clear" reach the registers before the new script reads them).
        Returns "" or why it will not start."""
        with self.lock:
            reason = self._refusal()
            if reason:
                self.event("program_not_started", program=program.name, reason=reason)
                return reason
            if self.runtime_state == RuntimeState.PLAYING:
                self._stop_program("replaced by a new program")
            self._pending_program = (program, self.now() + PROGRAM_START_DELAY_S)
            return ""

    def _refusal(self) -> str:
        if not self.remote_control:
            return "robot is in local control"
        if self.robot_mode != RobotMode.RUNNING:
            return f"robot mode is {self.robot_mode_name()}"
        if self.safety_mode != SafetyMode.NORMAL:
            return f"safety mode is {self.safety_mode_name()}"
        return ""

    def _start_pending_program(self, now: float) -> None:
        if self._pending_program is None or now < self._pending_program[1]:
            return
        program = self._pending_program[0]
        self._pending_program = None
        reason = self._refusal()
        if reason:
            self.event("program_not_started", program=program.name, reason=reason)
            return
        self.program = program
        self.program_name = program.name
        # A program that sets a watchdog in its own body before its main loop has it from its first
        # instruction: no client command can start a move before it (see robot.emulator.script).
        self.watchdog = (Watchdog(program.start_watchdog[0], program.start_watchdog[1], now)
                         if program.start_watchdog and program.start_watchdog[1] > 0 else None)
        self.runtime_state = RuntimeState.PLAYING
        self.executing_cmd = False
        self.pending_done = False
        # A new script starts its async counters from zero, as the real control script does.
        self.async_wr_count = 0
        self.async_op_id = 0
        self._write_async_progress(-1)
        self._set_out_int(0, READY)
        self.event("program_started", program=program.name, reg_offset_int=program.reg_offset_int,
                   path_targets=len(program.path),
                   watchdog_hz=self.watchdog.min_frequency_hz if self.watchdog else None)

    def _stop_program(self, reason: str, motion_reason: str = "program_stopped") -> None:
        if self.runtime_state != RuntimeState.PLAYING:
            return
        self.runtime_state = RuntimeState.STOPPED
        self.executing_cmd = False
        self.pending_done = False
        self.watchdog = None
        if self.motion is not None and self.motion.end_t is None:
            self._begin_stop(PROGRAM_STOP_DECEL, motion_reason)
        self.event("program_stopped", reason=reason)

    def _inputs_pending(self) -> list[str]:
        """The peers ("host:port") of the input sessions that have received bytes their threads have not
        read yet. On a busy machine this emulator's session thread can run late; a write that has arrived
        is not a missing kick."""
        sockets = list(self.input_sockets)
        if not sockets:
            return []
        try:
            readable, _, _ = select.select(sockets, [], [], 0)
        except (OSError, ValueError):   # a socket closed meanwhile
            return []
        pending = []
        for sock in readable:
            try:
                if sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT):   # data, not the end of the connection
                    host, port = sock.getpeername()[:2]
                    pending.append(f"{host}:{port}")
            except (BlockingIOError, OSError):
                pass
        return pending

    def _check_watchdog(self, now: float) -> None:
        """Stop the program when the watched input register went unwritten longer than 1 / f."""
        wd = self.watchdog
        if wd is None or self.runtime_state != RuntimeState.PLAYING:
            return
        last_t = max(self.input_t.get(wd.register, wd.set_t), wd.set_t)
        gap_s = now - last_t
        if gap_s <= 1.0 / wd.min_frequency_hz:
            return
        pending = self._inputs_pending()
        if not pending:
            self.event("watchdog", register=wd.register, min_frequency_hz=wd.min_frequency_hz,
                       last_write_t=round(last_t, 5), gap_s=round(gap_s, 5))
            self._stop_program("watchdog", motion_reason="watchdog")
        elif wd.deferred_since_t is None or wd.deferred_since_t < last_t:
            # Recorded once per late write, so that a record without a watchdog event shows what held it.
            wd.deferred_since_t = now
            self.event("watchdog_deferred", register=wd.register, last_write_t=round(last_t, 5),
                       gap_s=round(gap_s, 5), pending=pending)

    def stop_program(self, reason: str = "dashboard stop") -> None:
        with self.lock:
            self._stop_program(reason)

    # ---- commands ----------------------------------------------------------------------------------------
    def _script_step(self) -> None:
        """One pass of the control script's main loop."""
        if self.runtime_state != RuntimeState.PLAYING:
            return
        cmd = self._in_int(0)
        if self.pending_done:
            if self.motion is None or self.motion.end_t is not None:
                self.pending_done = False
                self._set_out_int(0, DONE)
            return
        if cmd != 0 and not self.executing_cmd:
            self.executing_cmd = True
            self._process(cmd)
            if self.runtime_state == RuntimeState.PLAYING and not self.pending_done:
                self._set_out_int(0, DONE)
        elif cmd == 0:
            self.executing_cmd = False
            self._set_out_int(0, READY)

    def _pose_regs(self, first: int = 0) -> list[float]:
        return [self._in_double(first + i) for i in range(6)]

    def _process(self, cmd: int) -> None:
        C = ScriptCommand
        try:
            name = C(cmd).name.lower()
        except ValueError:
            name = f"cmd_{cmd}"
        asynchronous = self._in_int(1) == 1
        details: dict[str, object] = {"id": cmd, "async": asynchronous}
        if cmd in (C.MOVEJ, C.MOVEL):
            target = Target("j" if cmd == C.MOVEJ else "l", tuple(self._pose_regs()), self._in_double(6),
                            self._in_double(7), 0.0)
            details.update(target=list(target.pose), speed=target.speed, accel=target.accel)
            self._start_motion(name, [target], asynchronous)
        elif cmd == C.MOVE_PATH:
            targets = self.program.path if self.program else []
            details.update(targets=len(targets))
            self._start_motion("move_path", list(targets), asynchronous)
        elif cmd in (C.STOPL, C.STOPJ):
            decel = self._in_double(0)
            details.update(decel=decel)
            if self.motion is not None and self.motion.end_t is None:
                self._begin_stop(decel if decel > 0 else FAULT_DECEL, name)
                if not asynchronous:
                    self.pending_done = True
        elif cmd == C.SET_TCP:
            pose = self._pose_regs()
            details.update(tcp=pose)
            self._set_tcp(pose_vector_to_matrix(pose))
        elif cmd == C.PROTECTIVE_STOP:
            self._fault("protective_stop", "triggerProtectiveStop")
        elif cmd == C.SET_WATCHDOG:
            frequency_hz = self._in_double(0)
            details.update(min_frequency_hz=frequency_hz)
            if frequency_hz > 0:
                self.watchdog = Watchdog(f"input_int_register_{self.reg_offset}", frequency_hz, self.now())
        elif cmd == C.STOP_SCRIPT:
            self._stop_program("stop script command")
        else:
            details.update(doubles=self._pose_regs(), ints=[self._in_int(i) for i in range(1, 4)])
        self.event("command", name=name, **details)

    def _set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        self.arm.set_tcp(T_flange_tcp)
        self.pose = matrix_to_pose_vector(self.arm.fk_tcp(self.q))

    # ---- motion -----------------------------------------------------------------------------------------
    def _start_motion(self, kind: str, targets: list[Target], asynchronous: bool) -> None:
        if self.motion is not None and self.motion.end_t is None:
            self._end_motion("replaced")
        now = self.now()
        motion = Motion(id=len(self.motions) + 1, kind=kind, targets=targets, asynchronous=asynchronous,
                        start_t=now, groups=group_targets(targets))
        T_prev = pose_vector_to_matrix(self.pose)
        for target in targets:
            if target.kind == "l":
                T_target = pose_vector_to_matrix(target.pose)
                motion.total_length += move_length_m(T_prev, T_target)
                T_prev = T_target
        motion.samples.append([round(now, 5), *map(float, self.pose)])
        self.motion = motion
        if len(self.motions) >= 1000:
            self.motions.pop(0)
        self.motions.append(motion)
        for fault in self.faults:
            if fault.armed_t is None:
                fault.armed_t = now
        if asynchronous:
            self._write_async_progress(0)
        else:
            self.pending_done = True
        self._next_run(motion, now)

    def _next_run(self, motion: Motion, now: float) -> None:
        if motion.run is not None:
            motion.length_done += motion.run.length if motion.run.kind == "l" else 0.0
        motion.run_index += 1
        if motion.run_index >= len(motion.groups):
            self._end_motion("done", now)
            return
        group = motion.groups[motion.run_index]
        start = self.pose if motion.targets[group[0]].kind == "l" else self.q
        motion.run = make_run(start, motion.targets, group)
        motion.run_start_t = now
        motion.run_s = 0.0
        if motion.asynchronous and group[0] != motion.progress_index:
            motion.progress_index = group[0]
            self._write_async_progress(group[0])

    def _begin_stop(self, decel: float, reason: str) -> None:
        motion = self.motion
        if motion is None or motion.run is None or motion.end_t is not None:
            return
        motion.run.stop(self.now() - motion.run_start_t, decel)
        motion.run_start_t = self.now()
        motion.run_s = 0.0
        motion.groups = motion.groups[: motion.run_index + 1]
        self._stopping_for = reason

    def _end_motion(self, reason: str, end_t: float | None = None) -> None:
        """End the current motion at ``end_t`` (controller s; now by default)."""
        motion = self.motion
        if motion is None or motion.end_t is not None:
            return
        motion.end_t = self.now() if end_t is None else end_t
        motion.end_reason = reason
        if motion.samples and motion.samples[-1][0] >= round(motion.end_t, 5):
            motion.samples.pop()   # this tick's sample is the end sample, stamped at the profile's end
        motion.samples.append([round(motion.end_t, 5), *map(float, self.pose)])
        self.qd[:] = 0.0
        self.tcp_speed[:] = 0.0
        if motion.asynchronous and reason in ("done", "stopl", "stopj"):
            self._write_async_progress(-1)
        self.event("motion_end", motion=motion.id, reason=reason, samples=len(motion.samples))

    def _advance_motion(self, now: float) -> None:
        motion = self.motion
        if motion is None or motion.end_t is not None or motion.run is None:
            return
        run = motion.run
        point, _, index = run.sample(now - motion.run_start_t)
        q_prev, pose_prev = self.q.copy(), self.pose.copy()
        if run.kind == "l":
            # The joints extrapolated at their last speed start the solve within micrometres of it.
            q_guess = self.q + self.qd * (now - self._last_tick_t)
            q = self.arm.ik_tcp(pose_vector_to_matrix(point), self.q, q_guess)
            if q is None:
                # As on the real controller, an unreachable pose halts the program where the arm is.
                self.event("ik_failed", pose=[float(v) for v in point])
                self._end_motion("ik_failed")
                self._stop_program("inverse kinematics failed")
                return
            self.q = q
            self.pose = point
        else:
            self.q = point
            self.pose = matrix_to_pose_vector(self.arm.fk_tcp(point))
        dt = max(now - self._last_tick_t, 1e-4)
        self.qd = (self.q - q_prev) / dt
        self.tcp_speed = (self.pose - pose_prev) / dt
        if len(motion.samples) < MAX_SAMPLES:
            if run.kind == "l":
                # The arm passes exactly through every waypoint; record those the tick stepped over, so
                # the record does not depend on how late a tick came on a loaded machine.
                s_now = run.profile.at(now - motion.run_start_t)[0]
                for k in np.flatnonzero((run.cum[1:-1] > motion.run_s) & (run.cum[1:-1] < s_now)) + 1:
                    t_k = motion.run_start_t + _time_at(run, float(run.cum[k]), now - motion.run_start_t)
                    motion.samples.append([round(t_k, 5), *map(float, run.points[k])])
                motion.run_s = s_now
            motion.samples.append([round(now, 5), *map(float, self.pose)])
        if motion.asynchronous and index != motion.progress_index and self.runtime_state == RuntimeState.PLAYING:
            motion.progress_index = index
            self._write_async_progress(index)
        if now - motion.run_start_t >= run.duration:
            # The run ended at its profile's own end, not at this (possibly late) tick.
            end_t = motion.run_start_t + run.duration
            if self._stopping_for:
                reason, self._stopping_for = self._stopping_for, ""
                self._end_motion(reason, end_t)
            else:
                self._next_run(motion, end_t)

    def fraction_done(self) -> float:
        motion = self.motion
        if motion is None or motion.run is None or motion.total_length <= 0:
            return 0.0
        s, _ = motion.run.profile.at(self.now() - motion.run_start_t)
        return (motion.length_done + (s if motion.run.kind == "l" else 0.0)) / motion.total_length

    # ---- faults -------------------------------------------------------------------------------------------
    def inject(self, kind: str, after_s: float | None = None, at_fraction: float | None = None,
               refuse_s: float = 2.0) -> None:
        """Arm a fault (one of FAULT_KINDS); with neither ``after_s`` nor ``at_fraction`` it fires now."""
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {kind!r}: expected one of {', '.join(FAULT_KINDS)}")
        if kind == "drop_connections" and self.drop_connections_hook is None:
            raise ValueError("drop_connections needs the emulator's server")
        with self.lock:
            fault = Fault(kind, after_s, at_fraction, None, float(refuse_s))
            if after_s is None and at_fraction is None:
                self._fire(fault)
                return
            fault.armed_t = self.now() if self.motion is not None and self.motion.end_t is None else None
            self.faults.append(fault)
            self.event("fault_armed", kind=kind, after_s=after_s, at_fraction=at_fraction)

    def _fire(self, fault: Fault) -> None:
        if fault.kind == "drop_connections":
            self.event("fault", kind=fault.kind, fraction=round(self.fraction_done(), 4))
            self.drop_connections_hook(fault.refuse_s)
        else:
            self._fault(fault.kind, "injected")

    def _check_faults(self, now: float) -> None:
        for fault in list(self.faults):
            if fault.armed_t is None:
                continue
            due = fault.after_s is not None and now - fault.armed_t >= fault.after_s
            due = due or (fault.at_fraction is not None and self.motion is not None
                          and self.motion.end_t is None and self.fraction_done() >= fault.at_fraction)
            if due:
                self.faults.remove(fault)
                self._fire(fault)

    def _fault(self, kind: str, cause: str) -> None:
        fraction = self.fraction_done()
        if kind == "protective_stop":
            self.safety_mode = SafetyMode.PROTECTIVE_STOP
            self.safety_bits = SafetyStatusBits.PROTECTIVE_STOPPED
        elif kind == "emergency_stop":
            self.safety_mode = SafetyMode.ROBOT_EMERGENCY_STOP
            self.safety_bits = SafetyStatusBits.ROBOT_EMERGENCY_STOPPED | SafetyStatusBits.EMERGENCY_STOPPED
        else:
            raise ValueError(f"unknown fault {kind!r}: expected one of {', '.join(FAULT_KINDS)}")
        self.event(kind, cause=cause, fraction=round(fraction, 4))
        if self.motion is not None and self.motion.end_t is None:
            self._begin_stop(FAULT_DECEL, kind)
        # The controller halts the program: the script never signals "done" for the interrupted move.
        if self.runtime_state == RuntimeState.PLAYING:
            self.runtime_state = RuntimeState.STOPPED
            self.executing_cmd = False
            self.pending_done = False
            self.event("program_stopped", reason=kind)
        if kind == "emergency_stop":
            self.robot_mode = RobotMode.POWER_OFF

    def unlock_protective_stop(self) -> bool:
        with self.lock:
            if self.safety_mode != SafetyMode.PROTECTIVE_STOP:
                return False
            self.safety_mode = SafetyMode.NORMAL
            self.safety_bits = SafetyStatusBits.NORMAL
            self.event("protective_stop_unlocked")
            return True

    def clear_faults(self) -> None:
        """Release any stop, power on and release brakes (as an operator at the pendant would)."""
        with self.lock:
            self.faults.clear()
            self.safety_mode = SafetyMode.NORMAL
            self.safety_bits = SafetyStatusBits.NORMAL
            self.robot_mode = RobotMode.RUNNING
            self.event("faults_cleared")

    def set_robot_mode(self, mode: str) -> None:
        with self.lock:
            names = sorted(m.name.lower() for m in RobotMode)
            if mode not in names:
                raise ValueError(f"robot mode must be one of {names}, got {mode!r}")
            self.robot_mode = RobotMode[mode.upper()]
            if mode != "running":
                self._stop_program(f"robot mode {mode}")
            self.event("robot_mode", mode=mode)

    def robot_mode_name(self) -> str:
        return mode_name(RobotMode, self.robot_mode)

    def safety_mode_name(self) -> str:
        return mode_name(SafetyMode, self.safety_mode)

    # ---- tick ---------------------------------------------------------------------------------------------
    def tick(self) -> None:
        with self.lock:
            now = self.now()
            self._check_faults(now)
            self._check_watchdog(now)
            self._start_pending_program(now)
            self._advance_motion(now)
            self._script_step()
            self._last_tick_t = now
            self._publish(now)

    def run(self, stop: threading.Event) -> None:
        """Tick until ``stop`` is set."""
        next_t = time.monotonic()
        while not stop.is_set():
            self.tick()
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            else:
                next_t = time.monotonic()   # fell behind (busy machine): do not try to catch up
                time.sleep(0)               # but let the session threads take the lock in between

    def _publish(self, now: float) -> None:
        # Once per tick (500 Hz): only what changes is built here, the rest is STATIC_OUTPUTS, so that the
        # tick leaves time (and the interpreter) to the RTDE session threads.
        powered = self.robot_mode in (RobotMode.IDLE, RobotMode.RUNNING, RobotMode.POWER_ON)
        playing = self.runtime_state == RuntimeState.PLAYING
        q, qd = np.asarray(self.q, dtype=float).tolist(), np.asarray(self.qd, dtype=float).tolist()
        pose, speed = np.asarray(self.pose, dtype=float).tolist(), np.asarray(self.tcp_speed, dtype=float).tolist()
        if pose != self._elbow_pose:
            T_base_flange = pose_vector_to_matrix(pose) @ self.arm.T_tcp_flange
            self._elbow_pose, self._elbow = pose, (T_base_flange[:3, 3] * 0.5).tolist()
        out: dict[str, object] = dict(STATIC_OUTPUTS)
        out.update({
            "timestamp": now,
            "target_q": q, "actual_q": q, "target_qd": qd, "actual_qd": qd,
            "actual_TCP_pose": pose, "target_TCP_pose": pose, "actual_TCP_speed": speed, "target_TCP_speed": speed,
            "tcp_offset": self.arm.tcp_offset,
            "actual_joint_voltage": [48.0 if powered else 0.0] * 6,
            "joint_mode": [JOINT_RUNNING_MODE if powered else JOINT_POWER_OFF_MODE] * 6,
            "robot_mode": self.robot_mode, "safety_mode": self.safety_mode, "safety_status": self.safety_mode,
            "runtime_state": self.runtime_state,
            "robot_status_bits": int((RobotStatusBits.POWER_ON if powered else 0)
                                     | (RobotStatusBits.PROGRAM_RUNNING if playing else 0)),
            "safety_status_bits": int(self.safety_bits),
            "actual_robot_voltage": 48.0 if powered else 0.0, "actual_robot_current": 0.5 if powered else 0.0,
            "elbow_position": self._elbow,
        })
        out.update(zip(OUT_INT_NAMES, self.out_int, strict=True))
        out.update(zip(OUT_DOUBLE_NAMES, self.out_double, strict=True))
        self.outputs = out

    # ---- reports --------------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        with self.lock:
            return {
                "t": self.now(), "t0_monotonic": self.t0,
                "robot_mode": self.robot_mode_name(), "safety_mode": self.safety_mode_name(),
                "runtime_state": "playing" if self.runtime_state == RuntimeState.PLAYING else "stopped",
                "program": self.program_name, "remote_control": self.remote_control,
                "q": list(self.q), "tcp_pose": list(self.pose),
                "tcp_offset": list(matrix_to_pose_vector(self.arm.T_flange_tcp)),
                "moving": self.motion is not None and self.motion.end_t is None,
                "kinematics": self.arm.source, "pending_faults": len(self.faults),
            }
