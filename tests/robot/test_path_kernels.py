"""The compiled glue of the checks gives exactly what its numpy formulas give: the walk's joint steps, the
configuration changes along a path, a move's fractions along its length, the collision schedule of a
move in one call against its two kernels called one after the other, the TCP's largest step along a joint
move, and the lower bounds' search along a segment against the scratch-array search it replaced."""

import math

import numpy as np
import pytest

from deftrack.core.transforms import make_transform, rotvec_to_matrix
from robot import ik_kernels
from robot.collision import _PIECE_RAD
from robot.config import RobotConfig, SafetyConfig
from robot.kinematics import URKinematics
from robot.moves import linear_move_knots
from robot.safety import cell_collision

Q_START = np.array(RobotConfig().sim_start_joints)


@pytest.fixture(scope="module")
def kin():
    return URKinematics("ur5e", RobotConfig().T_flange_tcp)


def _random_path(rng, n):
    Q = Q_START + rng.uniform(-3.5, 3.5, (n, 6))
    solved = rng.random(n) < 0.8
    Q[~solved] = np.nan
    return Q, solved


def test_walk_steps_are_numpys_steps():
    """Step and stepping joint from the last solved sample before (the start for the first), 0 where not
    solved: identical to the numpy formula on 300 random paths, with ties and a start holding NaN."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for trial in range(300):
        n = int(rng.integers(1, 40))
        Q, solved = _random_path(rng, n)
        if trial % 7 == 0:
            Q[solved] = np.round(Q[solved], 1)  # equal joint steps: the first of equals
        q_from = Q_START + rng.uniform(-1, 1, 6)
        if trial % 11 == 0:
            q_from[int(rng.integers(6))] = np.nan
        last = np.maximum.accumulate(np.where(solved, np.arange(n), -1))
        before = np.concatenate([[-1], last[:-1]])
        dq = np.where(solved[:, None], np.abs(Q - np.vstack([Q, q_from[None, :]])[before]), 0.0)
        step, joint = np.empty(n), np.empty(n, dtype=np.int64)
        ik_kernels.walk_steps(Q, solved, q_from, step, joint)
        assert np.array_equal(step, dq.max(axis=1), equal_nan=True)
        assert np.array_equal(joint, dq.argmax(axis=1))
        ok = np.isfinite(step)
        worst = max(worst, float(np.abs(step[ok] - dq.max(axis=1)[ok]).max(initial=0.0)))
    assert worst == 0.0


def test_path_changes_are_numpys_changes(kin):
    """The configuration before and at each solved sample, the samples to report, the largest step on the
    lines and the last configuration: identical to the numpy formula on 300 random paths."""
    rng = np.random.default_rng(6)
    limit = 0.3
    for _ in range(300):
        n = int(rng.integers(0, 30))
        Q, solved = _random_path(rng, n)
        line = rng.random(n) < 0.7
        step = np.where(solved, rng.uniform(0, 0.6, n), 0.0)
        q_now = Q_START + rng.uniform(-2, 2, 6)
        idx = np.flatnonzero(solved)
        codes = kin.signature_codes(np.vstack([q_now[None, :], Q[idx]]))
        changed = np.zeros(n, dtype=bool)
        changed[idx] = (codes[1:] != codes[:-1]).any(axis=1)
        on_line = solved & line
        before, after = np.zeros((n, 3), dtype=int), np.zeros((n, 3), dtype=int)
        before[idx], after[idx] = codes[:-1], codes[1:]
        largest, b, a, flagged, sig_last = kin.path_changes(Q, solved, line, step, q_now, limit)
        assert largest == (float(step[on_line].max()) if on_line.any() else 0.0)
        assert np.array_equal(b, before) and np.array_equal(a, after)
        assert np.array_equal(flagged, ~solved | (on_line & (changed | (step > limit))))
        assert np.array_equal(sig_last, codes[-1])


def test_move_fractions_are_numpys_fractions():
    """Each sample's fraction of the move by TCP distance: bit-identical to the numpy formula (one line; several
    lines; a move of no length) on 300 random moves."""
    rng = np.random.default_rng(8)
    for trial in range(300):
        n_lines = 1 if trial % 3 == 0 else int(rng.integers(1, 60))
        counts = rng.integers(1, 9, n_lines)
        seg_len = rng.uniform(0, 0.02, n_lines) * (trial % 10 != 0)
        length = float(seg_len.sum())
        if length > 0 and n_lines == 1:
            n = int(counts[0])
            expected = np.concatenate([[0.0], seg_len[0] * np.arange(1, n + 1) / n / length])
        elif length > 0:
            line = np.repeat(np.arange(len(counts)), counts)
            k = np.arange(len(line)) - np.repeat(np.cumsum(counts) - counts, counts) + 1
            done = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
            expected = np.concatenate([[0.0], (done[line] + seg_len[line] * k / counts[line]) / length])
        else:
            expected = np.concatenate([[0.0], np.ones(int(counts.sum()))])
        out = np.empty(1 + int(counts.sum()))
        ik_kernels.move_fractions(seg_len, counts.astype(np.int64), length, out)
        assert np.array_equal(out, expected)


def test_check_schedule_is_move_bounds_then_schedule_checks(kin):
    """One call for a move's bounds and its schedule gives exactly what the two kernels give one after the
    other (and the configurations' joints and fractions exactly as numpy interpolates them), for a joint
    move and a linear one, with and without the tool tip's pairs."""
    safety = SafetyConfig()
    placeholder = (np.array([0.40, -0.05, 0.0]), np.array([0.50, 0.05, 0.04]))
    cc = cell_collision(kin, safety, object_box_m=placeholder)
    T1 = kin.fk_tcp(Q_START)
    T1[:3, 3] += [0.04, -0.03, -0.08]
    knots, fracs = linear_move_knots(kin, Q_START, T1, 0.004)
    flange = np.ascontiguousarray(kin.fk_batch(knots) @ kin.T_tcp_flange)
    moves = [(np.array([Q_START, Q_START + [0.9, -0.3, 0.4, 0.2, -0.5, 1.1]]), np.array([0.0, 1.0]),
              np.zeros((0, 4, 4))), (knots, fracs, flange)]
    bounds = (cc._placements, cc._g_joint, cc._g_centre, cc._g_radius, cc._g_mask, cc._group_lever,
              cc._flange_groups, cc._flange_arms)
    for Qk, Fk, Tf in moves:
        for cutting in (False, True):
            shapes = (cc._p_joint, cc._p_T, cc._p_kind, cc._p_axis, cc._p_half, cc._p_radius, cc._p_h, cc._pair_a,
                      cc._pair_b, cc._pair_on[cutting], cc._own_i, cc._g_ptr, cc._g_pairs, safety.min_clearance_m)
            Q, F, Bt = ik_kernels.move_bounds(Qk, Fk, Tf, _PIECE_RAD, *bounds)
            schedule = ik_kernels.schedule_checks(Q, Bt, cc._placements, *shapes)
            # Each configuration's joints and fraction as numpy interpolates them between the knots.
            Qc, Fc = [], []
            for t in schedule[0].tolist():
                k = min(int(t), len(Q) - 2)
                u = t - k
                Qc.append(Q[k] + u * (Q[k + 1] - Q[k]))
                Fc.append(F[k] + u * (F[k + 1] - F[k]))
            expected = (np.array(Qc), np.array(Fc), *schedule)
            got = ik_kernels.check_schedule(Qk, Fk, Tf, _PIECE_RAD, *bounds, *shapes)
            assert len(got) == len(expected) == 7 and len(got[0]) > 2
            for x, y in zip(got, expected, strict=True):
                assert np.array_equal(x, y)


def test_joint_line_tcp_step_is_numpys_step(kin):
    """The largest TCP distance between consecutive samples of a straight joint path: bit-identical to
    numpy's norm of the differences of the batched FK's positions, on 200 random joint moves."""
    rng = np.random.default_rng(9)
    u = np.linspace(0.0, 1.0, 65)
    for _ in range(200):
        q0 = Q_START + rng.uniform(-3, 3, 6)
        dq = rng.uniform(-3, 3, 6) * rng.uniform(0, 1)
        P = kin.fk_batch(q0[None, :] + u[:, None] * dq[None, :])[:, :3, 3]
        assert kin.joint_line_tcp_step(q0, dq, u) == float(np.linalg.norm(np.diff(P, axis=0), axis=1).max())


def _direction_on_scratch(W, p, h, k, half, radius, cylinder, S):
    """The search of robot.ik_kernels._seg_shape_direction written on the scratch rows S[5..7] as it was
    before it went to scalars (plain Python, the same IEEE operations in the same order)."""
    def local_gap():
        if not cylinder:
            for i in range(3):
                S[5, i] = S[5, i] - min(h[p, i], max(-h[p, i], S[5, i]))
            return
        i, j = (k + 1) % 3, (k + 2) % 3
        S[5, k] = S[5, k] - min(half, max(-half, S[5, k]))
        rho = math.sqrt(S[5, i] * S[5, i] + S[5, j] * S[5, j])
        scale = max(0.0, rho - radius) / rho if rho > 0.0 else 0.0
        S[5, i] *= scale
        S[5, j] *= scale

    def gap2(s):
        for i in range(3):
            S[5, i] = S[6, i] + s * (S[7, i] - S[6, i])
        local_gap()
        return S[5, 0] * S[5, 0] + S[5, 1] * S[5, 1] + S[5, 2] * S[5, 2]

    for i in range(3):
        S[6, i] = (W[p, 0, i] * (S[0, 0] - W[p, 0, 3]) + W[p, 1, i] * (S[0, 1] - W[p, 1, 3])
                   + W[p, 2, i] * (S[0, 2] - W[p, 2, 3]))
        S[7, i] = (W[p, 0, i] * (S[1, 0] - W[p, 0, 3]) + W[p, 1, i] * (S[1, 1] - W[p, 1, 3])
                   + W[p, 2, i] * (S[1, 2] - W[p, 2, 3]))
    inv_phi = 0.6180339887498949
    lo, hi = 0.0, 1.0
    x1, x2 = hi - inv_phi, inv_phi
    f1, f2 = gap2(x1), gap2(x2)
    for _ in range(ik_kernels._GOLDEN_STEPS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - inv_phi * (hi - lo)
            f1 = gap2(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + inv_phi * (hi - lo)
            f2 = gap2(x2)
    s, best = (x1, f1) if f1 <= f2 else (x2, f2)
    for s_end in (0.0, 1.0):
        g = gap2(s_end)
        if g < best:
            s, best = s_end, g
    if best < 1e-24:
        return False
    gap2(s)
    norm = math.sqrt(best)
    for j in range(3):
        S[4, j] = (W[p, j, 0] * S[5, 0] + W[p, j, 1] * S[5, 1] + W[p, j, 2] * S[5, 2]) / norm
    return True


def test_segment_shape_direction_is_the_scratch_search():
    """The lower bounds' direction from a box or a cylinder (each axis) to a segment: bit-identical to the
    search on scratch rows it replaces, on 600 random poses and segments (some touching the shape)."""
    rng = np.random.default_rng(10)
    worst = 0.0
    for trial in range(600):
        W = np.ascontiguousarray([make_transform(rotvec_to_matrix(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3))])
        h = rng.uniform(0.01, 0.2, (1, 3))
        k, cylinder = trial % 3, trial % 2 == 1
        half, radius = float(rng.uniform(0.01, 0.2)), float(rng.uniform(0.01, 0.1))
        S_new, S_old = np.zeros((8, 3)), np.zeros((8, 3))
        S_new[:2] = S_old[:2] = rng.uniform(-0.4, 0.4, (2, 3))
        got = ik_kernels._seg_shape_direction(W, 0, h, k, half, radius, cylinder, S_new)
        expected = _direction_on_scratch(W, 0, h, k, half, radius, cylinder, S_old)
        assert got == expected
        if got:
            assert np.array_equal(S_new[4], S_old[4])
            worst = max(worst, float(np.abs(S_new[4] - S_old[4]).max()))
    assert worst == 0.0
