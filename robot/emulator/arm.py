"""Kinematics of the emulated arm: ``robot.kinematics.URKinematics`` when present, else a small
Denavit-Hartenberg model of the UR e-series with a numeric IK.

Frames: the controller's ``base`` frame, the ``flange`` (tool0) and the ``tcp`` at ``T_flange_tcp``.
Joints are (6,) radians, transforms (4, 4) in metres.
"""

from __future__ import annotations

import logging

import numpy as np

from deftrack.transforms import invert, matrix_to_rotvec

log = logging.getLogger(__name__)

#: UR e-series DH parameters (d1, a2, a3, d4, d5, d6), metres, from Universal Robots' published table.
UR_DH = {
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}
_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


class DHArm:
    """Standard-DH forward kinematics and damped least-squares IK of one UR e-series model."""

    def __init__(self, model: str) -> None:
        if model not in UR_DH:
            raise ValueError(f"model must be one of {sorted(UR_DH)}, got {model!r}")
        d1, a2, a3, d4, d5, d6 = UR_DH[model]
        self._d = (d1, 0.0, 0.0, d4, d5, d6)
        self._a = (0.0, a2, a3, 0.0, 0.0, 0.0)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(6,) joints (rad) -> (4, 4) ``T_base_flange``."""
        T = np.eye(4)
        for theta, d, a, alpha in zip(q, self._d, self._a, _ALPHA, strict=True):
            ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
            T = T @ np.array([
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ])
        return T

    def ik(self, T_base_flange: np.ndarray, q_seed: np.ndarray, iterations: int = 20) -> np.ndarray | None:
        """Joints near ``q_seed`` reaching ``T_base_flange`` (within 1e-6 m / rad), or None."""
        q = np.asarray(q_seed, dtype=float).copy()
        for _ in range(iterations):
            err = _pose_error(T_base_flange, self.fk(q))
            if np.abs(err).max() < 1e-6:
                return q
            J = np.empty((6, 6))
            h = 1e-6
            for i in range(6):
                dq = q.copy()
                dq[i] += h
                J[:, i] = -_pose_error(self.fk(dq), self.fk(q)) / h
            lam = 1e-4
            q = q - J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), err)
        return q if np.abs(_pose_error(T_base_flange, self.fk(q))).max() < 1e-5 else None


def _pose_error(T_target: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(6,) [dp, rotvec] from ``T_target`` to ``T`` in the base frame."""
    dp = T[:3, 3] - T_target[:3, 3]
    dr = matrix_to_rotvec(T[:3, :3] @ T_target[:3, :3].T)
    return np.concatenate([dp, dr])


class ArmModel:
    """Forward and inverse kinematics of the emulated arm at the current TCP."""

    def __init__(self, model: str, T_flange_tcp: np.ndarray | None = None) -> None:
        self.model = model
        self._dh = DHArm(model)
        self._kin = None
        self.source = "dh"
        self.set_tcp(np.eye(4) if T_flange_tcp is None else T_flange_tcp)

    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        self.T_tcp_flange = invert(self.T_flange_tcp)
        try:
            from robot.kinematics import URKinematics  # noqa: PLC0415  (written alongside; optional)

            self._kin = URKinematics(self.model, self.T_flange_tcp)
            self.source = "robot.kinematics"
        except ImportError:
            self._kin = None
        except Exception as exc:  # a broken kinematics module must not take the controller down
            log.warning("robot.kinematics unusable (%s); using the DH model", exc)
            self._kin = None

    def fk_flange(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_flange`` at joints ``q`` (6,) rad."""
        if self._kin is not None:
            return np.asarray(self._kin.fk(np.asarray(q, dtype=float)))
        return self._dh.fk(q)

    def fk_tcp(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_tcp`` at joints ``q`` (6,) rad."""
        return self.fk_flange(q) @ self.T_flange_tcp

    def ik_tcp(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """(6,) joints near ``q_seed`` placing the TCP at ``T_base_tcp``, or None when unreachable."""
        if self._kin is not None:
            q = self._kin.ik(np.asarray(T_base_tcp, dtype=float), np.asarray(q_seed, dtype=float))
            return None if q is None else np.asarray(q, dtype=float)
        return self._dh.ik(T_base_tcp @ self.T_tcp_flange, q_seed)
