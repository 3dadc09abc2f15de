"""One client's RTDE connection (port 30004): the protocol handshake, output and input recipes, the
output stream and the input data packages, one handler per message type.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from robot.emulator import rtde_protocol as rp
from robot.emulator.controller import CONTROLLER_VERSION, Controller
from robot.ur_protocol import RTDE_PROTOCOL_VERSION, RtdeMessage, pack_message, read_message

#: The stream never runs slower or faster than this, whatever frequency the client asks for (Hz).
MIN_STREAM_HZ, MAX_STREAM_HZ = 1.0, 500.0
#: Linux's SO_TIMESTAMPNS (asm-generic value, x86-64 and arm64; the socket module does not name it) and
#: the ``struct timespec`` it delivers.
SO_TIMESTAMPNS = 35
TIMESPEC = struct.Struct("@ll")


class StampedReader:
    """``recv`` on a client's socket that also keeps the kernel's arrival time of the bytes it returned
    (SO_TIMESTAMPNS, CLOCK_REALTIME), so an input is dated when it reached this machine, not when this
    emulator's session thread, late on a busy machine, got round to reading it. Where the option is
    missing the time stays None and the input is dated when read."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.arrival_real_s: float | None = None
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._stamped = True
        except OSError:
            self._stamped = False

    def recv(self, n: int) -> bytes:
        if not self._stamped:
            return self.sock.recv(n)
        data, ancdata, _, _ = self.sock.recvmsg(n, socket.CMSG_SPACE(TIMESPEC.size))
        for level, kind, payload in ancdata:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= TIMESPEC.size:
                sec, nsec = TIMESPEC.unpack_from(payload)
                self.arrival_real_s = sec + nsec * 1e-9
        return data

    def arrival_t(self, controller: Controller) -> float | None:
        """Controller time (s) at which the last bytes read arrived, or None where not known."""
        if self.arrival_real_s is None:
            return None
        return controller.now() - (time.time() - self.arrival_real_s)


@dataclass(frozen=True)
class Recipe:
    """Fields of an output or input recipe, their RTDE types and the data package's struct."""

    recipe_id: int
    names: list[str]
    types: list[str]
    fmt: struct.Struct


def _field_list(payload: bytes) -> list[str]:
    return payload.decode().strip("\x00").rstrip(",").split(",")


