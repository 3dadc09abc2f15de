"""A UR controller emulator the real ``ur_rtde`` client connects to.

Run it as its own process (the client's constructors hold the GIL, so the emulator cannot live in the
client's process)::

    deftrack-ur-emulator --host 127.0.0.2 --model ur5e --start-joints 0,-1.5708,1.5708,-1.5708,-1.5708,0

It listens on RTDE 30004, dashboard 29999, script 30003 and a JSON-lines control channel (30099) for
tests and integrators (see ``robot/emulator/README.md``). SIGTERM or SIGINT stop it cleanly.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import socket
import struct
import threading
import time
from collections.abc import Callable

import numpy as np

from deftrack.core.cli import EXIT_OK, add_common_options, parse_args, run_cli
from deftrack.core.errors import DeftrackError
from deftrack.core.transforms import pose_vector_to_matrix
from robot.emulator import dashboard
from robot.emulator.controller import FAULT_KINDS, Controller
from robot.emulator.rtde_session import RtdeSession
from robot.emulator.script import ScriptError, parse_program
from robot.ur_protocol import Port

log = logging.getLogger("robot.emulator")

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = int(Port.RTDE), int(Port.DASHBOARD), int(Port.SCRIPT)
#: The emulator's own JSON-lines control channel (not a UR port).
CONTROL_PORT = 30099
MAX_LINE_BYTES = 65536
MAX_SCRIPT_BYTES = 4 * 1024 * 1024
POLL_S = 0.2
PROG = "deftrack-ur-emulator"


class EmulatorServer:
    """All listening ports of one emulated controller on one loopback address."""

    def __init__(self, controller: Controller, host: str = "127.0.0.1", rtde_port: int = RTDE_PORT,
                 dashboard_port: int = DASHBOARD_PORT, script_port: int = SCRIPT_PORT,
                 control_port: int = CONTROL_PORT) -> None:
        self.controller = controller
        self.host = host
        self.ports = {"rtde": rtde_port, "dashboard": dashboard_port, "script": script_port,
                      "control": control_port}
        self.stop_event = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listeners: list[socket.socket] = []
        self._clients: set[socket.socket] = set()
        self._clients_lock = threading.Lock()
        self._refuse_until = 0.0
        controller.drop_connections_hook = self.drop_connections

    # ---- life -----------------------------------------------------------------------------------------------
    def start(self) -> None:
        handlers: dict[str, Callable[[socket.socket], None]] = {
            "rtde": self._serve_rtde, "dashboard": self._serve_dashboard, "script": self._serve_script,
            "control": self._serve_control,
        }
        for name, port in self.ports.items():
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind((self.host, port))
            except OSError as exc:
                sock.close()
                self.close()
                raise OSError(f"cannot listen on {self.host}:{port} ({name}): {exc.strerror}") from None
            sock.listen(8)
            sock.settimeout(POLL_S)
            self._listeners.append(sock)
            self._spawn(self._accept_loop, sock, name, handlers[name])
        self._spawn(self.controller.run, self.stop_event)
        log.info("UR emulator listening on %s (rtde %d, dashboard %d, script %d, control %d)", self.host,
                 *self.ports.values())

    def _spawn(self, target: Callable, *args: object) -> threading.Thread:
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads.append(thread)
        return thread

    def close(self) -> None:
        self.stop_event.set()
        for sock in self._listeners:
            sock.close()
        self.drop_connections(0.0)
        for thread in self._threads:
            thread.join(timeout=2.0)

    def drop_connections(self, refuse_s: float = 0.0) -> int:
        """Close every client socket except the control channel's; refuse new ones for ``refuse_s``."""
        self._refuse_until = time.monotonic() + refuse_s
        with self._clients_lock:
            clients = list(self._clients)
            self._clients.clear()
        for sock in clients:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        self.controller.event("connections_dropped", count=len(clients), refuse_s=refuse_s)
        return len(clients)

    def _accept_loop(self, listener: socket.socket, name: str, handler: Callable[[socket.socket], None]) -> None:
        while not self.stop_event.is_set():
            try:
                sock, peer = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if name != "control" and time.monotonic() < self._refuse_until:
                sock.close()
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(POLL_S)
            if name != "control":
                with self._clients_lock:
                    self._clients.add(sock)
            self.controller.event("connect", port=name, peer=f"{peer[0]}:{peer[1]}")
            self._spawn(self._run_handler, handler, sock, name, f"{peer[0]}:{peer[1]}")

    def _run_handler(self, handler: Callable[[socket.socket], None], sock: socket.socket, name: str,
                     peer: str) -> None:
        try:
            handler(sock)
        except (OSError, ValueError, struct.error) as exc:
            log.debug("%s connection ended: %s", name, exc)
        finally:
            with self._clients_lock:
                self._clients.discard(sock)
            sock.close()
            self.controller.event("disconnect", port=name, peer=peer)

    # ---- socket helpers -----------------------------------------------------------------------------------
    def _recv(self, sock: socket.socket, n: int) -> bytes:
        """Up to ``n`` bytes; b"" when the peer closed or the server stops."""
        while not self.stop_event.is_set():
            try:
                return sock.recv(n)
            except TimeoutError:
                continue
        return b""

    def _lines(self, sock: socket.socket):
        """Yield decoded text lines until the peer closes (a line longer than the limit ends it)."""
        buffer = b""
        while True:
            while b"\n" not in buffer:
                chunk = self._recv(sock, 4096)
                if not chunk:
                    return
                buffer += chunk
                if len(buffer) > MAX_LINE_BYTES:
                    raise ValueError("line too long")
            line, buffer = buffer.split(b"\n", 1)
            yield line.decode("utf-8", "replace").rstrip("\r")

    # ---- RTDE 30004 -----------------------------------------------------------------------------------------
    def _serve_rtde(self, sock: socket.socket) -> None:
        RtdeSession(sock, self.controller, self.stop_event).serve()

    # ---- dashboard 29999 ------------------------------------------------------------------------------------
    def _serve_dashboard(self, sock: socket.socket) -> None:
        sock.sendall((dashboard.GREETING + "\n").encode())
        for line in self._lines(sock):
            if not line.strip():
                continue
            reply, close = dashboard.answer(self.controller, line)
            sock.sendall((reply + "\n").encode())
            if close:
                return

    # ---- script 30003 ---------------------------------------------------------------------------------------
    def _serve_script(self, sock: socket.socket) -> None:
        buffer = ""
        program_re = re.compile(r"^def\s+\w+\s*\(\s*\)\s*:.*?^end[ \t]*$", re.MULTILINE | re.DOTALL)
        while not self.stop_event.is_set():
            chunk = self._recv(sock, 65536)
            if not chunk:
                return
            buffer += chunk.decode("utf-8", "replace")
            self.controller.event("script_bytes", count=len(chunk), buffered=len(buffer))
            if len(buffer) > MAX_SCRIPT_BYTES:
                self.controller.event("script_rejected", reason="larger than 4 MB")
                buffer = ""
            while True:
                stripped = buffer.lstrip()
                if stripped.startswith("def ") or stripped.startswith("sec "):
                    m = program_re.search(buffer)
                    if not m:
                        break
                    text, buffer = m.group(0), buffer[m.end() :]
                    try:
                        program = parse_program(text)
                    except ScriptError as exc:
                        self.controller.event("script_rejected", reason=str(exc))
                        continue
                    self.controller.start_program(program)
                elif "\n" in buffer:
                    line, buffer = buffer.split("\n", 1)
                    if line.strip():
                        self.controller.event("script_line", line=line.strip()[:200])
                else:
                    break

    # ---- control channel (JSON lines) -------------------------------------------------------------------
    def _serve_control(self, sock: socket.socket) -> None:
        for line in self._lines(sock):
            if not line.strip():
                continue
            try:
                request = json.loads(line)
                if not isinstance(request, dict):
                    raise ValueError("request must be a JSON object")
                reply = {"ok": True, "result": self.control(request)}
            except (ValueError, TypeError, KeyError) as exc:
                reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            sock.sendall((json.dumps(reply) + "\n").encode())
            if reply.get("result") == "shutting down":
                return

    def control(self, request: dict) -> object:
        """Execute one control-channel request (see README) and return its result."""
        c = self.controller
        cmd = request.get("cmd")
        if cmd == "ping":
            return "pong"
        if cmd == "state":
            return c.state_dict()
        if cmd == "motions":
            with c.lock:
                return [{**m.to_dict(), "t0_monotonic": c.t0} for m in c.motions
                        if m.id > int(request.get("since_id", 0))]
        if cmd == "commands":
            with c.lock:
                return [e for e in c.events if e["event"] == "command"]
        if cmd == "events":
            with c.lock:
                return list(c.events)
        if cmd == "clear":
            with c.lock:
                c.motions.clear()
                c.events.clear()
            return "cleared"
        if cmd == "inject":
            fault = request.get("fault", "protective_stop")
            if fault not in FAULT_KINDS:
                raise ValueError(f"fault must be one of {', '.join(FAULT_KINDS)}, got {fault!r}")
            refuse_s = float(request.get("refuse_s", 2.0))
            if not 0.0 <= refuse_s <= 60.0:
                raise ValueError(f"refuse_s must be in [0, 60] s, got {refuse_s}")
            after_s, at_fraction = request.get("after_s"), request.get("at_fraction")
            if after_s is not None and float(after_s) < 0:
                raise ValueError(f"after_s must be >= 0, got {after_s}")
            if at_fraction is not None and not 0.0 <= float(at_fraction) <= 1.0:
                raise ValueError(f"at_fraction must be in [0, 1], got {at_fraction}")
            c.inject(fault, None if after_s is None else float(after_s),
                     None if at_fraction is None else float(at_fraction), refuse_s)
            return "armed" if after_s is not None or at_fraction is not None else "fired"
        if cmd == "clear_faults":
            c.clear_faults()
            return "cleared"
        if cmd == "unlock_protective_stop":
            return c.unlock_protective_stop()
        if cmd == "drop_connections":
            return self.drop_connections(float(request.get("refuse_s", 2.0)))
        if cmd == "set_robot_mode":
            c.set_robot_mode(str(request["mode"]))
            return c.robot_mode_name()
        if cmd == "set_remote_control":
            with c.lock:
                c.remote_control = bool(request["enabled"])
            return c.remote_control
        if cmd == "set_joints":
            q = np.asarray(request["q"], dtype=float)
            if q.shape != (6,):
                raise ValueError(f"q must have 6 joint values, got {q.size}")
            with c.lock:
                if c.motion is not None and c.motion.end_t is None:
                    raise ValueError("cannot set joints while the arm moves")
                c.q = q
                c._set_tcp(c.arm.T_flange_tcp)
            return c.state_dict()
        if cmd == "shutdown":
            threading.Timer(0.05, self.stop_event.set).start()
            return "shutting down"
        raise ValueError(f"unknown cmd {cmd!r}")


