"""Trajectory geometry against known surfaces: a flat top, a tilted plane, a cylinder."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deftrack.core.transforms import make_transform, pose_vector_to_matrix, rotvec_to_matrix, transform_error
from robot.config import TrajectoryConfig
from robot.motion import interpolate_pose, sample_line
from robot.trajectory import _SMOOTH_HALF_WIDTH, TrajectoryError, _tool_frames, build_trajectory, resample_path


def _flat_line(n: int = 7, z: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """A straight line 0.1 m long along base y on a flat top at height z, normals up."""
    P = np.column_stack([np.full(n, 0.45), np.linspace(-0.05, 0.05, n), np.full(n, z)])
    return P, np.tile([0.0, 0.0, 1.0], (n, 1))


def test_resampling_spacing_is_equal_and_at_most_the_configured_step() -> None:
    rng = np.random.default_rng(2)
    P = np.cumsum(rng.uniform(0.0, 0.02, (12, 3)), axis=0)
    N = np.tile([0.0, 0.0, 1.0], (12, 1))
    Pr, Nr = resample_path(P, N, 0.004)
    steps = np.linalg.norm(np.diff(Pr, axis=0), axis=1)
    length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    # Equal steps along a polyline are chords; they can only be shorter than the arc step.
    assert steps.max() <= 0.004 + 1e-12
    assert len(Pr) == math.ceil(length / 0.004) + 1
    np.testing.assert_allclose(Pr[0], P[0])
    np.testing.assert_allclose(Pr[-1], P[-1])
    np.testing.assert_allclose(np.linalg.norm(Nr, axis=1), 1.0)


def test_flat_cut_geometry() -> None:
    P, N = _flat_line()
    cfg = TrajectoryConfig(spacing_m=0.005, approach_height_m=0.05, cut_depth_m=0.01)
    traj = build_trajectory(P, N, cfg)
    names = traj.names
    assert names[0] == "approach" and names[1] == "start" and names[-2] == "end" and names[-1] == "retreat"
    assert set(names[2:-2]) == {"path"}
    assert len(traj.path_surface_m) == 21  # 0.1 m at 5 mm
    steps = np.linalg.norm(np.diff(traj.path_surface_m, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.005, atol=1e-12)
    approach, start, end, retreat = traj.poses[0][1], traj.poses[1][1], traj.poses[-2][1], traj.poses[-1][1]
    np.testing.assert_allclose(approach[:3, 3], [0.45, -0.05, 0.09], atol=1e-12)
    np.testing.assert_allclose(start[:3, 3], [0.45, -0.05, 0.03], atol=1e-12)
    np.testing.assert_allclose(end[:3, 3], [0.45, 0.05, 0.03], atol=1e-12)
    np.testing.assert_allclose(retreat[:3, 3], [0.45, 0.05, 0.09], atol=1e-12)
    assert all(np.all(np.isfinite(T)) for _, T in traj.poses)
    for _, T in traj.poses:
        np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # into the object
        np.testing.assert_allclose(T[:3, 0], [0, 1, 0], atol=1e-12)  # along the cut
        np.testing.assert_allclose(np.cross(T[:3, 2], T[:3, 0]), T[:3, 1], atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_a_cut_deeper_than_the_cap_is_refused_and_mark_runs_on_the_surface() -> None:
    # Refused, not clamped: a depth the user asked for and silently did not get is a surprise at the cell.
    with pytest.raises(ValueError, match=r"cut_depth_m 0.05 m is deeper than max_cut_depth_m 0.02 m"):
        TrajectoryConfig(cut_depth_m=0.05, max_cut_depth_m=0.02)
    P, N = _flat_line()
    deep = build_trajectory(P, N, TrajectoryConfig(cut_depth_m=0.02, max_cut_depth_m=0.02))
    assert deep.depth_m == pytest.approx(0.02)
    np.testing.assert_allclose(deep.positions_m[1:-1, 2], 0.04 - 0.02, atol=1e-12)
    mark = build_trajectory(P, N, TrajectoryConfig(cut_depth_m=0.02), task="mark")
    assert mark.task == "mark" and mark.depth_m == 0.0
    np.testing.assert_allclose(mark.positions_m[1:-1, 2], 0.04, atol=1e-12)


def test_tilted_plane_normals_and_base_axis_option() -> None:
    # Plane tilted 30 deg about base x: normal (0, -sin, cos); path along base x on it.
    a = math.radians(30)
    n = np.array([0.0, -math.sin(a), math.cos(a)])
    P = np.column_stack([np.linspace(0.4, 0.5, 5), np.zeros(5), np.full(5, 0.05)])
    traj = build_trajectory(P, np.tile(n, (5, 1)), TrajectoryConfig(tool_x="base_y", cut_depth_m=0.01))
    for _, T in traj.poses:
        np.testing.assert_allclose(T[:3, 2], -n, atol=1e-12)
        # base y projected orthogonal to z
        y_proj = np.array([0, 1, 0]) - np.dot([0, 1, 0], -n) * -n
        np.testing.assert_allclose(T[:3, 0], y_proj / np.linalg.norm(y_proj), atol=1e-12)
    np.testing.assert_allclose(traj.poses[0][1][:3, 3], P[0] + 0.05 * n, atol=1e-12)
    np.testing.assert_allclose(traj.poses[1][1][:3, 3], P[0] - 0.01 * n, atol=1e-12)


def test_curved_surface_normals_are_smoothed_and_x_follows_the_arc() -> None:
    # A half-circle arc over a horizontal cylinder (axis along base y, radius 0.05 m, top at z 0.1).
    rng = np.random.default_rng(4)
    th = np.linspace(-0.8, 0.8, 60)
    P = np.column_stack([0.45 + 0.05 * np.sin(th), np.zeros_like(th), 0.05 + 0.05 * np.cos(th)])
    N_true = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
    N_noisy = N_true + rng.normal(0.0, 0.05, N_true.shape)
    traj = build_trajectory(P, N_noisy, TrajectoryConfig(spacing_m=0.004, cut_depth_m=0.005))
    path_T = [T for name, T in traj.poses if name in ("start", "path", "end")]
    errs_deg = []
    for T, p in zip(path_T, traj.path_surface_m, strict=True):
        radial = (p - [0.45, 0.0, 0.05]) / np.linalg.norm(p - [0.45, 0.0, 0.05])
        errs_deg.append(math.degrees(math.acos(np.clip(np.dot(T[:3, 2], -radial), -1, 1))))
        tangent = np.cross([0, 1, 0], radial)  # direction of increasing theta
        assert np.dot(T[:3, 0], tangent) > 0.99
        assert abs(np.dot(T[:3, 0], T[:3, 2])) < 1e-12
    # The raw normals are off by 3.3 deg (median) and up to 9.1 deg; the smoothed tool axis by at most half.
    assert np.median(errs_deg) < 1.7
    assert max(errs_deg) < 3.0


def test_pose_vectors_and_segments() -> None:
    P, N = _flat_line()
    cfg = TrajectoryConfig(cut_speed_mps=0.02, approach_speed_mps=0.1, accel_mps2=0.4, blend_radius_m=0.001)
    traj = build_trajectory(P, N, cfg)
    vecs = traj.pose_vectors()
    assert [v["name"] for v in vecs] == traj.names
    for v, (_, T) in zip(vecs, traj.poses, strict=True):
        np.testing.assert_allclose(pose_vector_to_matrix(v["pose"]), T, atol=1e-9)
    segs = traj.segments()
    assert [s.name for s in segs] == ["approach", "plunge", "cut", "retreat"]
    assert [s.speed_mps for s in segs] == [0.1, 0.02, 0.02, 0.1]
    assert segs[2].blend_m == pytest.approx(0.001)
    assert len(segs[2].waypoints) == len(traj.poses) - 3
    np.testing.assert_allclose(segs[2].waypoints[-1], traj.poses[-2][1])
    # A blend larger than half the spacing would be refused by the controller: capped.
    wide = build_trajectory(P, N, TrajectoryConfig(spacing_m=0.002, blend_radius_m=0.005))
    assert wide.segments()[2].blend_m == pytest.approx(0.45 * 0.002)


@pytest.mark.parametrize(
    ("path", "normals", "match"),
    [
        (np.zeros((3, 2)), np.zeros((3, 3)), r"path: expected shape \(N, 3\)"),
        (np.zeros((1, 3)), np.ones((1, 3)), "at least 2 points"),
        (np.zeros((3, 3)), np.ones((3, 3)), "at least 2 distinct points"),
        (np.eye(3), np.ones((2, 3)), "one per path point"),
        (np.eye(3), np.zeros((3, 3)), "normals: vector 0 has zero length"),
        (np.array([[0, 0, 0], [0, 0, 0.1]]), np.tile([0, 0, 1.0], (2, 1)), "parallel to the surface normal"),
    ],
)
def test_bad_input_is_a_clear_error(path, normals, match) -> None:
    with pytest.raises(TrajectoryError, match=match):
        build_trajectory(path, normals, TrajectoryConfig())


def test_unknown_task_is_refused() -> None:
    P, N = _flat_line()
    with pytest.raises(TrajectoryError, match="task must be"):
        build_trajectory(P, N, TrajectoryConfig(), task="drill")


def test_linear_move_samples() -> None:
    T0 = make_transform(np.eye(3), [0.4, 0.0, 0.2])
    T1 = make_transform(rotvec_to_matrix([0.0, 0.0, 0.6]), [0.4, 0.1, 0.2])
    mid = interpolate_pose(T0, T1, 0.5)
    np.testing.assert_allclose(mid[:3, 3], [0.4, 0.05, 0.2])
    np.testing.assert_allclose(mid[:3, :3], rotvec_to_matrix([0.0, 0.0, 0.3]), atol=1e-12)
    samples = sample_line(T0, T1, step_m=0.004)
    assert len(samples) == 25
    np.testing.assert_allclose([d for d, _ in samples], np.arange(1, 26) * 0.004, atol=1e-12)
    assert transform_error(samples[-1][1], T1) == pytest.approx((0.0, 0.0), abs=1e-9)
    # A pure rotation is sampled by angle.
    assert len(sample_line(T0, make_transform(rotvec_to_matrix([0.5, 0, 0]), T0[:3, 3]), 0.004, 0.05)) == 10


def _noisy_arc(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    P = np.column_stack([0.4 + 0.1 * t + 0.002 * rng.standard_normal(n), 0.05 * np.sin(3 * t),
                         0.04 + 0.01 * t**2])
    N = np.column_stack([0.1 * rng.standard_normal(n), 0.1 * rng.standard_normal(n), np.ones(n)])
    return P, N


def test_tool_frames_are_the_gradient_and_cross_product_of_numpy_exactly() -> None:
    # The tool's x from the smoothed path direction and y = z x x are written out for speed; they must be
    # numpy's np.gradient / moving average / np.cross to the bit, on paths of every length down to two points.
    worst = 0.0
    for n, seed in [(2, 1), (3, 2), (5, 3), (40, 4), (181, 5)]:
        P, N = _noisy_arc(n, seed)
        N = N / np.linalg.norm(N, axis=1)[:, None]
        frames = _tool_frames(P, N, "path")
        D = np.gradient(P, axis=0)
        if len(D) >= 3:
            k = np.arange(len(D))
            band = (np.abs(k[:, None] - k[None, :]) <= _SMOOTH_HALF_WIDTH).astype(float)
            D = (band @ D) / band.sum(axis=1)[:, None]
        Z = -N
        X = D - np.einsum("ij,ij->i", D, Z)[:, None] * Z
        X = X / np.linalg.norm(X, axis=1)[:, None]
        expected = np.stack([X, np.cross(Z, X), Z], axis=2)
        worst = max(worst, float(np.abs(frames - expected).max()))
    assert worst == 0.0


def test_matrix_array_follows_the_poses() -> None:
    P, N = _noisy_arc(60, 6)
    traj = build_trajectory(P, N, TrajectoryConfig())
    stacked = np.array(traj.matrices)
    assert np.array_equal(traj.matrix_array(), stacked)
    assert np.array_equal(traj.positions_m, stacked[:, :3, 3])
    # A pose replaced by another array: the array is stacked anew from the poses as they are now.
    T = traj.poses[3][1].copy()
    T[:3, 3] += [0.01, 0.0, 0.0]
    traj.poses[3] = (traj.poses[3][0], T)
    assert np.array_equal(traj.matrix_array()[3], T)
    assert np.array_equal(traj.positions_m[3], T[:3, 3])
    # A pose changed in place shows in it too (the poses are views of it).
    traj.poses[4][1][2, 3] += 0.002
    assert traj.matrix_array()[4, 2, 3] == traj.poses[4][1][2, 3]