class RtdeSession:
    """Serves one RTDE client on ``sock`` until it closes or ``stop_event`` is set."""

    def __init__(self, sock: socket.socket, controller: Controller, stop_event: threading.Event) -> None:
        self.sock = sock
        self.reader = StampedReader(sock)
        self.controller = controller
        self.stop_event = stop_event
        self._send_lock = threading.Lock()
        self._outputs: list[tuple[Recipe, float]] = []   # (recipe, frequency in Hz)
        self._inputs: dict[int, Recipe] = {}
        self._streaming = threading.Event()
        self._closed = threading.Event()
        self._handlers: dict[int, Callable[[bytes], None]] = {
            RtdeMessage.REQUEST_PROTOCOL_VERSION: self._protocol_version,
            RtdeMessage.GET_URCONTROL_VERSION: self._controller_version,
            RtdeMessage.CONTROL_PACKAGE_SETUP_OUTPUTS: self._setup_outputs,
            RtdeMessage.CONTROL_PACKAGE_SETUP_INPUTS: self._setup_inputs,
            RtdeMessage.CONTROL_PACKAGE_START: self._start,
            RtdeMessage.CONTROL_PACKAGE_PAUSE: self._pause,
            RtdeMessage.DATA_PACKAGE: self._data_package,
        }

    def serve(self) -> None:
        try:
            while True:
                message = read_message(self.reader, keep_waiting=lambda: not self.stop_event.is_set())  # type: ignore[arg-type]
                if message is None:
                    return
                msg_type, payload = message
                handler = self._handlers.get(msg_type)
                if handler is None:
                    self.controller.event("rtde_unknown_message", type=msg_type)
                    self._send(RtdeMessage.TEXT_MESSAGE, b"\x00unknown message type")
                else:
                    handler(payload)
        finally:
            self.controller.input_sockets.discard(self.sock)
            self._closed.set()
            self._streaming.clear()

    def _send(self, msg_type: int, payload: bytes) -> None:
        with self._send_lock:
            self.sock.sendall(pack_message(msg_type, payload))

    # ---- handshake -----------------------------------------------------------------------------------------
    def _protocol_version(self, payload: bytes) -> None:
        version = struct.unpack(">H", payload[:2])[0] if len(payload) >= 2 else 0
        accepted = 1 <= version <= RTDE_PROTOCOL_VERSION
        self._send(RtdeMessage.REQUEST_PROTOCOL_VERSION, struct.pack(">B", 1 if accepted else 0))

    def _controller_version(self, _payload: bytes) -> None:
        self._send(RtdeMessage.GET_URCONTROL_VERSION, struct.pack(">4I", *CONTROLLER_VERSION))

    def _recipe(self, msg_type: int, names: list[str], recipe_id: int, refused_event: str) -> Recipe | None:
        """The recipe for ``names``, answered to the client; None (and a refusal) when a field is unknown."""
        types = [rp.field_type(n) or "NOT_FOUND" for n in names]
        if "NOT_FOUND" in types:
            missing = [n for n, t in zip(names, types, strict=True) if t == "NOT_FOUND"]
            self.controller.event(refused_event, fields=missing)
            self._send(msg_type, struct.pack(">B", 0) + ",".join(types).encode())
            return None
        self._send(msg_type, struct.pack(">B", recipe_id) + ",".join(types).encode())
        return Recipe(recipe_id, names, types, rp.recipe_format(types))

    def _setup_outputs(self, payload: bytes) -> None:
        hz = struct.unpack(">d", payload[:8])[0]
        names = _field_list(payload[8:])
        recipe = self._recipe(RtdeMessage.CONTROL_PACKAGE_SETUP_OUTPUTS, names, len(self._outputs) + 1,
                              "rtde_output_not_found")
        if recipe is not None:
            self._outputs.append((recipe, hz))
            self.controller.event("rtde_outputs", recipe=recipe.recipe_id, hz=hz, fields=names)

    def _setup_inputs(self, payload: bytes) -> None:
        recipe = self._recipe(RtdeMessage.CONTROL_PACKAGE_SETUP_INPUTS, _field_list(payload),
                              len(self._inputs) + 1, "rtde_input_not_found")
        if recipe is not None:
            self._inputs[recipe.recipe_id] = recipe
            self.controller.input_sockets.add(self.sock)

    def _start(self, _payload: bytes) -> None:
        self._send(RtdeMessage.CONTROL_PACKAGE_START, struct.pack(">B", 1 if self._outputs else 0))
        if self._outputs and not self._streaming.is_set():
            self._streaming.set()
            threading.Thread(target=self._stream, args=self._outputs[-1], daemon=True).start()

    def _pause(self, _payload: bytes) -> None:
        self._streaming.clear()
        self._send(RtdeMessage.CONTROL_PACKAGE_PAUSE, struct.pack(">B", 1))

    # ---- data --------------------------------------------------------------------------------------------------
    def _data_package(self, payload: bytes) -> None:
        recipe = self._inputs.get(payload[0])
        if recipe is not None:
            flat = recipe.fmt.unpack(payload[: recipe.fmt.size])[1:]
            self.controller.set_inputs(dict(zip(recipe.names, rp.unflatten(flat, recipe.types), strict=True)),
                                       self.reader.arrival_t(self.controller))

    def _stream(self, recipe: Recipe, hz: float) -> None:
        """Send the output recipe's values at ``hz`` until paused, closed or stopped."""
        period = 1.0 / min(max(hz, MIN_STREAM_HZ), MAX_STREAM_HZ)
        defaults = {n: ([0.0] * rp.TYPE_LENGTHS[t] if t in rp.TYPE_LENGTHS else 0)
                    for n, t in zip(recipe.names, recipe.types, strict=True)}
        next_t = time.monotonic()
        while self._streaming.is_set() and not self._closed.is_set() and not self.stop_event.is_set():
            out = self.controller.outputs
            values = [out.get(n, defaults[n]) for n in recipe.names]
            try:
                self._send(RtdeMessage.DATA_PACKAGE, recipe.fmt.pack(recipe.recipe_id,
                                                                     *rp.flatten(values, recipe.types)))
            except OSError:
                return
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()
