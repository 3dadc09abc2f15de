"""Motion maths shared by the trajectory, its safety checks, the simulated arm, calibration capture and the
UR emulator: pose interpolation along a linear move, the length of a move, polylines of poses and the
trapezoidal speed profile.

Poses are (4, 4) transforms ``T_base_tcp`` (metres); a linear move runs the position on a straight line
and turns the orientation about one constant axis (slerp), as the controller's ``movel`` does.

**How long a move is.** A linear move has a translation ``d`` (m) and a rotation ``angle`` (rad); its
length for timing is ``max(d, angle * ROT_EQUIV_M)``. The speed profile runs over that length, so the
move takes as long as the slower of its translation at the commanded speed and its rotation at
``speed / ROT_EQUIV_M`` rad/s (the same for acceleration). One rule for every move, chosen so that a pure
re-orientation takes time, a move that mostly turns is timed by its turn however small its translation,
and the length never jumps as the translation shrinks towards zero.
"""

from __future__ import annotations

import math

import numpy as np

from deftrack.core.transforms import (
    axis_angle_to_matrices,
    make_transform,
    matrices_to_rotvecs,
    matrix_to_rotvec,
    rotvec_to_matrix,
    rotvecs_to_matrices,
)

#: A rotation of 1 rad counts like this many metres of travel when timing a move (see the module doc).
ROT_EQUIV_M = 0.1


def relative_rotvec(T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (rad) that turns ``T0``'s orientation into ``T1``'s, in ``T0``'s axes."""
    return matrix_to_rotvec(T0[:3, :3].T @ T1[:3, :3])


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, u: float, rotvec_01: np.ndarray | None = None) -> np.ndarray:
    """Pose a fraction ``u`` in [0, 1] of the way from ``T0`` to ``T1`` (4, 4): straight line for the
    position, constant-axis rotation (slerp) for the orientation, as a linear move does.
    ``rotvec_01`` is :func:`relative_rotvec` of the pair when the caller has it already."""
    w = relative_rotvec(T0, T1) if rotvec_01 is None else rotvec_01
    return make_transform(T0[:3, :3] @ rotvec_to_matrix(u * w), (1.0 - u) * T0[:3, 3] + u * T1[:3, 3])


def move_length_m(T0: np.ndarray, T1: np.ndarray, rotvec_01: np.ndarray | None = None) -> float:
    """Length of the linear move ``T0 -> T1`` for timing: ``max(distance, angle * ROT_EQUIV_M)``, m."""
    w = relative_rotvec(T0, T1) if rotvec_01 is None else rotvec_01
    return max(float(np.linalg.norm(T1[:3, 3] - T0[:3, 3])), float(np.linalg.norm(w)) * ROT_EQUIV_M)


def sample_line(T0: np.ndarray, T1: np.ndarray, step_m: float,
                step_rad: float = 0.05) -> list[tuple[float, np.ndarray]]:
    """Poses along the linear move T0 -> T1, at most ``step_m`` apart (and ``step_rad`` in rotation), as
    (distance from T0 in m, (4, 4)) pairs, excluding T0 and including T1."""
    w = relative_rotvec(T0, T1)
    dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    angle = float(np.linalg.norm(w))
    n = max(1, math.ceil(dist / step_m - 1e-9), math.ceil(angle / step_rad - 1e-9))
    return [(dist * k / n, interpolate_pose(T0, T1, k / n, w)) for k in range(1, n + 1)]


def _rotvecs_between(R0: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """(M, 3) :func:`relative_rotvec` of M pairs of rotations (M, 3, 3), as that gives them."""
    return matrices_to_rotvecs(np.einsum("mji,mjk->mik", R0, R1))


def sample_lines(T_from: np.ndarray, targets: list[np.ndarray], step_m: float, step_rad: float = 0.05
                 ) -> tuple[list[int], np.ndarray, np.ndarray]:
    """:func:`sample_line` of every move ``T_from -> targets[0] -> targets[1] -> ...`` at once (the same
    poses): (samples per move, (S,) distance of each sample from its move's start in m, (S, 4, 4) poses)."""
    Bm = np.asarray(targets, dtype=float).reshape(-1, 4, 4)
    A = np.concatenate([np.asarray(T_from, dtype=float).reshape(1, 4, 4), Bm[:-1]])
    W = _rotvecs_between(A[:, :3, :3], Bm[:, :3, :3])
    dist = np.linalg.norm(Bm[:, :3, 3] - A[:, :3, 3], axis=1)
    angle = np.linalg.norm(W, axis=1)
    n = np.maximum(1, np.maximum(np.ceil(dist / step_m - 1e-9), np.ceil(angle / step_rad - 1e-9))).astype(int)
    seg = np.repeat(np.arange(len(n)), n)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n) + 1
    u = k / n[seg]
    # The rotation by u * w per sample, about the move's own axis (its angle scaled, the axis not renormalised).
    angle_s, A_s = angle[seg], A[seg]
    Rs = axis_angle_to_matrices(W[seg] / np.where(angle_s > 0, angle_s, 1.0)[:, None], u * angle_s)
    T = np.zeros((len(seg), 4, 4))
    T[:, :3, :3] = A_s[:, :3, :3] @ Rs
    T[:, :3, 3] = (1.0 - u)[:, None] * A_s[:, :3, 3] + u[:, None] * Bm[seg, :3, 3]
    T[:, 3, 3] = 1.0
    return n.tolist(), dist[seg] * u, T


