"""The object's own undeformed top surface, fitted so that the deformation cannot hide it, and the
deformation below it.

1. A seed plane: a plane ``n . X = dist`` seen by a pinhole camera has inverse depth linear in the
   normalised image coordinates, ``1 / z = a * x + b * y + c`` with ``(a, b, c) = n / dist``, so adaptive
   RANSAC on 3-point samples of ``w = 1 / z`` over subsampled AOI pixels finds the plane most of the top
   lies near (at most ``surface_iterations``; inliers within ``surface_inlier_m``), refined by least
   squares on its inliers (``fit_plane``).
2. In that plane's frame (p, q in the plane, h along its normal, towards the camera) the top is a height
   field ``h(p, q)``: a plane (``c0 + c1 p + c2 q``) or a dome (plus ``c3 p^2 + c4 p q + c5 q^2`` with a
   negative semi-definite Hessian: a top that falls away towards its edges; a valley is a deformation,
   never the surface). Each model is fitted by trimmed least squares: fit, drop what lies more than
   ``surface_inlier_m`` below or above it (the deformation, the sides, flying pixels), refit, until the
   inliers settle (``kernels.trimmed_fit``). A deformation covering half of the top is dropped like any
   other outlier, and the fit grows from the seed's inliers over a domed top.
3. The frame is re-centred on the fitted surface's normal at the inliers' centre, so that depth below the
   surface is measured along the object's own "up".
4. The model is chosen by the evidence: a robust BIC, ``sum(min(r^2, T^2)) / sigma^2 + k * ln(M)`` over
   all M fit points (T = ``surface_inlier_m``, sigma the inlier residual scale of the dome fit, k the
   number of parameters). A dome cannot bend into a groove to explain it (its curvature only falls
   away), so on a flat top it fits no better than the plane and the penalty keeps the plane.
5. The top face's outline is the convex hull, in (p, q), of the fit points that lie neither above the
   surface nor more than ``OUTLINE_BELOW_M`` below it: the top, the deformation (also where it covers a
   corner), and the upper parts of the sides, which lie under the face's edge. ``inside_outline_m`` tells
   how far a point lies inside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from deftrack.tracker import kernels
from deftrack.tracker.fitting import median_of, ransac_rounds_needed

#: Points the surface fit uses (subsampled on a grid), and the subset RANSAC scores hypotheses on.
FIT_POINTS = 1500
SCORE_POINTS = 300
_CHUNK = 16
#: Points the models are fitted and compared on at most (an even subset of the fit points).
TRIM_POINTS = 600
#: Trimmed least-squares rounds per model at most.
_TRIM_ROUNDS = 5
#: The top face's outline takes in the fit points down to this far below the surface (metres).
OUTLINE_BELOW_M = 0.03
#: Residual scale floor for the model criterion, metres.
_SIGMA_FLOOR_M = 0.0002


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


def _planes3(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``w = a x + b y + c`` through each of K point triples, (K, 3) ``x``, ``y``, ``w``: ((K, 3) (a, b, c),
    (K,) ok: the triple is not collinear). Written out (Cramer's rule on the differences to the first
    point): batched np.linalg.det costs several times more on a few dozen triples."""
    dx1, dx2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    dy1, dy2 = y[:, 1] - y[:, 0], y[:, 2] - y[:, 0]
    dw1, dw2 = w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]
    det = dx1 * dy2 - dx2 * dy1
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    a = (dw1 * dy2 - dw2 * dy1) / det
    b = (dx1 * dw2 - dx2 * dw1) / det
    return np.column_stack([a, b, w[:, 0] - a * x[:, 0] - b * y[:, 0]]), ok


