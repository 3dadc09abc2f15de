"""The pairwise closed forms computed in calibration.closed_forms equal OpenCV's calibrateHandEye, and the
robot-world ones its calibrateRobotWorldHandEye, on the full set and on every leave-one-out fold, and the
leave-one-out figures built on them are the per-fold re-solve's."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.closed_forms import PAIRWISE_METHODS, SAMPLE_METHODS, leave_one_out_subsets
from calibration.model import constant_per_sample, mean_constants, mean_transform
from calibration.solvers import (
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    Observation,
    _check_many,
    solve_hand_eye_subsets,
)
from deftrack.core.transforms import invert, make_transform, rotvec_to_matrix

#: Measured: at most 3e-15 apart (entries of X: rotation, metres); the bound leaves room for rounding only.
TOL = 1e-12


def _motions(n: int, noise_deg: float, noise_m: float, seed: int) -> list[Observation]:
    """n samples of a known X, Y: G with rotations up to ~50 deg about varied axes, C = inv(X) G Y with
    rotation and translation noise (as PnP and a robot's error leave it)."""
    rng = np.random.default_rng(seed)
    X = make_transform(rotvec_to_matrix([0.3, -1.2, 2.0]), np.array([0.05, -0.07, 0.12]))
    Y = make_transform(rotvec_to_matrix([2.9, 0.1, -0.2]), np.array([0.4, 0.1, 0.02]))
    obs = []
    for _ in range(n):
        G = make_transform(rotvec_to_matrix(rng.normal(0.0, 0.5, 3)), rng.uniform(-0.3, 0.3, 3) + [0.4, 0.0, 0.4])
        E = make_transform(rotvec_to_matrix(np.radians(rng.normal(0.0, noise_deg, 3))), rng.normal(0.0, noise_m, 3))
        obs.append(Observation(G, invert(X) @ G @ Y @ E, np.zeros((0, 3)), np.zeros((0, 2))))
    return obs


def _opencv_X(method: str, obs: list[Observation]) -> np.ndarray:
    Hs = [o.G_inv for o in obs]
    R, t = cv2.calibrateHandEye([H[:3, :3] for H in Hs], [H[:3, 3].reshape(3, 1) for H in Hs],
                                [o.C[:3, :3] for o in obs], [o.C[:3, 3].reshape(3, 1) for o in obs],
                                method=HAND_EYE_METHODS[method])
    return make_transform(np.asarray(R), np.asarray(t).reshape(3))


@pytest.mark.parametrize("method", PAIRWISE_METHODS)
@pytest.mark.parametrize(("noise_deg", "noise_m", "seed"), [(0.0, 0.0, 1), (0.05, 0.2e-3, 2), (0.5, 2e-3, 3)])
def test_equals_opencv_on_the_set_and_every_fold(method: str, noise_deg: float, noise_m: float, seed: int) -> None:
    obs = _motions(12, noise_deg, noise_m, seed)
    full, folds = np.arange(len(obs))[None], leave_one_out_subsets(len(obs))
    solutions = solve_hand_eye_subsets(method, obs, full) + solve_hand_eye_subsets(method, obs, folds)
    worst_X = worst_Y = 0.0
    for subset, solution in zip([*full, *folds], solutions, strict=True):
        assert not isinstance(solution, Exception), solution
        X, Y = solution
        part = [obs[i] for i in subset]
        X_cv = _opencv_X(method, part)
        Y_cv = mean_transform(constant_per_sample(X_cv, [o.G for o in part], [o.C for o in part]))
        worst_X = max(worst_X, float(np.abs(X - X_cv).max()))
        worst_Y = max(worst_Y, float(np.abs(Y - Y_cv).max()))
    assert worst_X < TOL, f"{method}: X up to {worst_X:.2e} from OpenCV's"
    assert worst_Y < TOL, f"{method}: Y up to {worst_Y:.2e} from OpenCV's"


def _opencv_robot_world(method: str, obs: list[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of OpenCV's calibrateRobotWorldHandEye: it gives base-to-world inv(Y) and gripper-to-camera inv(X)."""
    R_wb, t_wb, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
        [o.C[:3, :3] for o in obs], [o.C[:3, 3].reshape(3, 1) for o in obs],
        [o.G[:3, :3] for o in obs], [o.G[:3, 3].reshape(3, 1) for o in obs], method=ROBOT_WORLD_METHODS[method])
    return (invert(make_transform(np.asarray(R_gc), np.asarray(t_gc).reshape(3))),
            invert(make_transform(np.asarray(R_wb), np.asarray(t_wb).reshape(3))))


@pytest.mark.parametrize("method", SAMPLE_METHODS)
@pytest.mark.parametrize(("n", "noise_deg", "noise_m", "seed"),
                         [(12, 0.0, 0.0, 1), (12, 0.05, 0.2e-3, 2), (12, 0.5, 2e-3, 3), (20, 0.5, 2e-3, 4)])
def test_robot_world_equals_opencv_on_the_set_and_every_fold(method: str, n: int, noise_deg: float, noise_m: float,
                                                             seed: int) -> None:
    """Measured: at most 7e-15 apart (X and Y entries) on these sets."""
    obs = _motions(n, noise_deg, noise_m, seed)
    full, folds = np.arange(len(obs))[None], leave_one_out_subsets(len(obs))
    solutions = solve_hand_eye_subsets(method, obs, full) + solve_hand_eye_subsets(method, obs, folds)
    worst = 0.0
    for subset, solution in zip([*full, *folds], solutions, strict=True):
        assert not isinstance(solution, Exception), solution
        X_cv, Y_cv = _opencv_robot_world(method, [obs[i] for i in subset])
        worst = max(worst, float(np.abs(solution[0] - X_cv).max()), float(np.abs(solution[1] - Y_cv).max()))
    assert worst < TOL, f"{method}: X, Y up to {worst:.2e} from OpenCV's"


def test_leave_one_out_subsets_leave_each_sample_out_once() -> None:
    folds = leave_one_out_subsets(5)
    assert folds.shape == (5, 4)
    for k, fold in enumerate(folds):
        assert k not in fold and list(fold) == sorted(set(range(5)) - {k})



def test_batched_means_of_every_fold_equal_the_one_at_a_time_ones() -> None:
    """mean_constants (every fold's Y averaged in one pass) gives exactly each fold's own
    mean_transform(constant_per_sample(...)); _check_many gives each solution's verdict."""
    obs = _motions(15, 0.5, 2e-3, 4)
    folds = leave_one_out_subsets(len(obs))
    rng = np.random.default_rng(5)
    Xs = np.array([make_transform(rotvec_to_matrix(rng.normal(0.0, 1.0, 3)), rng.normal(0.0, 0.1, 3))
                   for _ in folds])
    G_inv, C = np.array([o.G_inv for o in obs]), np.array([o.C for o in obs])
    batched = mean_constants(Xs, G_inv, C, folds)
    for X, subset, Y in zip(Xs, folds, batched, strict=True):
        part = [obs[i] for i in subset]
        alone = mean_transform(constant_per_sample(X, [o.G for o in part], [o.C for o in part],
                                                   [o.G_inv for o in part]))
        assert np.array_equal(Y, alone)
    bad = batched.copy()
    bad[1, 0, 0] = np.nan
    bad[2, :3, :3] = -bad[2, :3, :3]  # det -1
    bad[3, :3, :3] *= 1.01  # not orthonormal
    Xs[4, 1, 1] = np.nan  # X is checked before Y
    Xs[4, :3, 3] = np.inf
    verdicts = [None if v is None else str(v) for v in _check_many(Xs, bad, "m")]
    nan, rotation = "m: the solver returned NaN", "m: the solver returned an invalid rotation"
    assert verdicts[:6] == [None, nan, rotation, rotation, nan, None]
    assert all(v is None for v in verdicts[6:])
