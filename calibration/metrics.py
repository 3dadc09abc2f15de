"""Quality measures of a hand-eye solution and of the sample geometry (see :mod:`calibration.model`)."""

from __future__ import annotations

import itertools

import numpy as np

from calibration.detect import Projector
from calibration.model import constant_per_sample, invert_many
from calibration.solvers import Observation, Views, predict_px
from deftrack.core.transforms import matrices_to_rotvecs


def axxb_residuals(X: np.ndarray, obs: list[Observation]) -> tuple[float, float]:
    """(rotation RMS in deg, translation RMS in mm) of A X = X B over every sample pair, with
    A = G_i inv(G_j) and B = C_i inv(C_j) (all pairs in one vectorised pass)."""
    if len(obs) < 2:
        return float("nan"), float("nan")
    i, j = np.triu_indices(len(obs), 1)
    G = np.array([o.G for o in obs])
    C = np.array([o.C for o in obs])
    L = G[i] @ invert_many(G[j]) @ X
    R = X @ C[i] @ invert_many(C[j])
    # The angle of L_R^T R_R from its trace (clipped: rounding can step past +-1).
    cos = (np.einsum("nji,nji->n", L[:, :3, :3], R[:, :3, :3]) - 1.0) / 2.0
    rot_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    trans_mm = np.linalg.norm(L[:, :3, 3] - R[:, :3, 3], axis=1) * 1000.0
    return float(np.sqrt(np.mean(rot_deg ** 2))), float(np.sqrt(np.mean(trans_mm ** 2)))


def constant_scatter_mm(X: np.ndarray, obs: list[Observation], point_m: np.ndarray | None = None) -> float:
    """RMS distance (mm) of the constant transform's ``point_m`` (board frame, default its origin) as each
    sample implies it, from their mean: the board in the base (eye-in-hand) or in the flange (eye-to-hand)."""
    p = np.zeros(3) if point_m is None else np.asarray(point_m, dtype=float)
    Ys = constant_per_sample(X, [o.G for o in obs], [o.C for o in obs])
    pts = np.array([Y[:3, :3] @ p + Y[:3, 3] for Y in Ys])
    return float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))) * 1000.0)


def per_sample_rms_px(X: np.ndarray, Y: np.ndarray, obs: list[Observation], project: Projector) -> np.ndarray:
    """(n,) reprojection RMS (px) of each image's corners under the model inv(X) G_i Y (X, Y (4, 4), or
    (n, 4, 4): image i's own)."""
    views = Views.of(obs)
    d = predict_px(views, X, Y, project) - views.points_px
    return np.sqrt(views.per_image(np.sum(d * d, axis=1)) / views.counts)


def overall_rms_px(X: np.ndarray, Y: np.ndarray, obs: list[Observation], project: Projector) -> float:
    """Reprojection RMS (px) over every corner of every image."""
    if not obs:
        return float("nan")
    views = Views.of(obs)
    d = predict_px(views, X, Y, project) - views.points_px
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def motion_geometry(Gs: list[np.ndarray]) -> dict:
    """Spread of the robot's rotations: the largest rotation between two samples (deg) and how far the
    rotation axes leave a single axis (second / first singular value of the angle-weighted axes, 0..1)."""
    vecs = pair_rotvecs(Gs)
    if not len(vecs):
        return {"max_rotation_deg": 0.0, "axis_spread": 0.0}
    # Each length as np.linalg.norm takes one vector's (a dot product; the row-wise norm sums otherwise).
    largest = max(0.0, float(np.degrees(max(np.linalg.norm(v) for v in vecs))))
    s = np.linalg.svd(vecs, compute_uv=False)
    spread = float(s[1] / s[0]) if s[0] > 1e-12 else 0.0
    return {"max_rotation_deg": largest, "axis_spread": spread}


def pair_rotvecs(Gs: list[np.ndarray]) -> np.ndarray:
    """(n (n - 1) / 2, 3) the rotation vector of R_a R_b^T for every pair a < b of the poses (4, 4), in
    :func:`itertools.combinations` order (:func:`deftrack.core.transforms.matrices_to_rotvecs`)."""
    pairs = list(itertools.combinations(range(len(Gs)), 2))
    if not pairs:
        return np.zeros((0, 3))
    a, b = np.array(pairs).T
    Rs = np.array(Gs, dtype=float)[:, :3, :3]
    return matrices_to_rotvecs(Rs[a] @ np.swapaxes(Rs[b], 1, 2))