class _NormalEquations:
    """Least squares ``A c = h`` over any subset of the rows of the design ``A`` by the normal equations,
    with the design given transposed, (k, M) ``AT`` (C order: each column of ``A`` contiguous, which numpy's
    products with a few columns run several times faster on). The subset is a 0/1 weight (no gathered
    copy), the k x k system a Cholesky solve (a trimmed fit re-solves on a new subset every round;
    np.linalg.solve's own overhead exceeds the work)."""

    def __init__(self, AT: np.ndarray, h: np.ndarray) -> None:
        self.k = AT.shape[0]
        self.AT = AT
        self.h = h

    def gram(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, k) A^T A and (k,) A^T h over the rows where (M,) bool ``rows`` is True."""
        Aw = self.AT * rows.astype(np.float64)
        return Aw @ self.AT.T, Aw @ self.h


def _cholesky_solve(G: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """(k,) solution of the symmetric positive definite system ``G x = b``; None when it is not one."""
    ok, x = kernels.cholesky_solve(np.ascontiguousarray(G, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64))
    return x if ok else None


def fit_plane(xn: np.ndarray, yn: np.ndarray, z_m: np.ndarray, inlier_m: float, iterations: int,
              rng: np.random.Generator) -> Plane | None:
    """Robust plane through (M,) points given by normalised coordinates and depth (metres)."""
    m = z_m.size
    if m < 10:
        return None
    w = 1.0 / z_m
    AT = np.vstack([xn, yn, np.ones(m)])  # the design transposed, (3, M): see _NormalEquations
    z_med = median_of(z_m)
    thr_w = inlier_m / (z_med * z_med)
    score = rng.integers(0, m, size=min(SCORE_POINTS, m))
    AT_s, w_s = AT[:, score], w[score]
    best, best_count = None, -1
    done, needed = 0, float(iterations)
    while done < min(iterations, needed):
        k = min(_CHUNK, iterations - done)
        picks = rng.integers(0, m, size=(k, 3))
        done += k
        params, ok = _planes3(xn[picks], yn[picks], w[picks])
        params = params[ok]
        if params.shape[0] == 0:
            continue
        counts = (np.abs(params @ AT_s - w_s) < thr_w).sum(axis=1)
        c = int(np.argmax(counts))
        if counts[c] > best_count:
            best, best_count = params[c], int(counts[c])
            needed = ransac_rounds_needed(best_count / score.size, 3)
    if best is None:
        return None
    normal_eq = _NormalEquations(AT, w)
    for _ in range(2):
        inl = np.abs(best @ AT - w) < thr_w
        if inl.sum() < 3:
            return None
        best = _cholesky_solve(*normal_eq.gram(inl))
        if best is None:
            return None  # the inliers are collinear: no plane
    inl = np.abs(best @ AT - w) < thr_w
    z_fit = 1.0 / (best @ AT[:, inl])
    rms = float(np.sqrt(np.mean((z_m[inl] - z_fit) ** 2))) if inl.any() else float("inf")
    return Plane(best, float(inl.mean()), rms)


def _frame_from_normal(n: np.ndarray) -> np.ndarray:
    """(3, 3) columns e1, e2, n: a right-handed frame whose third axis is the unit normal ``n``."""
    return kernels.frame_from_normal(np.ascontiguousarray(n, dtype=np.float64))


def _height(coef: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return coef[0] + coef[1] * p + coef[2] * q + coef[3] * p * p + coef[4] * p * q + coef[5] * q * q


@dataclass
class Surface:
    """The object's undeformed top as a height field over a reference plane, camera optical frame.

    R_camera_surface: (3, 3) columns e1, e2 (in the plane) and n (unit normal out of the object, towards
                      the camera); origin_camera_m: (3,) the frame's origin, metres.
    coef            : (6,) ``h = c0 + c1 p + c2 q + c3 p^2 + c4 p q + c5 q^2``, metres (zeros past c2 for a
                      plane), with (p, q, h) the coordinates of a point in that frame.
    kind            : "plane" or "dome" (the model the evidence chose).
    inlier_fraction : share of the fit points within the inlier distance; rms_m: their RMS residual.
    outline_pq_m    : (K, 2) the convex hull of the fit points that outline the top face, in (p, q),
                      metres (see the module docstring).
    outline_grow_m  : the face reaches this much further than that hull all round (the mask the points
                      come from was eroded at the outline; they are a subsampled grid), metres.
    criterion       : the robust BIC of each model tried.
    """

    R_camera_surface: np.ndarray
    origin_camera_m: np.ndarray
    coef: np.ndarray
    kind: str
    inlier_fraction: float
    rms_m: float
    outline_pq_m: np.ndarray
    criterion: dict[str, float] = field(default_factory=dict)
    outline_grow_m: float = 0.0
    #: The trimmed plane fit (its share of the fit subset within the inlier distance in depth), the next
    #: frame's warm start; None when the seed plane could not be refined.
    plane: Plane | None = None

    @property
    def normal_camera(self) -> np.ndarray:
        """(3,) unit normal of the reference plane, out of the object (towards the camera)."""
        return self.R_camera_surface[:, 2]

    def to_pqh(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points -> (N, 3) (p, q, h) in the surface frame, metres."""
        return (np.asarray(points_camera_m, dtype=float) - self.origin_camera_m) @ self.R_camera_surface

    def height(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The surface's height h at (p, q), metres."""
        return _height(self.coef, p, q)

    def below_m(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N,) how far each camera-frame point lies below the surface (along n), metres."""
        pqh = self.to_pqh(points_camera_m)
        return self.height(pqh[:, 0], pqh[:, 1]) - pqh[:, 2]

    def __post_init__(self) -> None:
        # The compiled kernels below take C-contiguous float64 arrays (one signature each, see warm_up).
        self.R_camera_surface = np.ascontiguousarray(self.R_camera_surface, dtype=np.float64)
        self.origin_camera_m = np.ascontiguousarray(self.origin_camera_m, dtype=np.float64)
        self.coef = np.ascontiguousarray(self.coef, dtype=np.float64)
        self.outline_pq_m = np.ascontiguousarray(self.outline_pq_m, dtype=np.float64).reshape(-1, 2)

    def point_at(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(N, 3) the surface points over (p, q), camera frame, metres."""
        return kernels.surface_points(kernels.float_vector(p), kernels.float_vector(q), self.R_camera_surface,
                                      self.origin_camera_m, self.coef)

    def normal_at(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(N, 3) unit surface normals over (p, q), out of the object, camera frame."""
        return kernels.surface_normals(kernels.float_vector(p), kernels.float_vector(q), self.R_camera_surface,
                                       self.coef)

    def intersect(self, rays: np.ndarray, below_m: np.ndarray | float = 0.0) -> np.ndarray:
        """(N, 3) where rays (N, 3), z = 1, meet the surface lowered by ``below_m`` (N,), camera frame.

        Newton's method on the ray parameter (a dome); a plane needs one step, or none when it is the
        frame's own (p, q) plane, as the fitted planes are: the start is then exact."""
        rays = np.ascontiguousarray(rays, dtype=np.float64).reshape(-1, 3)
        d = kernels.float_vector(np.broadcast_to(np.asarray(below_m, dtype=np.float64), (rays.shape[0],)))
        # Newton's method on h(t) = o_h + t * r_h = height(p(t), q(t)) - d, in one compiled pass.
        return kernels.surface_intersect(rays, d, self.R_camera_surface, self.origin_camera_m, self.coef,
                                         self.newton_steps)

    @property
    def newton_steps(self) -> int:
        """Newton steps ``intersect`` takes: 4 on a dome, 1 on a plane tilted in its frame, 0 on the frame's
        own (p, q) plane (the fitted planes are: the start is exact)."""
        return 4 if self.kind == "dome" else (1 if self.coef[1] or self.coef[2] else 0)

    def _inward_normals(self) -> np.ndarray:
        """(K, 2) unit inward normal of each edge ``outline[i] -> outline[i + 1]``."""
        return kernels.inward_normals(self.outline_pq_m)

    def inside_outline_m(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N,) how far each camera-frame point lies inside the top face's outline (the hull grown by
        ``outline_grow_m``), measured in the surface frame's (p, q) plane, metres; negative outside."""
        pts = np.ascontiguousarray(points_camera_m, dtype=np.float64).reshape(-1, 3)
        # min over the edges k of (pq - a_k) . n_k, in one compiled pass.
        return kernels.inside_polygon_m(pts, self.R_camera_surface, self.origin_camera_m, self.outline_pq_m,
                                        self._inward_normals(), float(self.outline_grow_m))

    def outline_corners_pq_m(self) -> np.ndarray:
        """(K, 2) the corners of the grown outline in (p, q), metres."""
        n_out = -self._inward_normals()
        n_prev = np.roll(n_out, 1, axis=0)
        # The corner between two grown edges moves along the bisector by grow / cos(half the turn).
        bis = n_out + n_prev
        scale = self.outline_grow_m / np.maximum(1.0 + (n_out * n_prev).sum(axis=1), 1e-6)
        return self.outline_pq_m + scale[:, None] * bis


@dataclass
class TopFace:
    """What lies on the object's top face: within its outline by at least ``edge_margin_m`` and within
    ``height_tolerance_m`` of its fitted surface (a path on the surface, not above it or in the air past
    its edge). The guide checks its path with ``contains`` / ``contains_base`` before it moves."""

    surface: Surface
    edge_margin_m: float
    height_tolerance_m: float = 0.002

    def inside_m(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N,) how far each camera-frame point lies inside the outline, metres (negative outside)."""
        return self.surface.inside_outline_m(points_camera_m)

    def contains(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N,) bool: each (N, 3) camera-frame point (metres) is on the top face. A tolerance of 0.1 mm on
        the margin lets the line's own end points (placed exactly at the margin) pass."""
        pts = np.asarray(points_camera_m, dtype=float).reshape(-1, 3)
        return ((self.inside_m(pts) >= self.edge_margin_m - 1e-4)
                & (np.abs(self.surface.below_m(pts)) <= self.height_tolerance_m))

    def contains_base(self, points_base_m: np.ndarray, T_base_camera: np.ndarray) -> np.ndarray:
        """``contains`` for (N, 3) base-frame points, with ``T_base_camera`` mapping camera points to base."""
        T = np.asarray(T_base_camera, dtype=float)
        pts = np.asarray(points_base_m, dtype=float).reshape(-1, 3)
        return self.contains((pts - T[:3, 3]) @ T[:3, :3])

    def outline_camera_m(self) -> np.ndarray:
        """(K, 3) the outline's corners on the fitted surface, camera frame, metres."""
        o = self.surface.outline_corners_pq_m()
        return self.surface.point_at(o[:, 0], o[:, 1])


#: A warm start (the previous frame's plane) replaces the RANSAC seed while at least this share of the
#: fit points it had lie within the inlier distance of it (the object has not moved off it).
WARM_KEEP_SHARE = 0.9


def fit_surface(points_camera_m: np.ndarray, inlier_m: float, iterations: int, rng: np.random.Generator,
                dome: bool = True, outline_ok: np.ndarray | None = None, warm: Plane | None = None
                ) -> Surface | None:
    """The object's top through (M, 3) camera-frame points (see the module docstring); None when there are
    too few points or no plane. ``dome=False`` fits the plane only. ``outline_ok`` (M,) bool: the points
    below the surface that may widen the outline (not at a depth edge: flying pixels between the object
    and the table lie under the face's edge only in depth, off it sideways); None = all.

    ``warm``: the previous frame's fitted plane (``Surface.plane``): while at least ``WARM_KEEP_SHARE`` of
    its inlier share lies near it on these points, it is the seed (no RANSAC, no seed refit: the trimmed
    fits below refine it anyway); otherwise the seed is fitted afresh."""
    # The points as (3, M) rows x, y, z: numpy's products and arithmetic on a few long contiguous rows run
    # several times faster than on (M, 3) columns.
    P_t = np.ascontiguousarray(np.asarray(points_camera_m, dtype=float).T)
    if P_t.shape[1] < 10:
        return None
    # The models are fitted and compared on an even subset of the points (the fit's cost is per point);
    # the outline and the inlier figures use them all.
    all_t = P_t
    P_t = np.ascontiguousarray(P_t[:, ::-(-P_t.shape[1] // TRIM_POINTS)])
    seed, start = None, None
    if warm is not None:
        start = kernels.plane_inliers(P_t, kernels.float_vector(warm.abc), inlier_m)
        if np.count_nonzero(start) >= WARM_KEEP_SHARE * warm.inlier_fraction * start.size:
            seed = warm
    if seed is None:
        z = all_t[2]
        seed = fit_plane(all_t[0] / z, all_t[1] / z, z, inlier_m, iterations, rng)
        if seed is None:
            return None
        start = kernels.plane_inliers(P_t, kernels.float_vector(seed.abc), inlier_m)
    R = _frame_from_normal(seed.normal_camera)
    # Steps 2-4 in one compiled call (``kernels.surface_fits``): the trimmed plane and dome, re-centred, and
    # each one's criterion.
    (ok_plane, R_plane, o_plane, abc, n_near, crit_plane, ok_dome, R_dome, o_dome, coef_dome,
     crit_dome) = kernels.surface_fits(P_t, start, R, float(inlier_m), _TRIM_ROUNDS, dome, _SIGMA_FLOOR_M)
    if not ok_plane and seed is warm:
        # No plane grows from the previous frame's: the fit starts afresh (and reports its own figures).
        return fit_surface(points_camera_m, inlier_m, iterations, rng, dome, outline_ok)
    if not ok_plane:
        # Too few points near any plane for a surface: the seed plane, with its (small) inlier share.
        n_away, dist = seed.abc / np.linalg.norm(seed.abc), seed.dist_m
        pm = P_t.sum(axis=1) / P_t.shape[1]
        return Surface(R, pm - (pm @ n_away - dist) * n_away, np.zeros(6), "plane", seed.inlier_fraction,
                       seed.rms_m, np.zeros((0, 2)))
    plane = Plane(abc, n_near / P_t.shape[1], 0.0)
    crit = {"plane": crit_plane}
    if ok_dome:
        crit["dome"] = crit_dome
    kind = "dome" if ok_dome and crit_dome < crit_plane else "plane"
    Rk, ok, coef = (R_dome, o_dome, coef_dome) if kind == "dome" else (R_plane, o_plane, np.zeros(6))
    # Over all the fit points in one compiled pass: the inliers' count and squared residuals, and the
    # outline: the inliers, and what lies down to OUTLINE_BELOW_M below the surface (a groove, also where
    # it covers a corner of the face; the sides' upper parts, which lie under the face's edge), as the
    # hull's possible corners (the interior of their extremes' octagon dropped).
    ok_rows = np.ones(all_t.shape[1], dtype=bool) if outline_ok is None else np.asarray(outline_ok, dtype=bool)
    candidates, n_inl, sumsq = kernels.surface_outline(all_t, Rk, ok, coef, float(inlier_m), OUTLINE_BELOW_M,
                                                       ok_rows)
    hull = cv2.convexHull(candidates)[:, 0, :].astype(np.float64)
    rms = float(np.sqrt(sumsq / n_inl)) if n_inl else float("nan")
    return Surface(Rk, ok, coef, kind, n_inl / all_t.shape[1], rms, hull, crit, plane=plane)


def deformation_map(z_m: np.ndarray, valid: np.ndarray, xn: np.ndarray, yn: np.ndarray,
                    surface: Surface, depth_scale_m: float = 1.0) -> np.ndarray:
    """(h, w) float32 distance below the surface along its reference normal (metres, deeper = positive),
    3x3-smoothed over valid pixels only; -1 where the pixel is not valid. One compiled pass
    (``kernels.deformation_map``).

    z_m: (h, w) depth, in units of ``depth_scale_m`` metres (float32 metres, or the raw uint16 depth with
    its scale); valid: (h, w) bool; xn (1, w) or (h, w), yn (h, 1) or (h, w), float32.
    """
    R, c = surface.R_camera_surface, surface.coef
    o = surface.origin_camera_m @ R  # the origin's (p, q, h) seen from the camera centre
    # below = height(p, q) - h with (p, q, h) = z * (R^T ray) - o: the plane part is one linear function
    # of the ray times z plus a constant; a dome adds the quadratic terms. The scale enters as float32,
    # the precision the map is computed in.
    lin = c[1] * R[:, 0] + c[2] * R[:, 1] - R[:, 2]
    const = c[0] - c[1] * o[0] - c[2] * o[1] + o[2]
    h, w = z_m.shape
    xn2 = np.ascontiguousarray(xn, dtype=np.float32).reshape(-1, w)
    yn2 = np.ascontiguousarray(yn, dtype=np.float32).reshape(h, -1)
    return kernels.deformation_map(kernels.writable(z_m), valid, xn2, yn2, lin, float(const),
                                   surface.kind == "dome", R, o, c, float(np.float32(depth_scale_m)))