def _six_floats(text: str) -> tuple[float, ...]:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 6 numbers separated by commas, got {text!r}") from None
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 numbers, got {len(values)} in {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="loopback address to listen on (127.0.0.x)")
    p.add_argument("--model", default="ur5e", choices=("ur3e", "ur5e", "ur10e", "ur16e"))
    p.add_argument("--start-joints", type=_six_floats, default=(0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0),
                   help="joint positions at start, rad, 6 comma-separated numbers")
    p.add_argument("--tcp", type=_six_floats, default=(0.0,) * 6,
                   help="TCP offset in the flange frame at start, UR pose vector (m, rad)")
    p.add_argument("--control-port", type=int, default=CONTROL_PORT, help="JSON-lines control channel port")
    p.add_argument("--rtde-port", type=int, default=RTDE_PORT)
    p.add_argument("--dashboard-port", type=int, default=DASHBOARD_PORT)
    p.add_argument("--script-port", type=int, default=SCRIPT_PORT)
    p.add_argument("--rate-hz", type=float, default=500.0, help="controller tick and RTDE stream rate")
    p.add_argument("--local-control", action="store_true", help="start in local control (refuse scripts)")
    p.add_argument("--power-off", action="store_true", help="start with the arm powered off")
    # Deprecated alias of -v/-q, kept because EmulatorProcess and the emulator's README pass it.
    p.add_argument("--log-level", type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"),
                   help="deprecated: use -v (info), -vv (debug) or -q (errors only)")
    return add_common_options(p)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parse_args(parser, argv)
    if args.log_level:
        logging.getLogger().setLevel(args.log_level)
    if not 10.0 <= args.rate_hz <= 1000.0:
        parser.error(f"--rate-hz must be in [10, 1000], got {args.rate_hz}")

    def body() -> int:
        controller = Controller(args.model, np.asarray(args.start_joints), pose_vector_to_matrix(args.tcp),
                                rate_hz=args.rate_hz)
        controller.remote_control = not args.local_control
        if args.power_off:
            controller.set_robot_mode("power_off")
        server = EmulatorServer(controller, args.host, args.rtde_port, args.dashboard_port, args.script_port,
                                args.control_port)
        try:
            server.start()
        except OSError as exc:
            raise DeftrackError(str(exc)) from None

        def on_signal(signum: int, _frame: object) -> None:
            server.stop_event.set()

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        print(f"{PROG}: listening on {args.host} (control port {args.control_port})", flush=True)
        while not server.stop_event.wait(0.5):
            pass
        server.close()
        return EXIT_OK

    return run_cli(PROG, body)
