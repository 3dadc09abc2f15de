"""Run the UR controller emulator in a child process and talk to its control channel.

The real ``ur_rtde`` client must never share a process with the emulator (its constructors hold the
GIL), so tests and integrators start it like this::

    from robot.emulator.process import EmulatorProcess

    with EmulatorProcess(host="127.0.0.11") as emu:        # ports 30004/29999/30003 + control 30099
        robot = URRobot(RobotConfig(backend="ur", host=emu.host))
        emu.inject_protective_stop(at_fraction=0.5)         # fires half way along the next motion
        ...
        motion = emu.motions()[-1]                          # what the arm really did
        motion["samples"]                                   # [[t, x, y, z, rx, ry, rz], ...] TCP in base

Use one loopback address per emulator (127.0.0.2, 127.0.0.3, ...) so several can run at once.
"""

from __future__ import annotations

import ctypes  # noqa: PLC0415
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence

from robot.base import RobotError
from robot.emulator.server import CONTROL_PORT
from robot.ur_protocol import Port


def _die_with_parent() -> None:
    """In the child: get SIGTERM when the parent dies (Linux), so a killed test run leaves no emulator."""
    try:

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


#: How long :meth:`EmulatorProcess.start` waits for the child to listen (s). Its start (the interpreter,
#: numpy, Pinocchio) takes 2-3.5 s on this 2-core machine under its usual load and was seen to take over
#: 10 s with two busy loops on its core. A child that cannot start exits and is reported at once, so this
#: only bounds a child that hangs.
START_TIMEOUT_S = 60.0


class EmulatorError(RobotError):
    """The emulator did not start, or its control channel refused a request."""


