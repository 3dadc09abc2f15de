"""The object's own undeformed top surface: a robust plane fit, and the deformation below it.

A plane ``n . X = dist`` seen by a pinhole camera has inverse depth linear in the normalised image
coordinates: ``1 / z = a * x + b * y + c`` with ``(a, b, c) = n / dist``. So the fit is linear least
squares in ``w = 1 / z`` over subsampled AOI pixels: adaptive RANSAC on 3-point samples (at most
``surface_iterations``; inliers within ``surface_inlier_m`` in depth), then least squares on the
inliers, twice. The groove is a minority of
the top face, so it falls out as outliers; it is one-sided (deeper), which RANSAC handles.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from deftrack.tracker.fitting import ransac_rounds_needed

#: Points the surface fit uses (subsampled on a grid), and the subset RANSAC scores hypotheses on.
FIT_POINTS = 1500
SCORE_POINTS = 300
_CHUNK = 16


@dataclass
class Plane:
    """``1 / z = abc . (x, y, 1)`` in normalised camera coordinates (camera optical frame).

    inlier_fraction: share of the fit points within the inlier distance.
    rms_m          : RMS depth residual of the inliers, metres.
    """

    abc: np.ndarray
    inlier_fraction: float
    rms_m: float

    @property
    def dist_m(self) -> float:
        """Distance of the plane from the camera centre, metres."""
        return float(1.0 / np.linalg.norm(self.abc))

    @property
    def normal_camera(self) -> np.ndarray:
        """(3,) unit normal pointing out of the object, towards the camera."""
        return -self.abc / np.linalg.norm(self.abc)

    def intersect(self, rays: np.ndarray) -> np.ndarray:
        """(N, 3) rays with z = 1 -> (N, 3) points where they meet the plane, camera frame, metres."""
        return rays / (rays @ self.abc)[:, None]


def _solve3(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched 3x3 solves by Cramer's rule: A (K, 3, 3), b (K, 3) -> x (K, 3), ok (K,)."""
    det = np.linalg.det(A)
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    x = np.empty(b.shape)
    for i in range(3):
        Ai = A.copy()
        Ai[:, :, i] = b
        x[:, i] = np.linalg.det(Ai) / det
    return x, ok


def fit_plane(xn: np.ndarray, yn: np.ndarray, z_m: np.ndarray, inlier_m: float, iterations: int,
              rng: np.random.Generator) -> Plane | None:
    """Robust plane through (M,) points given by normalised coordinates and depth (metres)."""
    m = z_m.size
    if m < 10:
        return None
    w = 1.0 / z_m
    A = np.column_stack([xn, yn, np.ones(m)])
    z_med = float(np.median(z_m))
    thr_w = inlier_m / (z_med * z_med)
    score = rng.integers(0, m, size=min(SCORE_POINTS, m))
    A_s, w_s = A[score], w[score]
    best, best_count = None, -1
    done, needed = 0, float(iterations)
    while done < min(iterations, needed):
        k = min(_CHUNK, iterations - done)
        picks = rng.integers(0, m, size=(k, 3))
        done += k
        params, ok = _solve3(A[picks], w[picks])
        params = params[ok]
        if params.shape[0] == 0:
            continue
        counts = (np.abs(A_s @ params.T - w_s[:, None]) < thr_w).sum(axis=0)
        c = int(np.argmax(counts))
        if counts[c] > best_count:
            best, best_count = params[c], int(counts[c])
            needed = ransac_rounds_needed(best_count / score.size, 3)
    if best is None:
        return None
    for _ in range(2):
        inl = np.abs(A @ best - w) < thr_w
        if inl.sum() < 3:
            return None
        Ai = A[inl]
        try:
            best = np.linalg.solve(Ai.T @ Ai, Ai.T @ w[inl])
        except np.linalg.LinAlgError:
            return None  # the inliers are collinear: no plane
    inl = np.abs(A @ best - w) < thr_w
    z_fit = 1.0 / (A[inl] @ best)
    rms = float(np.sqrt(np.mean((z_m[inl] - z_fit) ** 2))) if inl.any() else float("inf")
    return Plane(best, float(inl.mean()), rms)


def deformation_map(z_m: np.ndarray, valid: np.ndarray, xn: np.ndarray, yn: np.ndarray,
                    plane: Plane, depth_scale_m: float = 1.0) -> np.ndarray:
    """(h, w) float32 distance below the plane (metres, deeper = positive), 3x3-smoothed over valid
    pixels only; -1 where there is no valid pixel in reach.

    z_m: (h, w) depth, in units of ``depth_scale_m`` metres (float32 metres, or the raw uint16 depth with
    its scale); valid: (h, w) bool; xn / yn broadcast to (h, w).
    """
    a, b, c = (np.float32(v) for v in plane.abc)
    scale = np.float32(depth_scale_m)
    # One (h, w) float32 buffer carries the whole computation: the map is the tracker's largest array.
    dv = np.add(a * scale * xn, (b * scale) * yn + c * scale, dtype=np.float32)
    np.multiply(dv, z_m, out=dv, casting="unsafe")
    dv -= np.float32(1.0)
    dv *= np.float32(plane.dist_m)
    vf = valid.view(np.uint8)
    np.multiply(dv, vf, out=dv, casting="unsafe")
    num = cv2.blur(dv, (3, 3), dst=dv)
    den = cv2.boxFilter(vf, cv2.CV_32F, (3, 3))
    np.maximum(den, np.float32(1e-6), out=den)
    np.divide(num, den, out=num)
    np.copyto(num, np.float32(-1.0), where=vf == 0)
    return num
