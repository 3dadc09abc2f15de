"""Kinematics of the emulated arm (``robot.kinematics.URKinematics``) at the TCP the client set.

Frames: the controller's ``base`` frame, the ``flange`` (tool0) and the ``tcp`` at ``T_flange_tcp``.
Joints are (6,) radians, transforms (4, 4) in metres.
"""

from __future__ import annotations

import numpy as np

from deftrack.core.transforms import invert, matrix_to_pose_vector
from robot.kinematics import URKinematics


class ArmModel:
    """Forward and inverse kinematics of the emulated arm at the current TCP."""

    def __init__(self, model: str, T_flange_tcp: np.ndarray | None = None) -> None:
        self.model = model
        self.source = "robot.kinematics"
        self._kin = URKinematics(model, np.eye(4))
        self.set_tcp(np.eye(4) if T_flange_tcp is None else T_flange_tcp)

    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        self.T_tcp_flange = invert(self.T_flange_tcp)
        #: The same TCP offset as a UR pose vector (m, rad), as the RTDE ``tcp_offset`` field reports it.
        self.tcp_offset: list[float] = matrix_to_pose_vector(self.T_flange_tcp).tolist()
        self._kin.set_tcp(self.T_flange_tcp)

    def fk_tcp(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_tcp`` at joints ``q`` (6,) rad."""
        return self._kin.fk_tcp(np.asarray(q, dtype=float))

    def ik_tcp(self, T_base_tcp: np.ndarray, q_seed: np.ndarray,
               q_guess: np.ndarray | None = None) -> np.ndarray | None:
        """(6,) joints near ``q_seed`` placing the TCP at ``T_base_tcp``, or None when unreachable.

        Controller ticks are small steps, so a local solve from ``q_guess`` (the seed by default; the
        joints extrapolated at their speed converge in fewer iterations) almost always succeeds; the
        closed-form branch search nearest the seed is the fallback."""
        q = self._kin.ik_near(T_base_tcp, q_seed if q_guess is None else q_guess)
        if q is not None and q_guess is not None and float(np.max(np.abs(q - q_seed))) > 0.5:
            q = None   # the same step limit as from the seed itself
        if q is None:
            q = self._kin.ik(T_base_tcp, q_seed)
        return None if q is None else np.asarray(q, dtype=float)
