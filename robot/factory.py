"""Pick a robot backend by name: ``sim`` (kinematic simulation) or ``ur`` (a real controller over RTDE)."""

from __future__ import annotations

import dataclasses

import numpy as np

from deftrack.transforms import pose_vector_to_matrix
from robot.base import Robot
from robot.config import RobotConfig

BACKENDS = ("sim", "ur")


def tcp_transform(cfg: RobotConfig) -> np.ndarray:
    """(4, 4) ``T_flange_tcp`` from ``cfg.tcp_offset`` (UR pose vector, m / rad)."""
    if len(cfg.tcp_offset) != 6:
        raise ValueError(f"robot.tcp_offset must be 6 numbers [x, y, z, rx, ry, rz], got {list(cfg.tcp_offset)}")
    return pose_vector_to_matrix(np.asarray(cfg.tcp_offset, dtype=float))


def make_robot(cfg: RobotConfig, backend: str | None = None, host: str | None = None) -> Robot:
    """A :class:`~robot.base.Robot` for ``backend`` (default ``cfg.backend``); ``host`` overrides ``cfg.host``.

    The ``ur`` backend and its RTDE client are imported only here, when asked for.
    """
    backend = cfg.backend if backend is None else backend
    if host is not None:
        cfg = dataclasses.replace(cfg, host=host)
    if backend == "sim":
        from robot.sim import SimRobot

        return SimRobot(cfg)
    if backend == "ur":
        from robot.ur_backend import URRobot

        return URRobot(cfg)
    raise ValueError(f"robot.backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