def locate(s_nodes: np.ndarray, s: float) -> tuple[int, float]:
    """On a polyline with lengths ``s_nodes`` (n + 1,) at its nodes: (index j of the piece that holds
    length ``s``, fraction u in [0, 1] along it), clamped at the ends. Needs n >= 1."""
    j = int(np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(s_nodes) - 2))
    span = s_nodes[j + 1] - s_nodes[j]
    u = 1.0 if span <= 0 else float(np.clip((s - s_nodes[j]) / span, 0.0, 1.0))
    return j, u


class PosePolyline:
    """Poses ``nodes[0..n]`` (4, 4) joined by linear moves, parameterised by the length ``s`` of
    :func:`move_length_m` (m) from ``nodes[0]``."""

    def __init__(self, nodes: list[np.ndarray]) -> None:
        self.nodes = [np.asarray(T, dtype=float) for T in nodes]
        self.rotvecs = [relative_rotvec(a, b) for a, b in zip(self.nodes[:-1], self.nodes[1:], strict=True)]
        lengths = [move_length_m(a, b, w) for a, b, w in zip(self.nodes[:-1], self.nodes[1:], self.rotvecs,
                                                              strict=True)]
        #: (n + 1,) length at each node, m.
        self.s_nodes = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length = float(self.s_nodes[-1])

    def pose(self, s: float) -> np.ndarray:
        """(4, 4) pose at length ``s`` (m), clamped to the polyline."""
        if len(self.nodes) < 2:
            return self.nodes[0].copy()
        j, u = locate(self.s_nodes, s)
        return interpolate_pose(self.nodes[j], self.nodes[j + 1], u, self.rotvecs[j])

    def poses(self, s: np.ndarray) -> np.ndarray:
        """(K, 4, 4) :meth:`pose` at each of the lengths ``s`` (K,), m: the same interpolation (the
        position on the line, the rotation by Rodrigues about the piece's constant axis) for all at once."""
        s = np.asarray(s, dtype=float).reshape(-1)
        out = np.tile(np.eye(4), (len(s), 1, 1))
        if len(self.nodes) < 2:
            out[:] = self.nodes[0]
            return out
        n = len(self.s_nodes) - 2
        j = np.clip(np.searchsorted(self.s_nodes, s, side="right") - 1, 0, n)
        span = self.s_nodes[j + 1] - self.s_nodes[j]
        u = np.where(span <= 0, 1.0, np.clip((s - self.s_nodes[j]) / np.where(span <= 0, 1.0, span), 0.0, 1.0))
        N = np.array(self.nodes)
        W = np.array(self.rotvecs)[j] * u[:, None]
        out[:, :3, :3] = N[j, :3, :3] @ rotvecs_to_matrices(W)
        out[:, :3, 3] = (1.0 - u)[:, None] * N[j, :3, 3] + u[:, None] * N[j + 1, :3, 3]
        return out


class TrapezoidProfile:
    """Position ``s(t)`` of a rest-to-rest move over ``length`` at cruise ``speed`` and ``accel`` (any
    consistent units: m, m/s, m/s^2 or rad, rad/s, rad/s^2). A move too short to reach ``speed`` has a
    triangular profile peaking at ``sqrt(length * accel)``."""

    def __init__(self, length: float, speed: float, accel: float) -> None:
        self.length = max(float(length), 0.0)
        speed = max(float(speed), 1e-6)
        accel = max(float(accel), 1e-6)
        if self.length >= speed * speed / accel:
            self.v_peak = speed
            self.t_acc = speed / accel
            self.t_flat = (self.length - speed * speed / accel) / speed
        else:
            self.v_peak = math.sqrt(self.length * accel)
            self.t_acc = self.v_peak / accel
            self.t_flat = 0.0
        self.accel = accel
        self.duration = 2.0 * self.t_acc + self.t_flat

    def at(self, t: float) -> tuple[float, float]:
        """``(s, ds/dt)`` at time ``t`` from the start (clamped to the profile)."""
        a, ta, tf = self.accel, self.t_acc, self.t_flat
        if t <= 0.0:
            return 0.0, 0.0
        if t < ta:
            return 0.5 * a * t * t, a * t
        s_acc = 0.5 * a * ta * ta
        if t < ta + tf:
            return s_acc + self.v_peak * (t - ta), self.v_peak
        if t < self.duration:
            td = self.duration - t
            return self.length - 0.5 * a * td * td, a * td
        return self.length, 0.0

    def sampled(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sample times (K,) every ``dt_s`` plus the exact end, and the positions there (K,); the first
        sample is after t = 0, the last is exactly ``(duration, length)``. Empty for a zero length."""
        if self.length <= 0:
            return np.zeros(0), np.zeros(0)
        a, ta, tf, v, total = self.accel, self.t_acc, self.t_flat, self.v_peak, self.duration
        t = np.arange(1, math.ceil(total / dt_s - 1e-9) + 1) * dt_s
        t[-1] = total
        s = np.where(
            t < ta, 0.5 * a * t**2,
            np.where(t < ta + tf, 0.5 * a * ta**2 + v * (t - ta),
                     self.length - 0.5 * a * np.maximum(total - t, 0.0) ** 2))
        s[-1] = self.length
        return t, s


def trapezoid_times(length_m: float, speed_mps: float, accel_mps2: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (K,) and arc positions (K,) of a rest-to-rest trapezoidal (or triangular) profile,
    every ``dt_s`` plus the exact end; the first sample is after t = 0."""
    return TrapezoidProfile(length_m, speed_mps, accel_mps2).sampled(dt_s)
