"""Dashboard server (port 29999): one text line in, one text line out, answers worded as PolyScope 5.11
words them (what ``ur_rtde``'s ``DashboardClient`` and control interface parse)."""

from __future__ import annotations

from robot.emulator.controller import (
    RUNTIME_PLAYING,
    SAFETY_MODES,
    Controller,
)

GREETING = "Connected: Universal Robots Dashboard Server"
POLYSCOPE_VERSION = "URSoftware 5.11.1.108318 (Mar 22 2021)"
SERIAL_NUMBER = "20185500000"


def answer(controller: Controller, line: str) -> tuple[str, bool]:
    """The reply to one dashboard command and whether the server closes the connection after it."""
    command = line.strip()
    lower = command.lower()
    c = controller
    c.event("dashboard", command=command)
    if lower == "polyscopeversion":
        return POLYSCOPE_VERSION, False
    if lower == "get serial number":
        return SERIAL_NUMBER, False
    if lower == "get robot model":
        return c.arm.model[:-1].upper() if c.arm.model.endswith("e") else c.arm.model.upper(), False
    if lower == "is in remote control":
        return ("true" if c.remote_control else "false"), False
    if lower == "stop":
        if not c.remote_control:
            return "Failed to execute: stop", False
        c.stop_program("dashboard stop")
        return "Stopped", False
    if lower == "pause":
        return "Pausing program", False
    if lower == "play":
        return "Failed to execute: play", False
    if lower == "unlock protective stop":
        if c.unlock_protective_stop():
            return "Protective stop releasing", False
        return "Cannot unlock protective stop: the robot is not in a protective stop", False
    if lower in ("close safety popup", "close popup"):
        return ("closing safety popup" if "safety" in lower else "closing popup"), False
    if lower == "power on":
        with c.lock:
            if c.safety_mode == SAFETY_MODES["normal"] and c.robot_mode_name() == "power_off":
                c.robot_mode = 5  # IDLE: powered, brakes engaged
        return "Powering on", False
    if lower == "power off":
        c.set_robot_mode("power_off")
        return "Powering off", False
    if lower == "brake release":
        with c.lock:
            if c.robot_mode_name() in ("idle", "power_on"):
                c.robot_mode = 7
        return "Brake releasing", False
    if lower == "robotmode":
        return f"Robotmode: {c.robot_mode_name().upper()}", False
    if lower == "safetystatus":
        return f"Safetystatus: {c.safety_mode_name().upper()}", False
    if lower == "safetymode":
        return f"Safetymode: {c.safety_mode_name().upper()}", False
    if lower == "programstate":
        with c.lock:
            playing = c.runtime_state == RUNTIME_PLAYING
            name = c.program_name or "<unnamed>"
        return f"{'PLAYING' if playing else 'STOPPED'} {name}", False
    if lower == "running":
        with c.lock:
            return f"Program running: {'true' if c.runtime_state == RUNTIME_PLAYING else 'false'}", False
    if lower == "get loaded program":
        return (f"Loaded program: {c.program_name}" if c.program_name else "No program loaded"), False
    if lower == "isprogramsaved":
        return f"true {c.program_name or '<unnamed>'}", False
    if lower == "restart safety":
        c.clear_faults()
        return "Restarting safety", False
    if lower == "get operational mode":
        return "NONE", False
    if lower.startswith("popup "):
        return "showing popup", False
    if lower.startswith("log "):
        return "Added log message", False
    if lower == "quit":
        return "Disconnected", True
    if lower == "shutdown":
        return "Shutting down", True
    return f"could not understand: '{command}'", False