class EmulatorProcess:
    """The emulator as a child process (``python -m robot.emulator``).

    host          : loopback address to bind (each emulator needs its own).
    model         : UR model (``ur3e``, ``ur5e``, ``ur10e``, ``ur16e``).
    start_joints  : (6,) joint positions at start, rad.
    tcp_offset    : (6,) TCP offset in the flange frame at start, UR pose vector (m, rad).
    control_port  : port of the JSON-lines control channel.
    power_off     : start with the arm powered off.
    local_control : start in local control (dashboard says "false" to ``is in remote control``).
    start_timeout_s : how long to wait for all ports to accept connections.
    """

    def __init__(self, host: str = "127.0.0.2", model: str = "ur5e",
                 start_joints: Sequence[float] | None = None, tcp_offset: Sequence[float] | None = None,
                 control_port: int = CONTROL_PORT, power_off: bool = False, local_control: bool = False,
                 start_timeout_s: float = START_TIMEOUT_S, log_level: str = "WARNING") -> None:
        self.host = host
        self.control_port = control_port
        self.start_timeout_s = start_timeout_s
        self._args = [sys.executable, "-m", "robot.emulator", "--host", host, "--model", model,
                      "--control-port", str(control_port), "--log-level", log_level]
        if start_joints is not None:
            self._args += ["--start-joints", ",".join(repr(float(v)) for v in start_joints)]
        if tcp_offset is not None:
            self._args += ["--tcp", ",".join(repr(float(v)) for v in tcp_offset)]
        if power_off:
            self._args.append("--power-off")
        if local_control:
            self._args.append("--local-control")
        self._proc: subprocess.Popen | None = None

    # ---- life -------------------------------------------------------------------------------------------
    def start(self) -> EmulatorProcess:
        """Start the process and wait until it has bound its address and every port accepts connections."""
        self._proc = subprocess.Popen(self._args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                                      preexec_fn=_die_with_parent)
        deadline = time.monotonic() + self.start_timeout_s
        output: list[str] = []
        # The first line says it listens (or why it cannot): another process on the same address would
        # otherwise answer the port probes below.
        while not any("listening on" in line for line in output):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.stop()
                raise EmulatorError(f"emulator on {self.host} did not start within {self.start_timeout_s} s")
            ready, _, _ = select.select([self._proc.stdout], [], [], min(remaining, 0.2))
            if ready:
                line = self._proc.stdout.readline()
                if not line:
                    self._proc.wait(timeout=5)
                    text = " ".join(x.strip() for x in output)[-500:]
                    self.stop()
                    raise EmulatorError(f"emulator on {self.host} exited at start: {text}")
                output.append(line)
        pending = [*map(int, Port), self.control_port]
        while pending:
            if time.monotonic() > deadline:
                self.stop()
                raise EmulatorError(f"emulator on {self.host} did not open ports {pending} within "
                                    f"{self.start_timeout_s} s")
            try:
                with socket.create_connection((self.host, pending[0]), timeout=0.5):
                    pass
                pending.pop(0)
            except OSError:
                time.sleep(0.05)
        self.request("clear")   # forget the probe connections
        return self

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM the process and wait for it (SIGKILL after ``timeout_s``); returns its exit code."""
        proc, self._proc = self._proc, None
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout_s)
        if proc.stdout:
            proc.stdout.close()
        return proc.returncode

    @property
    def pid(self) -> int | None:
        """The child's process id (None when not started)."""
        return None if self._proc is None else self._proc.pid

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- control channel -----------------------------------------------------------------------------------
    def request(self, cmd: str, timeout_s: float = 5.0, **params: object) -> object:
        """Send one control-channel request and return its result (raises EmulatorError on refusal)."""
        try:
            with socket.create_connection((self.host, self.control_port), timeout=timeout_s) as sock:
                sock.sendall((json.dumps({"cmd": cmd, **params}) + "\n").encode())
                with sock.makefile("r", encoding="utf-8") as reader:
                    line = reader.readline()
        except OSError as exc:
            raise EmulatorError(f"emulator control channel {self.host}:{self.control_port}: {exc}") from None
        if not line:
            raise EmulatorError(f"emulator control channel {self.host}:{self.control_port} closed without answer")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise EmulatorError(f"emulator refused {cmd!r}: {reply.get('error')}")
        return reply["result"]

    def state(self) -> dict:
        """Robot mode, safety mode, runtime state, program, joints ``q`` (rad), ``tcp_pose`` (UR pose
        vector), ``tcp_offset``, ``moving``."""
        return self.request("state")  # type: ignore[return-value]

    def motions(self, since_id: int = 0) -> list[dict]:
        """Executed motions, oldest first: ``id``, ``kind`` (move_path / movel / movej), ``targets``
        (pose, speed, accel, blend_m), ``start_t``, ``end_t``, ``end_reason`` (done, protective_stop,
        emergency_stop, stopl, stopj, program_stopped, watchdog, ik_failed) and ``samples``
        [[t, x, y, z, rx, ry, rz], ...]: the TCP in the base frame (m, rad) at every controller tick, t in
        controller seconds; ``t0_monotonic`` + t is the same instant on this machine's ``time.monotonic()``."""
        return self.request("motions", since_id=since_id)  # type: ignore[return-value]

    def commands(self) -> list[dict]:
        """Commands the control script received, oldest first: ``t``, ``name`` (movel, move_path, stopl,
        set_tcp, stop_script, ...), ``id`` and the command's arguments."""
        return self.request("commands")  # type: ignore[return-value]

    def events(self) -> list[dict]:
        """Everything the emulator logged: connections, dashboard commands, programs, commands, faults."""
        return self.request("events")  # type: ignore[return-value]

    def inject_protective_stop(self, after_s: float | None = None, at_fraction: float | None = None) -> None:
        """Protective stop ``after_s`` seconds into the next (or current) motion, or when it has covered
        ``at_fraction`` of its path length; now when neither is given. The arm stops, the program stops,
        ``safety_status_bits`` bit 2 is set and the interrupted command never signals done."""
        self.request("inject", fault="protective_stop", after_s=after_s, at_fraction=at_fraction)

    def inject_emergency_stop(self, after_s: float | None = None, at_fraction: float | None = None) -> None:
        """Like :meth:`inject_protective_stop` for an emergency stop (bits 6 and 7; arm powered off)."""
        self.request("inject", fault="emergency_stop", after_s=after_s, at_fraction=at_fraction)

    def inject_drop_connections(self, after_s: float | None = None, at_fraction: float | None = None,
                                refuse_s: float = 2.0) -> None:
        """:meth:`drop_connections` scheduled like :meth:`inject_protective_stop`: ``after_s`` seconds into
        the next (or current) motion, or when it has covered ``at_fraction`` of its path length."""
        self.request("inject", fault="drop_connections", after_s=after_s, at_fraction=at_fraction,
                     refuse_s=refuse_s)

    def clear_faults(self) -> None:
        """Release stops, power on, release brakes."""
        self.request("clear_faults")

    def drop_connections(self, refuse_s: float = 2.0) -> int:
        """Close every client connection (RTDE, dashboard, script) and refuse new ones for ``refuse_s``
        seconds; the controller itself keeps running. Returns the number of connections closed.

        With ``refuse_s`` 0 ur_rtde 1.6.5 reconnects at once from its own thread, and that reconnect can
        loop or crash the client later: keep it at a second or more to model a pulled cable."""
        return int(self.request("drop_connections", refuse_s=refuse_s))  # type: ignore[arg-type]

    def set_robot_mode(self, mode: str) -> None:
        """``power_off``, ``idle``, ``running``, ... (a program stops when the mode is not running)."""
        self.request("set_robot_mode", mode=mode)

    def set_remote_control(self, enabled: bool) -> None:
        """Remote or local control; in local control uploaded programs do not start."""
        self.request("set_remote_control", enabled=enabled)

    def set_joints(self, q: Sequence[float]) -> dict:
        """Put the (resting) arm at joints ``q`` (6,) rad."""
        return self.request("set_joints", q=[float(v) for v in q])  # type: ignore[return-value]
