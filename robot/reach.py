"""Walking the joints along a linear move: the one piece of code that follows IK from sample to sample,
for the safety checks before a cut (:mod:`robot.safety`) and the view checks of calibration capture.

Poses are (4, 4) ``T_base_tcp`` (metres, base frame), joints (6,) radians.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from robot import ik_kernels
from robot.kinematics import URKinematics
from robot.motion import sample_lines


@dataclass
class ReachSample:
    """One sample of a linear move.

    d_m        : distance from the move's start (m).
    T_base_tcp : (4, 4) the pose there.
    q          : (6,) IK solution nearest the joints of the previous solved sample (the move's start joints
                 for the first), inside the joint limits; None when there is none.
    step_rad   : largest joint change from those previous joints (0 when ``q`` is None).
    step_joint : index (0-5) of the joint that changes most.
    """

    d_m: float
    T_base_tcp: np.ndarray
    q: np.ndarray | None
    step_rad: float = 0.0
    step_joint: int = 0


@dataclass
class WalkedPath:
    """The samples of linear moves as arrays (S samples in all).

    counts     : samples per move.          d_m  : (S,) distance of each from its move's start (m).
    poses      : (S, 4, 4) the TCP poses.   Q    : (S, 6) rad the joints (NaN where ``solved`` is False).
    solved     : (S,) whether the sample has an IK solution inside the limits.
    step_rad   : (S,) largest joint change from the joints of the last solved sample before it (the start
                 joints for the first; 0 where not solved).   step_joint : (S,) the joint (0-5) that changes most.
    """

    counts: list[int]
    d_m: np.ndarray
    poses: np.ndarray
    Q: np.ndarray
    solved: np.ndarray
    step_rad: np.ndarray
    step_joint: np.ndarray


def walk_path_arrays(kin: URKinematics, q_from: np.ndarray, T_from: np.ndarray, targets: list[np.ndarray] | np.ndarray,
                     step_m: float, step_rad: float = 0.05) -> WalkedPath:
    """The samples of the linear moves ``T_from -> targets[0] -> targets[1] -> ...`` (see :func:`walk_line`)
    as arrays, the IK of all of them solved at once (:meth:`URKinematics.ik_path_arrays`, the same joints as
    sample by sample) from ``q_from`` (6,) rad."""
    counts, dists, poses = sample_lines(T_from, targets, step_m, step_rad)
    q_from = np.asarray(q_from, dtype=float).reshape(6)
    Q, solved = kin.ik_path_arrays(poses, q_from)
    # Each step from the joints of the last solved sample before it, else the move's start (compiled).
    step_rad, step_joint = np.empty(len(Q)), np.empty(len(Q), dtype=np.int64)
    ik_kernels.walk_steps(Q, solved, q_from, step_rad, step_joint)
    return WalkedPath(counts, dists, poses, Q, solved, step_rad, step_joint)


def walk_path(kin: URKinematics, q_from: np.ndarray, T_from: np.ndarray, targets: list[np.ndarray], step_m: float,
              step_rad: float = 0.05) -> list[list[ReachSample]]:
    """The samples of the linear moves ``T_from -> targets[0] -> targets[1] -> ...``, one list per target
    (see :func:`walk_line`; :func:`walk_path_arrays` as :class:`ReachSample` s)."""
    if not len(targets):
        return []
    w = walk_path_arrays(kin, q_from, T_from, targets, step_m, step_rad)
    steps, joints, d_m = w.step_rad.tolist(), w.step_joint.tolist(), w.d_m.tolist()
    out: list[list[ReachSample]] = []
    at = 0
    for count in w.counts:
        out.append([ReachSample(d_m[k], w.poses[k], w.Q[k], steps[k], joints[k]) if w.solved[k]
                    else ReachSample(d_m[k], w.poses[k], None) for k in range(at, at + count)])
        at += count
    return out


def walk_line(kin: URKinematics, q_from: np.ndarray, T_from: np.ndarray, T_to: np.ndarray, step_m: float,
              step_rad: float = 0.05) -> Iterator[ReachSample]:
    """The samples of the linear move ``T_from -> T_to`` (at most ``step_m`` / ``step_rad`` apart, see
    :func:`robot.motion.sample_line`; ``T_from`` excluded, ``T_to`` included), each with the joints
    reached continuously from ``q_from`` (6,) rad. A sample without a solution does not move the seed."""
    yield from walk_path(kin, q_from, T_from, [T_to], step_m, step_rad)[0]
