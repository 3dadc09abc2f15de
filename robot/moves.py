"""The joint paths of moves, for the checks: a linear move as IK along its line, a joint move as the
straight line in joint space. Poses are (4, 4) ``T_base_tcp`` in the base frame; joints (6,) rad.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from robot.kinematics import URKinematics
from robot.motion import sample_line


def linear_move_knots(kin: URKinematics, q_start: np.ndarray, T_target: np.ndarray, step_m: float
                      ) -> tuple[np.ndarray, np.ndarray] | None:
    """(knots (N, 6) rad, fractions (N,)) of the linear move from the TCP at ``q_start`` to ``T_target``,
    sampled every ``step_m`` along the line and each sample solved by IK nearest the previous one; None
    when a sample has no solution."""
    q_prev = np.asarray(q_start, dtype=float).reshape(6)
    T0 = kin.fk_tcp(q_prev)
    seg = sample_line(T0, T_target, step_m)
    total = seg[-1][0]
    knots, fracs = [q_prev], [0.0]
    for k, (d_m, T_s) in enumerate(seg):
        q = kin.ik(T_s, q_prev)
        if q is None:
            return None
        knots.append(q)
        fracs.append(d_m / total if total > 0 else (k + 1) / len(seg))
        q_prev = q
    return np.array(knots), np.array(fracs)


def joint_move_knots(q_start: np.ndarray, q_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(knots (2, 6) rad, fractions (2,)) of a joint move: the controller's moveJ interpolates every joint
    linearly in time between the two, so its path is the straight line in joint space."""
    return (np.array([np.asarray(q_start, dtype=float).reshape(6), np.asarray(q_target, dtype=float).reshape(6)]),
            np.array([0.0, 1.0]))


@dataclass
class JointMove:
    """A joint move (moveJ) through joint targets: every joint linear in time between targets, the leading
    joint at ``speed_radps`` / ``accel_radps2``; executed by every backend next to linear
    :class:`~robot.base.PathSegment` s."""

    joints_rad: list[np.ndarray]
    speed_radps: float
    accel_radps2: float
    name: str = ""


@functools.lru_cache(maxsize=4)
def _unit_steps(n_samples: int) -> np.ndarray:
    """(n + 1,) 0, 1/n, ..., 1 (read only; made once per n)."""
    u = np.linspace(0.0, 1.0, n_samples + 1)
    u.flags.writeable = False
    return u


def joint_move_speed(kin: URKinematics, q0: np.ndarray, q1: np.ndarray, joint_speed_radps: float,
                     tcp_speed_max_mps: float, n_samples: int = 64) -> float:
    """The leading joint's speed (rad/s) for the joint move q0 -> q1 (6,) rad: ``joint_speed_radps``,
    lowered so the TCP, sampled along the joint path, moves no faster than ``tcp_speed_max_mps``."""
    dq = np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
    lead = float(np.abs(dq).max())
    if lead <= 0:
        return joint_speed_radps
    # TCP metres per radian of the leading joint, worst sample interval.
    rate = kin.joint_line_tcp_step(q0, dq, _unit_steps(n_samples)) / (lead / n_samples)
    return joint_speed_radps if rate <= 0 else min(joint_speed_radps, tcp_speed_max_mps / rate)


def joint_move_target(kin: URKinematics, T_target: np.ndarray, q_now: np.ndarray) -> np.ndarray | None:
    """(6,) rad the joints a joint move to ``T_target`` (4, 4) goes to from ``q_now`` (6,): the IK solution
    nearest ``q_now`` (largest joint difference, each joint on its nearest turn inside the limits) among
    those with the shoulder and elbow of ``q_now`` when there is one (a joint move that swings the elbow
    over is never the nearest a person means), otherwise among all; None when there is none."""
    q_now = np.asarray(q_now, dtype=float).reshape(6)
    sols = kin.ik_all(T_target, q6_default=q_now[5])
    if not sols:
        return None
    turned, ok = kin.nearest_turns(np.array(sols), q_now)
    turned = turned[ok]
    if not len(turned):
        return None
    codes = kin.signature_codes(np.vstack([q_now[None, :], turned]))
    cost = np.abs(turned - q_now).max(axis=1).tolist()
    same = np.flatnonzero((codes[1:, :2] == codes[0, :2]).all(axis=1)).tolist()
    # The first of the nearest, as a scan over the solutions in order finds it.
    pick = min(same or range(len(turned)), key=cost.__getitem__)
    return turned[pick]
