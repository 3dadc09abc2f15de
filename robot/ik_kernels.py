"""Compiled kernels of the UR kinematics over many samples: the batched FK and the closed-form IK followed
along a path, for the checks before a cut and the simulator's motions (:class:`robot.kinematics.URKinematics`
calls them), and the joint frames along a joint path for the collision check's motion bounds
(:mod:`robot.collision`).

Why compiled: a path is tens to hundreds of poses, each a handful of 4x4 products and trigonometric calls;
as numpy over small arrays most of the time was per-call overhead. Each kernel is plain loops over scalars
(no fastmath: the results are the IEEE operations the Python per-pose path performs, to rounding).

Arrays are float64 and C-contiguous. DH parameters ``d``, ``a``, ``alpha`` are (6,) (m, m, rad), joints
radians, poses (4, 4) homogeneous transforms in the controller's base frame, metres.

The first call of a process loads the compiled code from numba's cache (a fraction of a second):
:func:`warm_up` does that before a frame arrives.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_TWO_PI = 2.0 * math.pi
#: A candidate is an exact solution when its FK is within this of the target (m, rad); the others, and
#: any pose at a wrist singularity, are left to the per-pose IK (status DOUBTFUL).
_EXACT = 1e-10

#: Status of a sample in :func:`ik_walk`.
SOLVED, NO_SOLUTION, DOUBTFUL, NOT_REACHED = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True)
def _dh(d: float, a: float, ca: float, sa: float, q: float, T: np.ndarray) -> np.ndarray:
    """``T`` (4, 4) := ``Rz(q) Tz(d) Tx(a) Rx(alpha)`` (as :func:`robot.models.dh_transform`), ``ca``, ``sa``
    the cosine and sine of alpha; returns ``T``."""
    cq, sq = math.cos(q), math.sin(q)
    T[0, 0], T[0, 1], T[0, 2], T[0, 3] = cq, -sq * ca, sq * sa, a * cq
    T[1, 0], T[1, 1], T[1, 2], T[1, 3] = sq, cq * ca, -cq * sa, a * sq
    T[2, 0], T[2, 1], T[2, 2], T[2, 3] = 0.0, sa, ca, d
    T[3, 0], T[3, 1], T[3, 2], T[3, 3] = 0.0, 0.0, 0.0, 1.0
    return T


@numba.njit(cache=True, nogil=True)
def _mul(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``C`` (4, 4) := ``A @ B`` for rigid transforms (last rows [0 0 0 1]); ``C`` is neither; returns it."""
    for i in range(3):
        for j in range(4):
            s = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
            C[i, j] = s + A[i, 3] if j == 3 else s
    C[3, 0], C[3, 1], C[3, 2], C[3, 3] = 0.0, 0.0, 0.0, 1.0
    return C


@numba.njit(cache=True, nogil=True)
def _inv(T: np.ndarray, Ti: np.ndarray) -> np.ndarray:
    """``Ti`` (4, 4) := the inverse of the rigid transform ``T`` (not ``Ti``); returns ``Ti``."""
    for i in range(3):
        for j in range(3):
            Ti[i, j] = T[j, i]
    for i in range(3):
        Ti[i, 3] = -(T[0, i] * T[0, 3] + T[1, i] * T[1, 3] + T[2, i] * T[2, 3])
    Ti[3, 0], Ti[3, 1], Ti[3, 2], Ti[3, 3] = 0.0, 0.0, 0.0, 1.0
    return Ti


@numba.njit(cache=True, nogil=True)
def _wrap(x: float) -> float:
    """Angle in (-pi, pi] (numpy's remainder of ``x + pi`` by 2 pi, minus pi)."""
    w = np.remainder(x + math.pi, _TWO_PI) - math.pi
    return w + _TWO_PI if w <= -math.pi else w


