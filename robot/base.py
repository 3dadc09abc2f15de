"""The one interface every robot backend implements (``sim``, ``ur``).

Poses are (4, 4) transforms ``T_base_tcp`` in the controller's ``base`` frame (metres); joints are
(6,) radians. UR pose vectors appear only inside the ``ur`` backend.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from deftrack.core.errors import DeftrackError


class RobotError(DeftrackError):
    """The robot could not be reached, refused a command, or is in the wrong mode."""


class ProtectiveStop(RobotError):
    """The controller entered a protective (or emergency) stop during a motion."""


class ConnectionLost(RobotError):
    """The connection to the controller dropped."""


@dataclass
class RobotState:
    connected: bool
    robot_mode: str = "unknown"        # e.g. "running", "idle", "power_off"
    safety_mode: str = "normal"        # "normal", "protective_stop", "emergency_stop", ...
    program_running: bool = False
    moving: bool = False


@dataclass
class MoveResult:
    """How a linear path move ended.

    ok        : the whole path was executed and the final pose checked.
    stopped   : the motion was stopped before the end (fault, Ctrl-C, stop()).
    reason    : why it stopped ("protective stop at t=1.20 s", "connection lost", ...), "" when ok.
    final_T_base_tcp : (4, 4) the TCP pose read back after the move.
    waypoints_done   : index of the last waypoint reached.
    """

    ok: bool
    stopped: bool = False
    reason: str = ""
    final_T_base_tcp: np.ndarray | None = None
    waypoints_done: int = 0
    duration_s: float = 0.0
    extra: dict = field(default_factory=dict)


@dataclass
class PathSegment:
    """A linear move through ``T_base_tcp`` waypoints at one speed (m/s) and acceleration (m/s^2);
    consecutive waypoints are blended with ``blend_m`` (0 at the last one)."""

    waypoints: list[np.ndarray]
    speed_mps: float
    accel_mps2: float
    blend_m: float = 0.0
    name: str = ""


class Robot(abc.ABC):
    """A UR arm or its simulation. Use as a context manager: a crash still disconnects."""

    #: Whether :meth:`connect` takes hold of an arm (a controller link, the arm's lock): a caller connects
    #: only once it is about to use the arm. False (the simulator): connecting touches nothing outside the
    #: process and may be done ahead of time.
    connect_holds_arm: bool = True

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        """Make the controller report and move the TCP at ``T_flange_tcp`` (4, 4) from the flange."""

    @abc.abstractmethod
    def get_tcp_pose(self) -> np.ndarray:
        """(4, 4) ``T_base_tcp`` now."""

    @abc.abstractmethod
    def get_joints(self) -> np.ndarray:
        """(6,) joint positions now, radians."""

    @abc.abstractmethod
    def move_path(self, segments: list[PathSegment]) -> MoveResult:
        """Execute the segments in order; blocks until done or stopped. Never raises for a fault during
        the motion: it stops the arm and reports it in the result."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate and stop any motion now (stopL)."""

    @abc.abstractmethod
    def state(self) -> RobotState: ...

    @abc.abstractmethod
    def info(self) -> dict:
        """What drives the arm, for the run record: ``backend``, ``model``, ``host`` and what the
        controller reports of itself (``version``, ``serial``) when it has one."""

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self.is_connected:
                self.stop()
        finally:
            self.disconnect()
