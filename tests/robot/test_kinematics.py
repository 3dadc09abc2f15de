"""FK/IK round trips, all closed-form solutions, joint limits, configuration signatures, Jacobian."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deftrack.core.transforms import make_transform, pose_vector_to_matrix, rotvec_to_matrix
from robot.config import UR_MODELS
from robot.kinematics import URKinematics

T_FLANGE_TCP = pose_vector_to_matrix([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])


def _wrapped_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.remainder(np.asarray(a) - np.asarray(b) + np.pi, 2 * np.pi) - np.pi)


@pytest.mark.parametrize("name", UR_MODELS)
def test_ik_all_solutions_reproduce_the_pose_and_include_the_source(name: str) -> None:
    kin = URKinematics(name, T_FLANGE_TCP)
    rng = np.random.default_rng(3)
    n_eight = 0
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = kin.fk_tcp(q)
        sols = kin.ik_all(T)
        assert 1 <= len(sols) <= 8
        n_eight += len(sols) == 8
        for s in sols:
            dp, dr = kin.pose_error(s, T)
            assert dp < 1e-9 and dr < 1e-9
            assert np.all(np.abs(s) <= np.pi + 1e-12)
        # Distinct solutions, one of them the joints we started from.
        assert min(float(_wrapped_diff(s, q).max()) for s in sols) < 1e-8
        for i in range(len(sols)):
            for j in range(i):
                assert _wrapped_diff(sols[i], sols[j]).max() > 1e-6
    # Random joints away from the reach limit mostly have all 8 solutions.
    assert n_eight >= 60


def test_generic_pose_has_eight_solutions_with_eight_signatures() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    T = make_transform(rotvec_to_matrix([math.pi, 0, 0]), [0.45, 0.1, 0.3])
    sols = kin.ik_all(T)
    assert len(sols) == 8
    sigs = {kin.signature(q) for q in sols}
    assert len(sigs) == 8


def test_ik_picks_the_solution_nearest_the_seed_and_keeps_turns() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.uniform(-1.9 * np.pi, 1.9 * np.pi, 6)
        T = kin.fk_tcp(q)
        q_seed = q + rng.normal(0.0, 0.02, 6)
        got = kin.ik(T, q_seed)
        assert got is not None
        # Not only the same pose but the same joint values, including the 2 pi turn of each joint.
        np.testing.assert_allclose(got, q, atol=1e-8)


def test_ik_unreachable_pose_is_none() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    T = make_transform(np.eye(3), [1.5, 0.0, 0.3])
    assert kin.ik_all(T) == []
    assert kin.ik(T, np.zeros(6)) is None


def test_ik_respects_joint_limits() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    q = np.array([0.3, -1.2, 1.4, -1.7, -1.57, 0.2])
    T = kin.fk_tcp(q)
    # This pose needs q1 = 0.3 or -2.43 (+- 2 pi): allow only the second branch.
    kin.q_min = np.array([-2.6, -2 * np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi])
    kin.q_max = np.array([0.1, 2 * np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    got = kin.ik(T, q)
    assert got is not None and kin.within_limits(got)
    assert got[0] == pytest.approx(-2.43, abs=0.01)
    assert kin.pose_error(got, T)[0] < 1e-9
    # Nothing left when q1 is held in [-0.1, 0.1].
    kin.q_min[0] = -0.1
    assert kin.ik(T, q) is None
    assert not kin.within_limits(q)


def test_within_limits_at_the_edges() -> None:
    kin = URKinematics("ur10e")
    assert kin.within_limits(np.full(6, 2 * np.pi))
    assert not kin.within_limits(np.array([0, 0, 0, 0, 0, 2 * np.pi + 1e-6]))
    assert not kin.within_limits(np.full(6, 6.0), margin_rad=0.5)


def test_fk_tcp_adds_the_offset_along_flange_z() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    q = np.array([0.1, -1.0, 1.2, -1.8, -1.57, 0.4])
    T_f = kin.fk(q)
    T_t = kin.fk_tcp(q)
    np.testing.assert_allclose(T_t[:3, 3], T_f[:3, 3] + 0.15 * T_f[:3, 2], atol=1e-12)
    np.testing.assert_allclose(T_t[:3, :3], T_f[:3, :3], atol=1e-12)


def test_jacobian_matches_finite_differences() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    q = np.array([0.2, -1.1, 1.3, -1.6, -1.4, 0.3])
    J = kin.jacobian(q)
    h = 1e-6
    T0 = kin.fk_tcp(q)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        T1 = kin.fk_tcp(q + dq)
        v = (T1[:3, 3] - T0[:3, 3]) / h
        W = (T1[:3, :3] @ T0[:3, :3].T - np.eye(3)) / h
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(J[:3, j], v, atol=1e-5)
        np.testing.assert_allclose(J[3:, j], w, atol=1e-5)


def test_signature_changes_only_through_a_flip() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    q = np.array([0.2, -1.1, 1.3, -1.6, -1.4, 0.3])
    s0 = kin.signature(q)
    assert kin.signature(q + 0.05) == s0
    q_flip = q.copy()
    q_flip[4] = -q_flip[4]
    assert kin.signature(q_flip).wrist == -s0.wrist
    q_elbow = q.copy()
    q_elbow[2] = -q_elbow[2]
    assert kin.signature(q_elbow).elbow == -s0.elbow


def test_signature_codes_match_the_wrist_centre_by_pinocchio_fk() -> None:
    """The compiled signs against the definition on Pinocchio's flange pose, over random joints; the one
    sample it may disagree on would sit within rounding of the shoulder's boundary, which these do not."""
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    rng = np.random.default_rng(3)
    Q = rng.uniform(-2 * np.pi, 2 * np.pi, (400, 6))
    got = kin.signature_codes(Q)
    for q, code in zip(Q, got, strict=True):
        T = kin.fk(q)
        p05 = T[:3, 3] - kin.ur.d_m[5] * T[:3, 2]
        w = math.remainder(q[0] - math.atan2(p05[1], p05[0]) - math.pi / 2, 2 * math.pi)
        assert abs(w) > 1e-9
        want = [1 if w >= 0 else -1, 1 if math.sin(q[2]) >= 0 else -1, 1 if math.sin(q[4]) >= 0 else -1]
        assert code.tolist() == want
    assert [kin.signature(q) for q in Q[:5]] == kin.signatures(Q[:5])