@numba.njit(cache=True, nogil=True)
def fk_batch(Q: np.ndarray, d: np.ndarray, a: np.ndarray, alpha: np.ndarray, T_flange_tcp: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ``T_base_tcp`` at joints ``Q`` (N, 6) rad: the DH product, then the TCP offset (4, 4)."""
    out = np.zeros((Q.shape[0], 4, 4))
    _fk_rows(Q, d, a, np.cos(alpha), np.sin(alpha), T_flange_tcp, out)
    return out


@numba.njit(cache=True, nogil=True)
def _fk_rows(Q: np.ndarray, d: np.ndarray, a: np.ndarray, ca: np.ndarray, sa: np.ndarray,
             T_flange_tcp: np.ndarray, out: np.ndarray) -> None:
    """:func:`fk_batch` into ``out`` (N, 4, 4); ``ca``, ``sa`` (6,) the cosines and sines of alpha."""
    n = Q.shape[0]
    R = T_flange_tcp
    for k in range(n):
        x0, x1, x2 = 1.0, 0.0, 0.0
        y0, y1, y2 = 0.0, 1.0, 0.0
        z0, z1, z2 = 0.0, 0.0, 1.0
        o0, o1, o2 = 0.0, 0.0, 0.0
        for i in range(6):
            c, s = math.cos(Q[k, i]), math.sin(Q[k, i])
            # Right-multiplying by a DH transform: the joint's turn about z mixes x and y, then the offsets
            # along the turned x and the old z, then the twist about the turned x mixes y and z.
            xr0, xr1, xr2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
            yr0, yr1, yr2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
            o0 = o0 + a[i] * xr0 + d[i] * z0
            o1 = o1 + a[i] * xr1 + d[i] * z1
            o2 = o2 + a[i] * xr2 + d[i] * z2
            ny0, ny1, ny2 = ca[i] * yr0 + sa[i] * z0, ca[i] * yr1 + sa[i] * z1, ca[i] * yr2 + sa[i] * z2
            z0, z1, z2 = ca[i] * z0 - sa[i] * yr0, ca[i] * z1 - sa[i] * yr1, ca[i] * z2 - sa[i] * yr2
            x0, x1, x2 = xr0, xr1, xr2
            y0, y1, y2 = ny0, ny1, ny2
        for j in range(3):
            out[k, 0, j] = x0 * R[0, j] + y0 * R[1, j] + z0 * R[2, j]
            out[k, 1, j] = x1 * R[0, j] + y1 * R[1, j] + z1 * R[2, j]
            out[k, 2, j] = x2 * R[0, j] + y2 * R[1, j] + z2 * R[2, j]
        out[k, 0, 3] = o0 + x0 * R[0, 3] + y0 * R[1, 3] + z0 * R[2, 3]
        out[k, 1, 3] = o1 + x1 * R[0, 3] + y1 * R[1, 3] + z1 * R[2, 3]
        out[k, 2, 3] = o2 + x2 * R[0, 3] + y2 * R[1, 3] + z2 * R[2, 3]
        out[k, 3, 0], out[k, 3, 1], out[k, 3, 2], out[k, 3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, nogil=True)
def closed_form(T06: np.ndarray, d: np.ndarray, a: np.ndarray, ca: np.ndarray, sa: np.ndarray, q6_default: float,
                Q: np.ndarray, valid: np.ndarray, W: np.ndarray) -> bool:
    """The up to 8 closed-form solutions for one flange pose ``T06`` (4, 4), written into ``Q`` (8, 6) rad
    (angles in (-pi, pi], branches in the order shoulder +-, wrist +-, elbow +-) with ``valid`` (8,) saying
    which exist; returns whether a candidate sits at a wrist singularity (q6 then ``q6_default``).
    ``ca``, ``sa`` (6,) are the cosines and sines of alpha, ``W`` (10, 4, 4) scratch (no allocation per
    pose)."""
    d4, d6 = d[3], d[5]
    a2, a3 = a[1], a[2]
    for c in range(8):
        valid[c] = False
    p0, p1 = T06[0, 3], T06[1, 3]
    p05x, p05y = p0 - d6 * T06[0, 2], p1 - d6 * T06[1, 2]
    r05 = math.hypot(p05x, p05y)
    if r05 < abs(d4) - 1e-12:
        return False
    phi1 = math.atan2(p05y, p05x)
    phi2 = math.acos(min(1.0, abs(d4) / max(r05, 1e-12)))
    singular = False
    col = 0
    for s1 in (1.0, -1.0):
        q1 = phi1 + s1 * phi2 + math.pi / 2
        c1, sn1 = math.cos(q1), math.sin(q1)
        c5 = (p0 * sn1 - p1 * c1 - d4) / d6
        ok1 = abs(c5) <= 1.0 + 1e-9
        c5 = min(1.0, max(-1.0, c5))
        T01i = _inv(_dh(d[0], a[0], ca[0], sa[0], q1, W[0]), W[1])
        for s5 in (1.0, -1.0):
            q5 = s5 * math.acos(c5)
            sin5 = math.sin(q5)
            if abs(sin5) < 1e-9:
                singular = singular or ok1
                q6 = q6_default
            else:
                # Rows of T60 = T06^-1: its rotation is T06's transposed.
                q6 = math.atan2((-T06[0, 1] * sn1 + T06[1, 1] * c1) / sin5, (T06[0, 0] * sn1 - T06[1, 0] * c1) / sin5)
            T46 = _mul(_dh(d[4], a[4], ca[4], sa[4], q5, W[2]), _dh(d[5], a[5], ca[5], sa[5], q6, W[3]), W[4])
            T56i = _inv(T46, W[5])
            T14 = _mul(_mul(T01i, T06, W[6]), T56i, W[7])
            p14x, p14y = T14[0, 3], T14[1, 3]
            r14 = math.hypot(p14x, p14y)
            c3 = (r14 * r14 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            ok2 = ok1 and abs(c3) <= 1.0 + 1e-9 and r14 >= 1e-12
            c3 = min(1.0, max(-1.0, c3))
            for s3 in (1.0, -1.0):
                q3 = s3 * math.acos(c3)
                q2 = math.atan2(p14y, p14x) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                T13 = _mul(_dh(d[1], a[1], ca[1], sa[1], q2, W[2]), _dh(d[2], a[2], ca[2], sa[2], q3, W[3]), W[4])
                T34 = _mul(_inv(T13, W[5]), T14, W[8])
                q4 = math.atan2(T34[1, 0], T34[0, 0])
                Q[col, 0], Q[col, 1], Q[col, 2] = _wrap(q1), _wrap(q2), _wrap(q3)
                Q[col, 3], Q[col, 4], Q[col, 5] = _wrap(q4), _wrap(q5), _wrap(q6)
                valid[col] = ok2
                col += 1
    return singular


@numba.njit(cache=True, nogil=True)
def solutions(T_base_tcp: np.ndarray, q6_default: float, d: np.ndarray, a: np.ndarray, alpha: np.ndarray,
              T_flange_tcp: np.ndarray, T_tcp_flange: np.ndarray, Q: np.ndarray, valid: np.ndarray,
              exact: np.ndarray, W: np.ndarray, F: np.ndarray) -> bool:
    """:func:`_solutions` with the DH twists ``alpha`` (6,) rad."""
    return _solutions(T_base_tcp, q6_default, d, a, np.cos(alpha), np.sin(alpha), T_flange_tcp, T_tcp_flange, Q,
                      valid, exact, W, F)


@numba.njit(cache=True, nogil=True)
def _solutions(T_base_tcp: np.ndarray, q6_default: float, d: np.ndarray, a: np.ndarray, ca: np.ndarray,
               sa: np.ndarray, T_flange_tcp: np.ndarray, T_tcp_flange: np.ndarray, Q: np.ndarray, valid: np.ndarray,
               exact: np.ndarray, W: np.ndarray, F: np.ndarray) -> bool:
    """The closed-form candidates for the TCP pose ``T_base_tcp`` (4, 4) (see :func:`closed_form`: ``Q``
    (8, 6) rad, ``valid`` (8,)) and ``exact`` (8,): which of them reproduce the pose by FK to 1e-10 m and
    1e-10 rad. Returns whether a candidate sits at a wrist singularity. ``W`` (10, 4, 4) and ``F``
    (8, 4, 4) are scratch."""
    singular = closed_form(_mul(T_base_tcp, T_tcp_flange, W[9]), d, a, ca, sa, q6_default, Q, valid, W)
    _fk_rows(Q, d, a, ca, sa, T_flange_tcp, F)
    T = T_base_tcp
    for c in range(8):
        exact[c] = False
        if not valid[c]:
            continue
        dx, dy, dz = F[c, 0, 3] - T[0, 3], F[c, 1, 3] - T[1, 3], F[c, 2, 3] - T[2, 3]
        dp = math.sqrt(dx * dx + dy * dy + dz * dz)
        # R_err = F_R^T T_R: its trace and antisymmetric part, column by column (the rotation angle's
        # sine is half the latter's norm; a trace <= 1 is a turn of 90 degrees or more).
        tr = 0.0
        for j in range(3):
            tr += F[c, 0, j] * T[0, j] + F[c, 1, j] * T[1, j] + F[c, 2, j] * T[2, j]
        k0 = k1 = k2 = 0.0
        for r in range(3):
            k0 += F[c, r, 2] * T[r, 1] - F[c, r, 1] * T[r, 2]
            k1 += F[c, r, 0] * T[r, 2] - F[c, r, 2] * T[r, 0]
            k2 += F[c, r, 1] * T[r, 0] - F[c, r, 0] * T[r, 1]
        dr = 0.5 * math.sqrt(k0 * k0 + k1 * k1 + k2 * k2) if tr > 1.0 else np.inf
        exact[c] = dp <= _EXACT and dr <= _EXACT
    return singular


@numba.njit(cache=True, nogil=True)
def ik_walk(T_path: np.ndarray, start: int, q_prev: np.ndarray, d: np.ndarray, a: np.ndarray, alpha: np.ndarray,
            T_flange_tcp: np.ndarray, T_tcp_flange: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
            out: np.ndarray, status: np.ndarray) -> int:
    """Follow the closed-form IK along TCP poses ``T_path`` (N, 4, 4) from sample ``start``, each sample's
    solution the one nearest (largest joint difference) the joints before it (``q_prev`` (6,) rad for the
    first, updated in place; a sample without a solution keeps them), every joint on its 2-pi turn nearest
    those joints and one turn back where that is outside ``q_min``..``q_max`` (6,) rad.

    Writes ``out`` (N, 6) rad and ``status`` (N,) (SOLVED / NO_SOLUTION) sample by sample, and stops at the
    first sample it cannot settle alone (a wrist singularity, a candidate that is no exact solution and
    needs the Jacobian polish): that sample is DOUBTFUL and its index returned, for the per-pose IK to
    decide and the walk to resume after it. Returns N when it got to the end."""
    n = T_path.shape[0]
    Q = np.zeros((8, 6))
    valid = np.zeros(8, dtype=np.bool_)
    exact = np.zeros(8, dtype=np.bool_)
    q_best = np.zeros(6)
    v = np.zeros(6)
    W = np.zeros((10, 4, 4))
    F = np.zeros((8, 4, 4))
    ca, sa = np.cos(alpha), np.sin(alpha)
    for i in range(start, n):
        if _solutions(T_path[i], q_prev[5], d, a, ca, sa, T_flange_tcp, T_tcp_flange, Q, valid, exact, W, F):
            status[i] = DOUBTFUL
            return i
        best_cost = np.inf
        found = False
        for c in range(8):
            if not valid[c]:
                continue
            if not exact[c]:
                status[i] = DOUBTFUL
                return i
            # Each joint on its turn nearest the joints before, one turn back when outside the limits.
            cost = 0.0
            inside = True
            for j in range(6):
                x = Q[c, j] + _TWO_PI * np.rint((q_prev[j] - Q[c, j]) / _TWO_PI)
                if x > q_max[j]:
                    x -= _TWO_PI
                if x < q_min[j]:
                    x += _TWO_PI
                if x < q_min[j] or x > q_max[j]:
                    inside = False
                    break
                v[j] = x
                cost = max(cost, abs(x - q_prev[j]))
            if inside and cost < best_cost:
                best_cost = cost
                found = True
                q_best[:] = v
        if not found:
            status[i] = NO_SOLUTION
            continue
        status[i] = SOLVED
        out[i] = q_best
        q_prev[:] = q_best
    return n


@numba.njit(cache=True, nogil=True)
def _joint_frames(q: np.ndarray, placements: np.ndarray, out: np.ndarray) -> None:
    """``out`` (J, 4, 4) := the frames of a chain's revolute-z joints in the base frame at joints ``q`` (J,)
    rad: joint k's frame is joint k-1's times its placement ``placements[k]`` (J, 4, 4) (Pinocchio's
    ``jointPlacements[k + 1]``) times the turn Rz(q_k); its z axis through its origin is the joint's axis."""
    T = np.eye(4)
    for k in range(q.shape[0]):
        A = out[k]
        _mul(T, placements[k], A)
        c, s = math.cos(q[k]), math.sin(q[k])
        for i in range(3):
            x, y = A[i, 0], A[i, 1]
            A[i, 0] = c * x + s * y
            A[i, 1] = c * y - s * x
        T = A


@numba.njit(cache=True, nogil=True)
def path_bounds(Q: np.ndarray, placements: np.ndarray, part_joint: np.ndarray, part_centre: np.ndarray,
                part_radius: np.ndarray, joints: np.ndarray, lever: np.ndarray) -> np.ndarray:
    """(N - 1, G) per piece of the straight joint path through ``Q`` (N, 6) rad and per part, a bound (m)
    on how far the part moves against a frame: each joint k in ``joints[g]`` (G, 6) bool turns it by
    |dq_k| about joint k's axis, at most as far from the axis as it is at the piece's start (the distance
    of its centre ``part_centre[g]`` (G, 3), in the frame of its joint ``part_joint[g]`` (1..6), plus
    ``part_radius[g]`` (m)) plus what the joints after k move it on the way (|dq_j| times ``lever[g, j]``
    (G, 6) m/rad, the chain's bound on its distance from joint j's axis); never more than the lever arms'
    bound alone. ``placements`` (6, 4, 4): see :func:`_joint_frames`."""
    n = Q.shape[0]
    G = part_joint.shape[0]
    out = np.zeros((max(n - 1, 0), G))
    F = np.zeros((6, 4, 4))
    D = np.zeros(6)
    for r in range(n - 1):
        _joint_frames(Q[r], placements, F)
        for k in range(6):
            D[k] = abs(Q[r + 1, k] - Q[r, k])
        for g in range(G):
            Fb = F[part_joint[g] - 1]
            c = part_centre[g]
            p0 = Fb[0, 0] * c[0] + Fb[0, 1] * c[1] + Fb[0, 2] * c[2] + Fb[0, 3]
            p1 = Fb[1, 0] * c[0] + Fb[1, 1] * c[1] + Fb[1, 2] * c[2] + Fb[1, 3]
            p2 = Fb[2, 0] * c[0] + Fb[2, 1] * c[1] + Fb[2, 2] * c[2] + Fb[2, 3]
            old = 0.0
            new = 0.0
            after = 0.0
            for k in range(5, -1, -1):
                old += D[k] * lever[g, k]
                if not joints[g, k]:
                    continue
                v0, v1, v2 = p0 - F[k, 0, 3], p1 - F[k, 1, 3], p2 - F[k, 2, 3]
                z0, z1, z2 = F[k, 0, 2], F[k, 1, 2], F[k, 2, 2]
                x0, x1, x2 = v1 * z2 - v2 * z1, v2 * z0 - v0 * z2, v0 * z1 - v1 * z0
                radius = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) + part_radius[g]
                new += D[k] * (radius + after)
                after += D[k] * lever[g, k]
            out[r, g] = min(new, old)
    return out


_warm = False


def warm_up() -> None:
    """Load (or compile, the first time on a machine) every kernel, so that the first plan after a frame
    does not pay for it; once per process (later calls return at once)."""
    global _warm
    if _warm:
        return
    d = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
    a = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
    alpha = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])
    eye = np.eye(4)
    q = np.array([0.0, -1.5, 1.5, -1.5, -1.5, 0.0])
    T = fk_batch(q[None, :], d, a, alpha, eye)
    ik_walk(T, 0, q.copy(), d, a, alpha, eye, eye, np.full(6, -2 * _TWO_PI), np.full(6, 2 * _TWO_PI),
            np.zeros((1, 6)), np.zeros(1, dtype=np.int8))
    solutions(T[0], 0.0, d, a, alpha, eye, eye, np.zeros((8, 6)), np.zeros(8, dtype=np.bool_),
              np.zeros(8, dtype=np.bool_), np.zeros((10, 4, 4)), np.zeros((8, 4, 4)))
    path_bounds(np.vstack((q, q)), np.ascontiguousarray(np.tile(eye, (6, 1, 1))), np.array([6]), np.zeros((1, 3)),
                np.zeros(1), np.ones((1, 6), dtype=np.bool_), np.ones((1, 6)))
    _warm = True
