"""Compiled kernels of the UR kinematics over many samples: the batched FK and the closed-form IK followed
along a path, for the checks before a cut and the simulator's motions (:class:`robot.kinematics.URKinematics`
calls them), and for the collision check (:mod:`robot.collision`) the joint frames along a joint path for
its motion bounds and the conservative advancement along a move on lower bounds of the parts' distances
(capsules, boxes, a half-space), which picks the configurations and pairs coal is asked about.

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


# The 4x4 helpers work on stacks of transforms by index (``W[w]``), never on views of them: in the IK's
# closed form a view per product cost more than the product.
@numba.njit(cache=True, nogil=True)
def _dh(d: float, a: float, ca: float, sa: float, q: float, W: np.ndarray, w: int) -> None:
    """``W[w]`` (4, 4) := ``Rz(q) Tz(d) Tx(a) Rx(alpha)`` (as :func:`robot.models.dh_transform`), ``ca``,
    ``sa`` the cosine and sine of alpha."""
    cq, sq = math.cos(q), math.sin(q)
    W[w, 0, 0], W[w, 0, 1], W[w, 0, 2], W[w, 0, 3] = cq, -sq * ca, sq * sa, a * cq
    W[w, 1, 0], W[w, 1, 1], W[w, 1, 2], W[w, 1, 3] = sq, cq * ca, -cq * sa, a * sq
    W[w, 2, 0], W[w, 2, 1], W[w, 2, 2], W[w, 2, 3] = 0.0, sa, ca, d
    W[w, 3, 0], W[w, 3, 1], W[w, 3, 2], W[w, 3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, nogil=True)
def _mul(A: np.ndarray, ia: int, B: np.ndarray, ib: int, C: np.ndarray, ic: int) -> None:
    """``C[ic]`` (4, 4) := ``A[ia] @ B[ib]`` for rigid transforms (last rows [0 0 0 1]); ``C[ic]`` is
    neither of them."""
    for i in range(3):
        for j in range(4):
            s = A[ia, i, 0] * B[ib, 0, j] + A[ia, i, 1] * B[ib, 1, j] + A[ia, i, 2] * B[ib, 2, j]
            C[ic, i, j] = s + A[ia, i, 3] if j == 3 else s
    C[ic, 3, 0], C[ic, 3, 1], C[ic, 3, 2], C[ic, 3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, nogil=True)
def _inv(T: np.ndarray, it: int, Ti: np.ndarray, ii: int) -> None:
    """``Ti[ii]`` (4, 4) := the inverse of the rigid transform ``T[it]`` (not ``Ti[ii]``)."""
    for i in range(3):
        for j in range(3):
            Ti[ii, i, j] = T[it, j, i]
    for i in range(3):
        Ti[ii, i, 3] = -(T[it, 0, i] * T[it, 0, 3] + T[it, 1, i] * T[it, 1, 3] + T[it, 2, i] * T[it, 2, 3])
    Ti[ii, 3, 0], Ti[ii, 3, 1], Ti[ii, 3, 2], Ti[ii, 3, 3] = 0.0, 0.0, 0.0, 1.0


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
def joint_line_tcp_step(q0: np.ndarray, dq: np.ndarray, u: np.ndarray, d: np.ndarray, a: np.ndarray,
                        alpha: np.ndarray, T_flange_tcp: np.ndarray) -> float:
    """The largest distance (m) between the TCPs (FK as :func:`fk_batch`) of consecutive samples
    ``q0 + u[i] dq`` ((6,) rad each, ``u`` (n,)) of a straight joint path; numpy's max of the norms (NaN
    if one is NaN)."""
    n = u.shape[0]
    Q = np.empty((n, 6))
    for i in range(n):
        for j in range(6):
            Q[i, j] = q0[j] + u[i] * dq[j]
    F = np.zeros((n, 4, 4))
    _fk_rows(Q, d, a, np.cos(alpha), np.sin(alpha), T_flange_tcp, F)
    worst = 0.0
    for i in range(n - 1):
        dx, dy, dz = F[i + 1, 0, 3] - F[i, 0, 3], F[i + 1, 1, 3] - F[i, 1, 3], F[i + 1, 2, 3] - F[i, 2, 3]
        v = math.sqrt(dx * dx + dy * dy + dz * dz)
        if i == 0 or (worst == worst and (v != v or v > worst)):
            worst = v
    return worst


@numba.njit(cache=True, nogil=True)
def signature_codes(Q: np.ndarray, d: np.ndarray, a: np.ndarray, alpha: np.ndarray, out: np.ndarray) -> None:
    """``out`` (M, 3) int64 := the configuration of each row of ``Q`` (M, 6) rad, each +1 or -1: the shoulder
    (the sign of q1 - atan2 of the wrist centre - pi / 2, taken into (-pi, pi]), the elbow (sign of
    sin q3) and the wrist (sign of sin q5); the wrist centre from the flange of the DH product."""
    n = Q.shape[0]
    F = np.zeros((n, 4, 4))
    _fk_rows(Q, d, a, np.cos(alpha), np.sin(alpha), np.eye(4), F)
    for k in range(n):
        p05x, p05y = F[k, 0, 3] - d[5] * F[k, 0, 2], F[k, 1, 3] - d[5] * F[k, 1, 2]
        x = Q[k, 0] - math.atan2(p05y, p05x) - math.pi / 2
        w = x - _TWO_PI * np.rint(x / _TWO_PI)  # math.remainder's (-pi, pi]; its sign is what counts
        out[k, 0] = 1 if w >= 0 else -1
        out[k, 1] = 1 if math.sin(Q[k, 2]) >= 0 else -1
        out[k, 2] = 1 if math.sin(Q[k, 4]) >= 0 else -1


@numba.njit(cache=True, nogil=True)
def _largest(v: np.ndarray) -> tuple[float, int]:
    """(max, argmax) of ``v`` (6,) as numpy gives them: NaN and its first index where there is one, else the
    largest and the first index holding it."""
    best, at = v[0], 0
    for j in range(1, v.shape[0]):
        if best != best:
            break
        if v[j] != v[j] or v[j] > best:
            best, at = v[j], j
    return best, at


@numba.njit(cache=True, nogil=True)
def walk_steps(Q: np.ndarray, solved: np.ndarray, q_from: np.ndarray, step_rad: np.ndarray,
               step_joint: np.ndarray) -> None:
    """``step_rad`` (N,) := each solved sample's largest joint change (rad) from the joints of the last solved
    sample before it (``q_from`` (6,) rad for the first), ``step_joint`` (N,) the joint (0-5) changing most
    (the first of equals); 0 and 0 where not solved. ``Q`` (N, 6) rad."""
    dq = np.empty(6)
    last = -1
    for i in range(Q.shape[0]):
        if not solved[i]:
            step_rad[i], step_joint[i] = 0.0, 0
            continue
        for j in range(6):
            dq[j] = abs(Q[i, j] - (Q[last, j] if last >= 0 else q_from[j]))
        step_rad[i], step_joint[i] = _largest(dq)
        last = i


@numba.njit(cache=True, nogil=True)
def path_changes(Q: np.ndarray, solved: np.ndarray, line: np.ndarray, step: np.ndarray, q_current: np.ndarray,
                 d: np.ndarray, a: np.ndarray, alpha: np.ndarray, step_limit_rad: float, before: np.ndarray,
                 after: np.ndarray, flagged: np.ndarray, sig_last: np.ndarray) -> float:
    """The configuration along the samples ``Q`` (N, 6) rad of a path (``solved`` (N,): those with joints;
    ``line`` (N,): those on a linear move; ``step`` (N,) rad their joint steps) from ``q_current`` (6,):
    ``before`` / ``after`` (N, 3) := for each solved sample the configuration (:func:`signature_codes`) of
    the solved sample before it (of ``q_current`` for the first) and its own, 0 elsewhere; ``flagged`` (N,)
    := not solved, or on a line with a configuration change or a step above ``step_limit_rad``;
    ``sig_last`` (3,) := the last solved sample's configuration (``q_current``'s without one). Returns the
    largest step of the solved samples on a line (numpy's max: NaN if one is NaN; 0 without any)."""
    n = Q.shape[0]
    m = 0
    for k in range(n):
        if solved[k]:
            m += 1
    Qs = np.empty((m + 1, 6))
    for j in range(6):
        Qs[0, j] = q_current[j]
    r = 1
    for k in range(n):
        if solved[k]:
            for j in range(6):
                Qs[r, j] = Q[k, j]
            r += 1
    codes = np.empty((m + 1, 3), dtype=np.int64)
    signature_codes(Qs, d, a, alpha, codes)
    for j in range(3):
        sig_last[j] = codes[m, j]
    largest = 0.0
    any_on_line = False
    r = 1
    for k in range(n):
        for j in range(3):
            before[k, j] = 0
            after[k, j] = 0
        if not solved[k]:
            flagged[k] = True
            continue
        changed = False
        for j in range(3):
            before[k, j] = codes[r - 1, j]
            after[k, j] = codes[r, j]
            if codes[r, j] != codes[r - 1, j]:
                changed = True
        r += 1
        flagged[k] = line[k] and (changed or step[k] > step_limit_rad)
        if line[k]:
            v = step[k]
            if not any_on_line:
                largest, any_on_line = v, True
            elif largest == largest and (v != v or v > largest):
                largest = v
    return largest


@numba.njit(cache=True, nogil=True)
def nearest_turns(Q: np.ndarray, q_seed: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, out: np.ndarray,
                  ok: np.ndarray) -> None:
    """Each row of ``Q`` (M, 6) rad with every joint shifted by a whole number of turns to lie nearest
    ``q_seed`` (6,) inside ``q_min``..``q_max`` (6,): of the turn nearest the seed and one turn either side,
    the nearest inside the limits (the first of equals, in that order: one back, nearest, one on). Writes
    ``out`` (M, 6) rad and ``ok`` (M,): whether every joint of the row has such a turn."""
    for r in range(Q.shape[0]):
        ok[r] = True
        for j in range(6):
            base = Q[r, j] + _TWO_PI * np.rint((q_seed[j] - Q[r, j]) / _TWO_PI)
            found = False
            best = 0.0
            for k in (-1.0, 0.0, 1.0):
                v = base + k * _TWO_PI
                if q_min[j] <= v <= q_max[j] and (not found or abs(v - q_seed[j]) < abs(best - q_seed[j])):
                    best = v
                    found = True
            if not found:
                ok[r] = False
                break
            out[r, j] = best


@numba.njit(cache=True, nogil=True)
def closed_form(d: np.ndarray, a: np.ndarray, ca: np.ndarray, sa: np.ndarray, q6_default: float,
                Q: np.ndarray, valid: np.ndarray, W: np.ndarray) -> bool:
    """The up to 8 closed-form solutions for one flange pose ``T06`` = ``W[9]`` (4, 4), written into ``Q``
    (8, 6) rad (angles in (-pi, pi], branches in the order shoulder +-, wrist +-, elbow +-) with ``valid``
    (8,) saying which exist; returns whether a candidate sits at a wrist singularity (q6 then
    ``q6_default``). ``ca``, ``sa`` (6,) are the cosines and sines of alpha, ``W[0:9]`` scratch (no
    allocation per pose)."""
    d4, d6 = d[3], d[5]
    a2, a3 = a[1], a[2]
    for c in range(8):
        valid[c] = False
    T06 = 9
    p0, p1 = W[T06, 0, 3], W[T06, 1, 3]
    p05x, p05y = p0 - d6 * W[T06, 0, 2], p1 - d6 * W[T06, 1, 2]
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
        _dh(d[0], a[0], ca[0], sa[0], q1, W, 0)
        _inv(W, 0, W, 1)  # T01^-1 in W[1]
        for s5 in (1.0, -1.0):
            q5 = s5 * math.acos(c5)
            sin5 = math.sin(q5)
            if abs(sin5) < 1e-9:
                singular = singular or ok1
                q6 = q6_default
            else:
                # Rows of T60 = T06^-1: its rotation is T06's transposed.
                q6 = math.atan2((-W[T06, 0, 1] * sn1 + W[T06, 1, 1] * c1) / sin5,
                                (W[T06, 0, 0] * sn1 - W[T06, 1, 0] * c1) / sin5)
            _dh(d[4], a[4], ca[4], sa[4], q5, W, 2)
            _dh(d[5], a[5], ca[5], sa[5], q6, W, 3)
            _mul(W, 2, W, 3, W, 4)  # T46
            _inv(W, 4, W, 5)  # T46^-1
            _mul(W, 1, W, T06, W, 6)
            _mul(W, 6, W, 5, W, 7)  # T14 in W[7]
            p14x, p14y = W[7, 0, 3], W[7, 1, 3]
            r14 = math.hypot(p14x, p14y)
            c3 = (r14 * r14 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            ok2 = ok1 and abs(c3) <= 1.0 + 1e-9 and r14 >= 1e-12
            c3 = min(1.0, max(-1.0, c3))
            for s3 in (1.0, -1.0):
                q3 = s3 * math.acos(c3)
                q2 = math.atan2(p14y, p14x) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                _dh(d[1], a[1], ca[1], sa[1], q2, W, 2)
                _dh(d[2], a[2], ca[2], sa[2], q3, W, 3)
                _mul(W, 2, W, 3, W, 4)  # T13
                _inv(W, 4, W, 5)
                _mul(W, 5, W, 7, W, 8)  # T34
                q4 = math.atan2(W[8, 1, 0], W[8, 0, 0])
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
    # T06 = T_base_tcp @ T_tcp_flange into W[9] (_mul's arithmetic).
    for i in range(3):
        for j in range(4):
            v = (T_base_tcp[i, 0] * T_tcp_flange[0, j] + T_base_tcp[i, 1] * T_tcp_flange[1, j]
                 + T_base_tcp[i, 2] * T_tcp_flange[2, j])
            W[9, i, j] = v + T_base_tcp[i, 3] if j == 3 else v
    W[9, 3, 0], W[9, 3, 1], W[9, 3, 2], W[9, 3, 3] = 0.0, 0.0, 0.0, 1.0
    singular = closed_form(d, a, ca, sa, q6_default, Q, valid, W)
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
    ``jointPlacements[k + 1]``) times the turn Rz(q_k); its z axis through its origin is the joint's axis.
    The products are :func:`_mul`'s arithmetic (the identity before joint 0), written on the arrays'
    elements: taking views of them per product cost more than the product."""
    for k in range(q.shape[0]):
        for i in range(3):
            if k == 0:
                a0, a1, a2, a3 = 1.0 if i == 0 else 0.0, 1.0 if i == 1 else 0.0, 1.0 if i == 2 else 0.0, 0.0
            else:
                a0, a1, a2, a3 = out[k - 1, i, 0], out[k - 1, i, 1], out[k - 1, i, 2], out[k - 1, i, 3]
            for j in range(4):
                v = a0 * placements[k, 0, j] + a1 * placements[k, 1, j] + a2 * placements[k, 2, j]
                out[k, i, j] = v + a3 if j == 3 else v
        out[k, 3, 0], out[k, 3, 1], out[k, 3, 2], out[k, 3, 3] = 0.0, 0.0, 0.0, 1.0
        c, s = math.cos(q[k]), math.sin(q[k])
        for i in range(3):
            x, y = out[k, i, 0], out[k, i, 1]
            out[k, i, 0] = c * x + s * y
            out[k, i, 1] = c * y - s * x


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
            b = part_joint[g] - 1
            c0, c1, c2 = part_centre[g, 0], part_centre[g, 1], part_centre[g, 2]
            p0 = F[b, 0, 0] * c0 + F[b, 0, 1] * c1 + F[b, 0, 2] * c2 + F[b, 0, 3]
            p1 = F[b, 1, 0] * c0 + F[b, 1, 1] * c1 + F[b, 1, 2] * c2 + F[b, 1, 3]
            p2 = F[b, 2, 0] * c0 + F[b, 2, 1] * c1 + F[b, 2, 2] * c2 + F[b, 2, 3]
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


@numba.njit(cache=True, nogil=True)
def move_fractions(seg_len_m: np.ndarray, counts: np.ndarray, length_m: float, out: np.ndarray) -> None:
    """``out`` (1 + sum(counts),) := how far along a move (0..1, by TCP distance) its start and each of its
    samples are: the move is lines of ``seg_len_m`` (L,) m (``length_m`` their sum), ``counts`` (L,) samples
    into each, sample k (1..n) of the n into a line k / n of the way along it, after the lines before it;
    a move of no length: 0 then 1 for every sample."""
    out[0] = 0.0
    at = 1
    if not length_m > 0:
        for r in range(1, out.shape[0]):
            out[r] = 1.0
        return
    done = 0.0
    for i in range(counts.shape[0]):
        c = counts[i]
        for k in range(1, c + 1):
            out[at] = (done + seg_len_m[i] * k / c) / length_m
            at += 1
        done += seg_len_m[i]


@numba.njit(cache=True, nogil=True)
def move_bounds(Q_knots: np.ndarray, F_knots: np.ndarray, T_flange: np.ndarray, piece_rad: float,
                placements: np.ndarray, part_joint: np.ndarray, part_centre: np.ndarray, part_radius: np.ndarray,
                joints: np.ndarray, lever: np.ndarray, flange_groups: np.ndarray, flange_arms: np.ndarray):
    """The joint path of one move and, per group, how far its moving part may have moved along it.

    Q_knots : (N, 6) rad, straight in joint space between knots; F_knots (N,) their fractions of the move.
    T_flange: (N, 4, 4) ``T_base_flange`` at the knots of a linear move (the controller drives the flange
              straight between them), (0, 4, 4) for a joint move, whose knots are split into pieces of at
              most ``piece_rad`` per joint (so that the bounds follow the arm's reach as it goes).
    The per-piece bounds are :func:`path_bounds` (the other arguments); for a linear move the groups
    ``flange_groups`` (parts on the last link against the cell) are also bounded by the flange's travel plus
    its turn times their ``flange_arms`` (m), the smaller holding.

    Returns (Q (M, 6) rad, F (M,), Bt (G, M) m: from the first knot to each, cumulated)."""
    n = Q_knots.shape[0]
    linear = T_flange.shape[0] > 0
    counts = np.ones(max(n - 1, 0), dtype=np.int64)
    if not linear:
        for r in range(n - 1):
            lead = 0.0
            for j in range(6):
                lead = max(lead, abs(Q_knots[r + 1, j] - Q_knots[r, j]))
            counts[r] = max(1, int(math.ceil(lead / piece_rad)))
    m = 1 + int(counts.sum())
    Q = np.empty((m, 6))
    F = np.empty(m)
    Q[0] = Q_knots[0]
    F[0] = F_knots[0]
    at = 1
    for r in range(n - 1):
        c = counts[r]
        for i in range(1, c + 1):
            u = i / c
            for j in range(6):
                Q[at, j] = Q_knots[r, j] + u * (Q_knots[r + 1, j] - Q_knots[r, j])
            F[at] = F_knots[r] + u * (F_knots[r + 1] - F_knots[r])
            at += 1
    G = part_joint.shape[0]
    Bt = np.zeros((G, m))
    if m < 2:
        return Q, F, Bt
    piece = path_bounds(Q, placements, part_joint, part_centre, part_radius, joints, lever)
    if linear:
        for r in range(m - 1):
            dx = T_flange[r + 1, 0, 3] - T_flange[r, 0, 3]
            dy = T_flange[r + 1, 1, 3] - T_flange[r, 1, 3]
            dz = T_flange[r + 1, 2, 3] - T_flange[r, 2, 3]
            travel = math.sqrt(dx * dx + dy * dy + dz * dz)
            tr = 0.0
            for i in range(3):
                tr += (T_flange[r, 0, i] * T_flange[r + 1, 0, i] + T_flange[r, 1, i] * T_flange[r + 1, 1, i]
                       + T_flange[r, 2, i] * T_flange[r + 1, 2, i])
            turn = math.acos(min(1.0, max(-1.0, 0.5 * (tr - 1.0))))
            for f in range(flange_groups.shape[0]):
                g = flange_groups[f]
                piece[r, g] = min(piece[r, g], travel + turn * flange_arms[f])
    for g in range(G):
        total = 0.0
        for r in range(m - 1):
            total += piece[r, g]
            Bt[g, r + 1] = total
    return Q, F, Bt


#: Part kinds of the lower bounds (:func:`pair_lower_bound`): a capsule (a segment with a radius), a box, a
#: half-space (below the top face of its box), a cylinder (a segment with a radius, flat ends).
SEGMENT, BOX, HALFSPACE, CYLINDER = 0, 1, 2, 3
#: Taken off every lower bound (m): coal's iterative distances (GJK) are within about 1e-6 m of exact.
_LB_SLACK_M = 1e-5
#: Golden-section steps of the search along a segment for its point nearest a box.
_GOLDEN_STEPS = 18


@numba.njit(cache=True, nogil=True)
def _seg_seg(S: np.ndarray) -> float:
    """Distance (m) between the segments ``S[0]``-``S[1]`` and ``S[2]``-``S[3]`` (rows of the scratch ``S``
    (8, 3)), by the clamped parameters of their closest points, which go to ``S[4]`` and ``S[5]``."""
    aa = ee = f = cc = bb = 0.0
    for i in range(3):
        d1, d2, r = S[1, i] - S[0, i], S[3, i] - S[2, i], S[0, i] - S[2, i]
        aa += d1 * d1
        ee += d2 * d2
        f += d2 * r
        cc += d1 * r
        bb += d1 * d2
    if aa <= 1e-18 and ee <= 1e-18:
        s = t = 0.0
    elif aa <= 1e-18:
        s = 0.0
        t = min(1.0, max(0.0, f / ee))
    elif ee <= 1e-18:
        t = 0.0
        s = min(1.0, max(0.0, -cc / aa))
    else:
        den = aa * ee - bb * bb
        s = min(1.0, max(0.0, (bb * f - cc * ee) / den)) if den > 1e-18 else 0.0
        t = (bb * s + f) / ee
        if t < 0.0:
            t = 0.0
            s = min(1.0, max(0.0, -cc / aa))
        elif t > 1.0:
            t = 1.0
            s = min(1.0, max(0.0, (bb - cc) / aa))
    g = 0.0
    for i in range(3):
        S[4, i] = S[0, i] + s * (S[1, i] - S[0, i])
        S[5, i] = S[2, i] + t * (S[3, i] - S[2, i])
        x = S[4, i] - S[5, i]
        g += x * x
    return math.sqrt(g)


@numba.njit(cache=True, nogil=True)
def _local_gap(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, s: float, h0: float, h1: float,
               h2: float, k: int, half: float, radius: float, cylinder: bool) -> tuple[float, float, float]:
    """The vector (3 floats, the shape's frame) from the nearest point of a shape centred at its frame's origin
    to the point ``a + s (b - a)`` of the segment a-b (the shape's frame): a box of half extents h, or
    (``cylinder``) a cylinder of ``radius`` and half-length ``half`` along axis ``k``. On scalars (an array
    for the point cost more than the arithmetic)."""
    x0, x1, x2 = a0 + s * (b0 - a0), a1 + s * (b1 - a1), a2 + s * (b2 - a2)
    if not cylinder:
        return x0 - min(h0, max(-h0, x0)), x1 - min(h1, max(-h1, x1)), x2 - min(h2, max(-h2, x2))
    # Along the axis (c) and the two axes after it in turn (u, v): the cylinder as if its axis were z.
    if k == 0:
        c, u, v = x0, x1, x2
    elif k == 1:
        c, u, v = x1, x2, x0
    else:
        c, u, v = x2, x0, x1
    c = c - min(half, max(-half, c))
    rho = math.sqrt(u * u + v * v)
    scale = max(0.0, rho - radius) / rho if rho > 0.0 else 0.0
    u *= scale
    v *= scale
    if k == 0:
        return c, u, v
    if k == 1:
        return v, c, u
    return u, v, c


@numba.njit(cache=True, nogil=True)
def _gap2_at(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, s: float, h0: float, h1: float,
             h2: float, k: int, half: float, radius: float, cylinder: bool) -> float:
    """Squared length of :func:`_local_gap` (the same arguments)."""
    g0, g1, g2 = _local_gap(a0, a1, a2, b0, b1, b2, s, h0, h1, h2, k, half, radius, cylinder)
    return g0 * g0 + g1 * g1 + g2 * g2


@numba.njit(cache=True, nogil=True)
def _seg_shape_direction(W: np.ndarray, p: int, h: np.ndarray, k: int, half: float, radius: float, cylinder: bool,
                         S: np.ndarray) -> bool:
    """The unit direction (base frame, into ``S[4]``) from the shape of :func:`_local_gap` (part ``p``'s
    half extents ``h[p]``) at the pose ``W[p]`` (4, 4) to the segment ``S[0]``-``S[1]`` (base frame), through
    the segment's point nearest the shape (a golden-section search on the squared distance, convex along the
    segment, and its two ends); False where that point is in the shape (no direction separates them)."""
    # The segment's ends in the shape's frame.
    a0 = W[p, 0, 0] * (S[0, 0] - W[p, 0, 3]) + W[p, 1, 0] * (S[0, 1] - W[p, 1, 3]) + W[p, 2, 0] * (S[0, 2] - W[p, 2, 3])
    a1 = W[p, 0, 1] * (S[0, 0] - W[p, 0, 3]) + W[p, 1, 1] * (S[0, 1] - W[p, 1, 3]) + W[p, 2, 1] * (S[0, 2] - W[p, 2, 3])
    a2 = W[p, 0, 2] * (S[0, 0] - W[p, 0, 3]) + W[p, 1, 2] * (S[0, 1] - W[p, 1, 3]) + W[p, 2, 2] * (S[0, 2] - W[p, 2, 3])
    b0 = W[p, 0, 0] * (S[1, 0] - W[p, 0, 3]) + W[p, 1, 0] * (S[1, 1] - W[p, 1, 3]) + W[p, 2, 0] * (S[1, 2] - W[p, 2, 3])
    b1 = W[p, 0, 1] * (S[1, 0] - W[p, 0, 3]) + W[p, 1, 1] * (S[1, 1] - W[p, 1, 3]) + W[p, 2, 1] * (S[1, 2] - W[p, 2, 3])
    b2 = W[p, 0, 2] * (S[1, 0] - W[p, 0, 3]) + W[p, 1, 2] * (S[1, 1] - W[p, 1, 3]) + W[p, 2, 2] * (S[1, 2] - W[p, 2, 3])
    h0, h1, h2 = h[p, 0], h[p, 1], h[p, 2]
    inv_phi = 0.6180339887498949
    lo, hi = 0.0, 1.0
    x1, x2 = hi - inv_phi, inv_phi
    f1 = _gap2_at(a0, a1, a2, b0, b1, b2, x1, h0, h1, h2, k, half, radius, cylinder)
    f2 = _gap2_at(a0, a1, a2, b0, b1, b2, x2, h0, h1, h2, k, half, radius, cylinder)
    for _ in range(_GOLDEN_STEPS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - inv_phi * (hi - lo)
            f1 = _gap2_at(a0, a1, a2, b0, b1, b2, x1, h0, h1, h2, k, half, radius, cylinder)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + inv_phi * (hi - lo)
            f2 = _gap2_at(a0, a1, a2, b0, b1, b2, x2, h0, h1, h2, k, half, radius, cylinder)
    s, best = (x1, f1) if f1 <= f2 else (x2, f2)
    for s_end in (0.0, 1.0):
        g = _gap2_at(a0, a1, a2, b0, b1, b2, s_end, h0, h1, h2, k, half, radius, cylinder)
        if g < best:
            s, best = s_end, g
    if best < 1e-24:
        return False
    g0, g1, g2 = _local_gap(a0, a1, a2, b0, b1, b2, s, h0, h1, h2, k, half, radius, cylinder)
    norm = math.sqrt(best)
    for j in range(3):
        S[4, j] = (W[p, j, 0] * g0 + W[p, j, 1] * g1 + W[p, j, 2] * g2) / norm
    return True


@numba.njit(cache=True, nogil=True)
def _extent(W: np.ndarray, p: int, k: int, half: float, radius: float, h: np.ndarray, kind: int,
            n0: float, n1: float, n2: float) -> float:
    """How far part ``p`` at the pose ``W[p]`` (4, 4) reaches from its centre along the unit direction n
    (m): a capsule's segment (half-length ``half`` along local axis ``k``) plus its radius, a cylinder's plus
    its end disc's, a box's half extents ``h[p]`` (3,) along its axes."""
    if kind == BOX:
        e = 0.0
        for i in range(3):
            e += h[p, i] * abs(n0 * W[p, 0, i] + n1 * W[p, 1, i] + n2 * W[p, 2, i])
        return e
    nu = abs(n0 * W[p, 0, k] + n1 * W[p, 1, k] + n2 * W[p, 2, k])
    # A cylinder's farthest point is on its end's rim, a capsule's on its end sphere.
    return half * nu + radius * (math.sqrt(max(0.0, 1.0 - nu * nu)) if kind == CYLINDER else 1.0)


@numba.njit(cache=True, nogil=True)
def _gap(a: int, b: int, W: np.ndarray, kind: np.ndarray, axis: np.ndarray, half: np.ndarray, radius: np.ndarray,
         h: np.ndarray, n0: float, n1: float, n2: float) -> float:
    """The gap (m) between parts ``a`` and ``b`` projected on the unit direction n (pointing from b to a): a
    lower bound of their distance for any n (the separating-plane argument)."""
    ca = n0 * W[a, 0, 3] + n1 * W[a, 1, 3] + n2 * W[a, 2, 3]
    cb = n0 * W[b, 0, 3] + n1 * W[b, 1, 3] + n2 * W[b, 2, 3]
    return (ca - _extent(W, a, axis[a], half[a], radius[a], h, kind[a], n0, n1, n2)
            - cb - _extent(W, b, axis[b], half[b], radius[b], h, kind[b], n0, n1, n2))


@numba.njit(cache=True, nogil=True)
def part_poses(q: np.ndarray, placements: np.ndarray, part_joint: np.ndarray, part_T: np.ndarray,
               F: np.ndarray, out: np.ndarray) -> None:
    """``out`` (P, 4, 4) := every part's pose in the base frame at joints ``q`` (6,) rad: its joint's frame
    (:func:`_joint_frames`, into ``F`` (6, 4, 4); joint 0 the base) times ``part_T`` (P, 4, 4)."""
    _joint_frames(q, placements, F)
    # :func:`_mul`'s arithmetic on the arrays' elements (views of them per part cost more than the product).
    for p in range(part_joint.shape[0]):
        j = part_joint[p] - 1
        if j < 0:
            for a in range(4):
                for b in range(4):
                    out[p, a, b] = part_T[p, a, b]
            continue
        for a in range(3):
            for b in range(4):
                v = F[j, a, 0] * part_T[p, 0, b] + F[j, a, 1] * part_T[p, 1, b] + F[j, a, 2] * part_T[p, 2, b]
                out[p, a, b] = v + F[j, a, 3] if b == 3 else v
        out[p, 3, 0], out[p, 3, 1], out[p, 3, 2], out[p, 3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, nogil=True)
def _segment_ends(W: np.ndarray, p: int, k: int, half: float, S: np.ndarray, row: int) -> None:
    """``S[row]``, ``S[row + 1]`` := the ends of the segment of half-length ``half`` along the local axis
    ``k`` of the pose ``W[p]`` (4, 4)."""
    for i in range(3):
        S[row, i] = W[p, i, 3] - half * W[p, i, k]
        S[row + 1, i] = W[p, i, 3] + half * W[p, i, k]


@numba.njit(cache=True, nogil=True)
def pair_lower_bound(a: int, b: int, W: np.ndarray, kind: np.ndarray, axis: np.ndarray, half: np.ndarray,
                     radius: np.ndarray, h: np.ndarray, S: np.ndarray) -> float:
    """A lower bound (m) on coal's distance between parts ``a`` and ``b`` at their poses ``W`` (P, 4, 4),
    base frame; ``S`` (8, 3) scratch.

    Each part lies inside the capsule of ``radius[p]`` around the segment of half-length ``half[p]`` along
    its local axis ``axis[p]`` (a capsule itself, a cylinder, a box's longest axis with its cross-section's
    half diagonal); a box is also itself (half extents ``h[p]`` (3,)); a half-space is everything below its
    local z = ``h[p, 2]``. Against a half-space: the height of the other part's lowest point. Otherwise the
    largest gap of the two parts' own shapes projected on a direction (:func:`_gap`): from the nearest
    points of the two capsules' segments, or of a box and the other part's segment (of two boxes, the
    thinner one's), or of a cylinder itself and the other part's segment; for two capsules, and as well
    for a cylinder, the segments' distance minus the radii. Less ``_LB_SLACK_M``; negative or -inf where
    the parts may touch."""
    ka, kb = kind[a], kind[b]
    if ka == HALFSPACE or kb == HALFSPACE:
        H, X = (a, b) if ka == HALFSPACE else (b, a)
        n0, n1, n2 = W[H, 0, 2], W[H, 1, 2], W[H, 2, 2]
        top = n0 * W[H, 0, 3] + n1 * W[H, 1, 3] + n2 * W[H, 2, 3] + h[H, 2]
        low = (n0 * W[X, 0, 3] + n1 * W[X, 1, 3] + n2 * W[X, 2, 3]
               - _extent(W, X, axis[X], half[X], radius[X], h, kind[X], n0, n1, n2))
        return low - top - _LB_SLACK_M
    if ka == BOX or kb == BOX:
        if ka == BOX and (kb != BOX or radius[a] >= radius[b]):
            Bx, X = a, b
        else:
            Bx, X = b, a
        _segment_ends(W, X, axis[X], half[X], S, 0)
        if not _seg_shape_direction(W, Bx, h, 0, 0.0, 0.0, False, S):
            return -np.inf
        return _gap(X, Bx, W, kind, axis, half, radius, h, S[4, 0], S[4, 1], S[4, 2]) - _LB_SLACK_M
    _segment_ends(W, a, axis[a], half[a], S, 0)
    _segment_ends(W, b, axis[b], half[b], S, 2)
    dist = _seg_seg(S)
    lb = dist - radius[a] - radius[b]
    if ka == CYLINDER or kb == CYLINDER:
        # The direction from the cylinder itself (its flat ends, its rim) to the other part's segment.
        Cy, X = (a, b) if ka == CYLINDER else (b, a)
        _segment_ends(W, X, axis[X], half[X], S, 0)
        if _seg_shape_direction(W, Cy, h, axis[Cy], half[Cy], radius[Cy], True, S):
            lb = max(lb, _gap(X, Cy, W, kind, axis, half, radius, h, S[4, 0], S[4, 1], S[4, 2]))
    return lb - _LB_SLACK_M


@numba.njit(cache=True, nogil=True)
def schedule_checks(Q: np.ndarray, Bt: np.ndarray, placements: np.ndarray, part_joint: np.ndarray,
                    part_T: np.ndarray, kind: np.ndarray, axis: np.ndarray, half: np.ndarray, radius: np.ndarray,
                    h: np.ndarray, pair_a: np.ndarray, pair_b: np.ndarray, pair_on: np.ndarray, pair_kind: np.ndarray,
                    g_ptr: np.ndarray, g_pairs: np.ndarray, clearance_m: float):
    """The configurations and pairs along the joint path through ``Q`` (N, 6) rad (straight between knots)
    at which the distance is to be known, by conservative advancement on lower bounds of it.

    Each group g of pairs (``g_pairs[g_ptr[g]:g_ptr[g + 1]]``, those with ``pair_on``) is looked at where
    its parts may have come ``max(clearance_m, gap)`` closer since it was last looked at, gap being its
    pairs' least :func:`pair_lower_bound` minus ``clearance_m``; ``Bt`` (G, N) m is how far the group's
    moving part may have moved against the other side from the first knot to each knot (nondecreasing).
    Groups due within the last fifth of their step are looked at together. Every group is looked at at the
    path's end too. As the bound is never above the distance, nothing comes within ``clearance_m``
    unseen between two looks, and the looks are at least as dense as the distances themselves would ask.

    Returns (``t`` (C,) the configurations as knot-index parameters: knot k + u is ``Q[k] + u (Q[k + 1] -
    Q[k])``; per record (R,): its configuration index, its pair and that pair's lower bound (m), the records
    of the cell's pairs first (``pair_kind`` 0), then the arm's own (1), each by their bound ascending; and
    how many of the cell's there are)."""
    N = Q.shape[0]
    G = g_ptr.shape[0] - 1
    P = part_joint.shape[0]
    cap = 256
    cfg_t = np.empty(cap)
    rcap = 1024
    rec_cfg = np.empty(rcap, dtype=np.int64)
    rec_pair = np.empty(rcap, dtype=np.int64)
    rec_lb = np.empty(rcap)
    F = np.empty((6, 4, 4))
    W = np.empty((P, 4, 4))
    S = np.empty((8, 3))
    q = np.empty(6)
    due = np.full(G, np.inf)
    last = np.zeros(G)
    active = np.zeros(G, dtype=np.bool_)
    for g in range(G):
        for m in range(g_ptr[g], g_ptr[g + 1]):
            if pair_on[g_pairs[m]]:
                active[g] = True
        if active[g]:
            due[g] = 0.0
    measured = active.copy()
    end_t = float(N - 1)
    n_cfg = 0
    n_rec = 0
    while True:
        t = np.inf
        for g in range(G):
            if active[g] and due[g] < t:
                t = due[g]
        at_end = not t <= end_t
        if at_end:
            # Every group once more at the path's end (where a plunge comes closest).
            t = end_t
        k = min(int(t), N - 2) if N > 1 else 0
        u = t - k
        for j in range(6):
            q[j] = Q[k, j] + u * (Q[k + 1, j] - Q[k, j]) if N > 1 else Q[0, j]
        part_poses(q, placements, part_joint, part_T, F, W)
        if n_cfg == cap:
            cap *= 2
            grown = np.empty(cap)
            grown[:n_cfg] = cfg_t[:n_cfg]
            cfg_t = grown
        cfg_t[n_cfg] = t
        for g in range(G):
            if at_end:
                if not measured[g]:
                    continue
            elif not active[g] or due[g] - t > 0.2 * (due[g] - last[g]):
                continue
            d = np.inf
            for m in range(g_ptr[g], g_ptr[g + 1]):
                p = g_pairs[m]
                if not pair_on[p]:
                    continue
                lb = pair_lower_bound(pair_a[p], pair_b[p], W, kind, axis, half, radius, h, S)
                if n_rec == rcap:
                    rcap *= 2
                    gc = np.empty(rcap, dtype=np.int64)
                    gp = np.empty(rcap, dtype=np.int64)
                    gl = np.empty(rcap)
                    gc[:n_rec] = rec_cfg[:n_rec]
                    gp[:n_rec] = rec_pair[:n_rec]
                    gl[:n_rec] = rec_lb[:n_rec]
                    rec_cfg, rec_pair, rec_lb = gc, gp, gl
                rec_cfg[n_rec] = n_cfg
                rec_pair[n_rec] = p
                rec_lb[n_rec] = lb
                n_rec += 1
                d = min(d, lb)
            if at_end:
                continue
            b_now = Bt[g, k] + u * (Bt[g, k + 1] - Bt[g, k]) if N > 1 else Bt[g, 0]
            target = b_now + max(clearance_m, d - clearance_m)
            last[g] = t
            if target >= Bt[g, N - 1]:
                due[g] = np.inf
                active[g] = False
            else:
                j = np.searchsorted(Bt[g], target, side="right") - 1
                due[g] = j + (target - Bt[g, j]) / (Bt[g, j + 1] - Bt[g, j])
        n_cfg += 1
        if at_end:
            break
    # The records of each kind (``pair_kind``: 0 the cell, 1 the arm's own), each kind by its bounds, nearest
    # first: the order coal is asked in.
    key = np.empty(n_rec)
    for r in range(n_rec):
        key[r] = rec_lb[r]
    order = np.argsort(key, kind="mergesort")
    sorted_cfg = np.empty(n_rec, dtype=np.int64)
    sorted_pair = np.empty(n_rec, dtype=np.int64)
    sorted_lb = np.empty(n_rec)
    n_cell = 0
    for r in range(n_rec):
        if pair_kind[rec_pair[r]] == 0:
            n_cell += 1
    at = np.array([0, n_cell])
    for r in order:
        kd = pair_kind[rec_pair[r]]
        sorted_cfg[at[kd]] = rec_cfg[r]
        sorted_pair[at[kd]] = rec_pair[r]
        sorted_lb[at[kd]] = rec_lb[r]
        at[kd] += 1
    return cfg_t[:n_cfg].copy(), sorted_cfg, sorted_pair, sorted_lb, n_cell



@numba.njit(cache=True, nogil=True)
def check_schedule(Q_knots: np.ndarray, F_knots: np.ndarray, T_flange: np.ndarray, piece_rad: float,
                   placements: np.ndarray, g_joint: np.ndarray, g_centre: np.ndarray, g_radius: np.ndarray,
                   g_mask: np.ndarray, g_lever: np.ndarray, flange_groups: np.ndarray, flange_arms: np.ndarray,
                   part_joint: np.ndarray, part_T: np.ndarray, kind: np.ndarray, axis: np.ndarray, half: np.ndarray,
                   radius: np.ndarray, h: np.ndarray, pair_a: np.ndarray, pair_b: np.ndarray, pair_on: np.ndarray,
                   pair_kind: np.ndarray, g_ptr: np.ndarray, g_pairs: np.ndarray, clearance_m: float):
    """:func:`move_bounds` of one move, then :func:`schedule_checks` along its joint path, in one call (the
    arguments are theirs). Returns (the joints (C, 6) rad and the fractions of the move (C,) at the
    configurations schedule_checks picked, then its results: their knot-index parameters (C,), and per
    record its configuration, its pair and its lower bound, and the number of the cell's records)."""
    Q, F, Bt = move_bounds(Q_knots, F_knots, T_flange, piece_rad, placements, g_joint, g_centre, g_radius, g_mask,
                           g_lever, flange_groups, flange_arms)
    cfg_t, rec_cfg, rec_pair, rec_lb, n_cell = schedule_checks(
        Q, Bt, placements, part_joint, part_T, kind, axis, half, radius, h, pair_a, pair_b, pair_on, pair_kind,
        g_ptr, g_pairs, clearance_m)
    # Each configuration's joints and fraction, as schedule_checks interpolates them between the knots.
    N = Q.shape[0]
    C = cfg_t.shape[0]
    Qc = np.empty((C, 6))
    Fc = np.empty(C)
    for c in range(C):
        t = cfg_t[c]
        k = min(int(t), N - 2) if N > 1 else 0
        u = t - k
        for j in range(6):
            Qc[c, j] = Q[k, j] + u * (Q[k + 1, j] - Q[k, j]) if N > 1 else Q[0, j]
        Fc[c] = F[k] + u * (F[k + 1] - F[k]) if N > 1 else F[0]
    return Qc, Fc, cfg_t, rec_cfg, rec_pair, rec_lb, n_cell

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
    signature_codes(q[None, :], d, a, alpha, np.zeros((1, 3), dtype=np.int64))
    nearest_turns(q[None, :], q, np.full(6, -2 * _TWO_PI), np.full(6, 2 * _TWO_PI), np.zeros((1, 6)),
                  np.zeros(1, dtype=np.bool_))
    u = np.linspace(0.0, 1.0, 3)
    u.flags.writeable = False  # as robot.moves hands its shared steps over
    joint_line_tcp_step(q, q, u, d, a, alpha, eye)
    one = np.ones(1, dtype=np.bool_)
    walk_steps(q[None, :], one, q, np.zeros(1), np.zeros(1, dtype=np.int64))
    path_changes(q[None, :], one, one, np.zeros(1), q, d, a, alpha, 0.1, np.zeros((1, 3), dtype=np.int64),
                 np.zeros((1, 3), dtype=np.int64), np.zeros(1, dtype=np.bool_), np.zeros(3, dtype=np.int64))
    path_bounds(np.vstack((q, q)), np.ascontiguousarray(np.tile(eye, (6, 1, 1))), np.array([6]), np.zeros((1, 3)),
                np.zeros(1), np.ones((1, 6), dtype=np.bool_), np.ones((1, 6)))
    # Three parts on joint 6 (a segment, a box, a half-space) and their three pairs, in one group.
    kind = np.array([CYLINDER, BOX, HALFSPACE])
    schedule_checks(np.vstack((q, q)), np.zeros((1, 2)), np.ascontiguousarray(np.tile(eye, (6, 1, 1))),
                    np.array([6, 0, 0]), np.ascontiguousarray(np.tile(eye, (3, 1, 1))), kind, np.array([2, 0, 2]),
                    np.full(3, 0.1), np.full(3, 0.01), np.full((3, 3), 0.1), np.array([0, 0, 1]), np.array([1, 2, 2]),
                    np.ones(3, dtype=np.bool_), np.array([0, 1, 1]), np.array([0, 3]), np.array([0, 1, 2]), 0.01)
    move_fractions(np.ones(2), np.array([1, 2]), 2.0, np.zeros(4))
    for T_flange in (np.zeros((0, 4, 4)), np.ascontiguousarray(np.tile(eye, (2, 1, 1)))):
        check_schedule(np.vstack((q, q + 0.1)), np.array([0.0, 1.0]), T_flange, 0.05,
                       np.ascontiguousarray(np.tile(eye, (6, 1, 1))), np.array([6]), np.zeros((1, 3)), np.zeros(1),
                       np.ones((1, 6), dtype=np.bool_), np.ones((1, 6)), np.array([0]), np.ones(1),
                       np.array([6, 0, 0]), np.ascontiguousarray(np.tile(eye, (3, 1, 1))), kind, np.array([2, 0, 2]),
                       np.full(3, 0.1), np.full(3, 0.01), np.full((3, 3), 0.1), np.array([0, 0, 1]),
                       np.array([1, 2, 2]), np.ones(3, dtype=np.bool_), np.array([0, 1, 1]), np.array([0, 3]),
                       np.array([0, 1, 2]), 0.01)
        move_bounds(np.vstack((q, q + 0.1)), np.array([0.0, 1.0]), T_flange, 0.05,
                    np.ascontiguousarray(np.tile(eye, (6, 1, 1))), np.array([6]), np.zeros((1, 3)), np.zeros(1),
                    np.ones((1, 6), dtype=np.bool_), np.ones((1, 6)), np.array([0]), np.ones(1))
    _warm = True
