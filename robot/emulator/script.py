"""Reading the URScript programs the ``ur_rtde`` control interface uploads on port 30003.

The emulator does not interpret URScript; it reads the parts the client changes: the register offset
(``global reg_offset_int =`` N, with N after the ``=`` or at the start of the next line), the move
path injected after ``# inject move path`` (``signal_async_progress(i)`` and
``movel(p[...], a=, v=, r=)`` / ``movej([...], ...)`` lines), and a watchdog the program sets as it
starts: an ``rtde_set_watchdog("input_int_register_N", f, "stop")`` statement of the program's own body
(not inside a function, thread, ``if`` or loop) before its first loop. A real controller runs such a
statement when the program starts, before the loop that reads the client's commands; a call inside a
function (the control script's command 35) runs only when the client asks for it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from robot.emulator.motion import Target

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
# ur_rtde writes the offset either after the "=" or at the start of the next line (before the next
# statement), leaving the comment "# int register offset" in between.
_REG_OFFSET = re.compile(r"global\s+reg_offset_int\s*=[ \t]*(?:(\d+)|[^\n]*\n[ \t]*(\d+))")
_MOVE = re.compile(r"^\s*move([lj])\s*\(\s*(p?)\[([^\]]*)\]\s*(.*)\)\s*$")
_ARG = re.compile(r"\b([avr])\s*=\s*(" + _NUMBER + r")")
_PROGRAM_NAME = re.compile(r"^\s*def\s+(\w+)\s*\(\s*\)\s*:", re.MULTILINE)
_SET_WATCHDOG = re.compile(r'^rtde_set_watchdog\(\s*"(input_int_register_\d+)"\s*,\s*(' + _NUMBER
                           + r')\s*,\s*"(\w+)"\s*\)$')
#: URScript statements that open a block closed by ``end`` (``elif`` / ``else`` continue one).
_BLOCK_OPENERS = ("def", "thread", "if", "while", "sec")


class ScriptError(ValueError):
    """An uploaded program cannot be read."""


@dataclass
class Program:
    """What the emulator needs from an uploaded program."""

    name: str
    reg_offset_int: int = 0
    path: list[Target] = field(default_factory=list)
    size_bytes: int = 0
    #: ``(register, min_frequency_hz)`` of a watchdog the program sets as it starts, or None.
    start_watchdog: tuple[str, float] | None = None


def parse_program(text: str) -> Program:
    """Read name, register offset and injected move path of a ``def name(): ... end`` program."""
    m = _PROGRAM_NAME.search(text)
    if not m:
        raise ScriptError("program has no 'def name():' line")
    program = Program(name=m.group(1), size_bytes=len(text.encode()))
    m = _REG_OFFSET.search(text)
    if m:
        program.reg_offset_int = int(m.group(1) or m.group(2))
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == "# inject move path":
            program.path = _parse_path(lines[i + 1 :])
            break
    program.start_watchdog = _start_watchdog(lines)
    return program


def _start_watchdog(lines: list[str]) -> tuple[str, float] | None:
    """``(register, min_frequency_hz)`` of the last ``rtde_set_watchdog(..., "stop")`` statement of the
    program's own body before its first loop, or None. Block depth follows ``def``/``thread``/``if``/
    ``while``/``sec`` ... ``end``; depth 1 is the body of the program's ``def``."""
    depth, found = 0, None
    for line in lines:
        code = line.split("#", 1)[0].strip()
        if not code:
            continue
        word = re.split(r"[\s(:]", code, maxsplit=1)[0]
        if word == "end":
            depth -= 1
            continue
        if depth == 1 and word == "while":
            break   # the program's main loop: what follows it runs only after the loop ends
        if depth == 1:
            m = _SET_WATCHDOG.match(code)
            if m and m.group(3) != "stop":
                raise ScriptError(f"rtde_set_watchdog action {m.group(3)!r} is not supported (only \"stop\")")
            if m:
                found = (m.group(1), float(m.group(2)))
        if word in _BLOCK_OPENERS and code.endswith(":"):
            depth += 1
    return found


def _parse_path(lines: list[str]) -> list[Target]:
    """Targets from the lines after the injection marker, up to the first line that is not part of it."""
    targets: list[Target] = []
    for line in lines:
        stripped = line.strip()
        if not stripped or stripped.startswith("signal_async_progress") or stripped.startswith("#"):
            continue
        m = _MOVE.match(stripped)
        if not m:
            break
        kind, is_pose, values, rest = m.groups()
        numbers = [float(v) for v in re.findall(_NUMBER, values)]
        if len(numbers) != 6:
            raise ScriptError(f"move target needs 6 numbers, got {len(numbers)} in {stripped!r}")
        if kind == "l" and not is_pose:
            raise ScriptError(f"movel to joint positions is not supported: {stripped!r}")
        if kind == "j" and is_pose:
            raise ScriptError(f"movej to a pose needs inverse kinematics, not supported: {stripped!r}")
        args = {k: float(v) for k, v in _ARG.findall(rest)}
        targets.append(
            Target(
                kind=kind,
                pose=tuple(numbers),
                speed=args.get("v", 0.25 if kind == "l" else 1.05),
                accel=args.get("a", 1.2 if kind == "l" else 1.4),
                blend_m=args.get("r", 0.0),
            )
        )
    return targets