def test_nearest_turns_pick_the_nearest_turn_inside_the_limits() -> None:
    """Every joint against a search over five turns either way: the same turn (to 1e-12 rad, the rounding
    of adding whole turns in a different order), and no answer exactly where a joint has none inside."""
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    rng = np.random.default_rng(4)
    Q = rng.uniform(-np.pi, np.pi, (300, 6))
    seeds = rng.uniform(-2.5 * np.pi, 2.5 * np.pi, (300, 6))
    kin.q_min[0], kin.q_max[0] = -1.0, 1.0  # a joint with less than a turn of range: some rows have none
    for q, seed in zip(Q, seeds, strict=True):
        out, ok = kin.nearest_turns(q[None, :], seed)
        want = []
        for j in range(6):
            inside = [v for v in (q[j] + 2 * np.pi * n for n in range(-5, 6)) if kin.q_min[j] <= v <= kin.q_max[j]]
            want.append(min(inside, key=lambda v, j=j: abs(v - seed[j])) if inside else None)
        assert bool(ok[0]) == all(v is not None for v in want)
        if ok[0]:
            assert np.abs(out[0] - np.array(want)).max() <= 1e-12


def test_ik_near_tracks_small_moves_and_refuses_big_ones() -> None:
    kin = URKinematics("ur5e", T_FLANGE_TCP)
    q = np.array([0.2, -1.1, 1.3, -1.6, -1.4, 0.3])
    T = kin.fk_tcp(q)
    T_moved = T.copy()
    T_moved[:3, 3] += [0.001, -0.0005, 0.0002]
    q1 = kin.ik_near(T_moved, q)
    assert q1 is not None
    assert kin.pose_error(q1, T_moved)[0] < 1e-9
    assert kin.ik_near(T, q + 1.0, max_step_rad=0.5) is None


def test_bad_tcp_transform_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="T_flange_tcp"):
        URKinematics("ur5e", np.eye(3))
