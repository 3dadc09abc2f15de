"""A cut or mark trajectory along a surface path: approach above the start, plunge, follow the path, retreat.

Input is a path on the object's surface in the robot ``base`` frame (metres) with the outward surface
normals. The tool's z axis points INTO the object (``z = -normal``, smoothed along the path); its x axis
follows the path direction (a blade along the cut) or the base x / y axis, projected orthogonal to z;
``y = z x x``. All poses are ``T_base_tcp`` (4, 4).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from deftrack.core.errors import DeftrackError
from deftrack.core.transforms import matrix_to_pose_vector
from robot.base import PathSegment
from robot.config import TrajectoryConfig

#: Half-width (in samples) of the smoothing window for path directions.
_SMOOTH_HALF_WIDTH = 2
#: A blend must stay below half the waypoint spacing or the controller rejects the path.
_BLEND_SPACING_FRACTION = 0.45


class TrajectoryError(DeftrackError):
    """The path or normals cannot make a trajectory (shape, too short, degenerate orientation)."""


@dataclass
class Trajectory:
    """Named TCP poses in motion order and the surface path they were built from.

    poses            : list of (name, (4, 4) T_base_tcp), names "approach", "start", "path"..., "end", "retreat".
    path_surface_m   : (M, 3) the resampled path on the surface, base frame, metres.
    normals_base     : (M, 3) smoothed unit outward normals at those points.
    depth_m          : how far below the surface the tool runs (0 for a mark).
    """

    task: str
    poses: list[tuple[str, np.ndarray]]
    path_surface_m: np.ndarray
    normals_base: np.ndarray
    depth_m: float
    cfg: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    #: The (K, 4, 4) array the poses' matrices were cut from (views of it) and those views, for
    #: :meth:`matrix_array`; None: the poses are arrays of their own.
    stacked: tuple[np.ndarray, tuple[np.ndarray, ...]] | None = field(default=None, repr=False, compare=False)

    @property
    def names(self) -> list[str]:
        return [n for n, _ in self.poses]

    @property
    def matrices(self) -> list[np.ndarray]:
        return [T for _, T in self.poses]

    def matrix_array(self) -> np.ndarray:
        """(K, 4, 4) float the poses' matrices as one array, not to be written: the array they are views of
        while the poses are still those views (a pose changed in place shows in it), else stacked anew."""
        mats = self.matrices
        if self.stacked is not None:
            array, views = self.stacked
            if len(views) == len(mats) and all(a is b for a, b in zip(mats, views, strict=True)):
                return array
        return np.asarray(mats, dtype=float).reshape(-1, 4, 4)

    @property
    def positions_m(self) -> np.ndarray:
        """(K, 3) TCP positions of all poses, base frame."""
        return self.matrix_array()[:, :3, 3].copy()

    @property
    def path_length_m(self) -> float:
        """Arc length of the surface path, metres."""
        return float(np.linalg.norm(np.diff(self.path_surface_m, axis=0), axis=1).sum())

    def segments(self) -> list[PathSegment]:
        """The moves: approach (approach speed), plunge and cut (cut speed; the cut blended with
        ``blend_radius_m``, capped below half the waypoint spacing), retreat (approach speed)."""
        c = self.cfg
        T = self.matrices
        spacing = float(np.linalg.norm(np.diff(self.path_surface_m, axis=0), axis=1).min())
        blend = min(c.blend_radius_m, _BLEND_SPACING_FRACTION * spacing)
        return [
            PathSegment([T[0]], c.approach_speed_mps, c.accel_mps2, 0.0, "approach"),
            PathSegment([T[1]], c.cut_speed_mps, c.accel_mps2, 0.0, "plunge"),
            PathSegment(T[2:-1], c.cut_speed_mps, c.accel_mps2, blend, self.task),
            PathSegment([T[-1]], c.approach_speed_mps, c.accel_mps2, 0.0, "retreat"),
        ]

    def pose_vectors(self) -> list[dict]:
        """``[{"name": ..., "pose": [x, y, z, rx, ry, rz]}, ...]`` (m, rad) for printing and JSON."""
        return [{"name": n, "pose": [float(v) for v in matrix_to_pose_vector(T)]} for n, T in self.poses]


def _as_points(a: object, name: str) -> np.ndarray:
    try:
        A = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name}: expected an (N, 3) array of numbers") from None
    if A.ndim != 2 or A.shape[1] != 3:
        raise TrajectoryError(f"{name}: expected shape (N, 3), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise TrajectoryError(f"{name}: contains NaN or infinite values")
    return A


def _unit_rows(V: np.ndarray, name: str) -> np.ndarray:
    n = np.linalg.norm(V, axis=1)
    if np.any(n < 1e-9):
        i = int(np.argmin(n))
        raise TrajectoryError(f"{name}: vector {i} has zero length")
    return V / n[:, None]


def _smooth(V: np.ndarray, half_width: int) -> np.ndarray:
    """Moving average along the rows, window shrinking at the ends (keeps the end values meaningful)."""
    if half_width <= 0 or len(V) < 3:
        return V.copy()
    band, rows = _band(len(V), half_width)
    return (band @ V) / rows


@functools.lru_cache(maxsize=16)
def _band(n: int, half_width: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) the moving average's band (row i: 1 at rows i - half_width .. i + half_width that exist) and
    (n, 1) its row sums; read only, made once per size (the same few path lengths come again and again)."""
    # Row i averages rows i - half_width .. i + half_width that exist: one banded sum for all rows.
    k = np.arange(n)
    band = (np.abs(k[:, None] - k[None, :]) <= half_width).astype(float)
    rows = band.sum(axis=1)[:, None]
    band.flags.writeable = rows.flags.writeable = False
    return band, rows


def _arc_length(P: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])


def resample_path(points_m: np.ndarray, normals: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample a polyline at equal arc length, the largest step <= ``spacing_m`` that divides the length.

    Returns ((M, 3) points, (M, 3) unit normals interpolated along the arc). Repeated points are dropped.
    """
    keep, s, s_new, P_new = _resample_points(points_m, spacing_m)
    Nn = normals[keep]
    N_new = np.column_stack([np.interp(s_new, s, Nn[:, k]) for k in range(3)])
    return P_new, _unit_rows(N_new, "normals")


def _resample_points(points_m: np.ndarray, spacing_m: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The points of :func:`resample_path`: (keep (N,) bool, the input points that are not repeats; s (K,) m
    their arc length; s_new (M,) m and (M, 3) the resampled points' arc lengths and points)."""
    step = np.linalg.norm(np.diff(points_m, axis=0), axis=1)
    keep = np.concatenate([[True], step > 1e-9])
    P = points_m[keep]
    if len(P) < 2:
        raise TrajectoryError("path: needs at least 2 distinct points")
    # No repeats (the usual case): the steps just measured are the kept points' steps.
    s = np.concatenate([[0.0], np.cumsum(step)]) if len(P) == len(points_m) else _arc_length(P)
    length = float(s[-1])
    m = max(2, math.ceil(length / spacing_m - 1e-9) + 1)
    s_new = np.linspace(0.0, length, m)
    P_new = np.column_stack([np.interp(s_new, s, P[:, k]) for k in range(3)])
    return keep, s, s_new, P_new


def smooth_normals(s_in_m: np.ndarray, normals: np.ndarray, s_out_m: np.ndarray, sigma_m: float) -> np.ndarray:
    """Unit normals at arc lengths ``s_out_m`` from noisy ``normals`` (N, 3) at ``s_in_m``: a Gaussian-weighted
    local linear fit along the arc (sigma ``sigma_m``, cut at 3 sigma). The linear term keeps the path ends
    unbiased on a curved surface, where a plain average would lean towards the interior."""
    ds = s_out_m[:, None] - s_in_m[None, :]
    W = np.exp(-0.5 * (ds / sigma_m) ** 2) * (np.abs(ds) <= 3.0 * sigma_m)
    sw = W.sum(axis=1)
    if np.any(sw <= 0):
        raise TrajectoryError(f"normals: smoothing window {sigma_m} m has no samples at some path points")
    mean_d = (W * ds).sum(axis=1) / sw
    dev = ds - mean_d[:, None]
    var_d = (W * dev**2).sum(axis=1) / sw
    mean_n = (W @ normals) / sw[:, None]
    # sum w (d - mean_d) (n - mean_n) = sum w (d - mean_d) n: the weighted deviations sum to zero.
    flat = var_d < 1e-12
    slope = ((W * dev) @ normals) / (sw * np.where(flat, 1.0, var_d))[:, None]
    # The fit is n(d) = mean_n + slope (d - mean_d) around each output point; evaluate at d = 0.
    out = np.where(flat[:, None], mean_n, mean_n - slope * mean_d[:, None])
    return _unit_rows(out, "normals")


def _tool_frames(P: np.ndarray, N: np.ndarray, tool_x: str) -> np.ndarray:
    """(M, 3, 3) rotations, one per point: z = -normal, x from the path direction or a base axis."""
    Z = -N
    if tool_x == "path":
        # np.gradient along the rows (central differences, one-sided at the ends), written out: the same
        # arithmetic without its general-purpose set-up.
        D = np.empty_like(P)
        D[1:-1] = (P[2:] - P[:-2]) / 2.0
        D[0], D[-1] = P[1] - P[0], P[-1] - P[-2]
        D = _smooth(D, _SMOOTH_HALF_WIDTH)
    else:
        axis = np.array([1.0, 0.0, 0.0]) if tool_x == "base_x" else np.array([0.0, 1.0, 0.0])
        D = np.tile(axis, (len(P), 1))
    X = D - np.einsum("ij,ij->i", D, Z)[:, None] * Z
    nx = np.linalg.norm(X, axis=1)
    if np.any(nx < 1e-6):
        i = int(np.flatnonzero(nx < 1e-6)[0])
        what = "the path direction" if tool_x == "path" else f"base {tool_x[-1]}"
        raise TrajectoryError(
            f"trajectory.tool_x={tool_x!r}: {what} is parallel to the surface normal at path point {i}; "
            f"no tool x axis can be made")
    X = X / nx[:, None]
    # Z x X, component by component as np.cross computes it.
    Y = Z[:, [1, 2, 0]] * X[:, [2, 0, 1]] - Z[:, [2, 0, 1]] * X[:, [1, 2, 0]]
    return np.stack([X, Y, Z], axis=2)


def build_trajectory(path_base_m: np.ndarray, normals_base: np.ndarray, cfg: TrajectoryConfig,
                     task: str | None = None) -> Trajectory:
    """Cut/mark trajectory along a surface path.

    path_base_m  : (N, 3) points on the object's surface, base frame, metres, in the cut direction.
    normals_base : (N, 3) outward unit surface normals at those points (re-normalised here).
    cfg          : spacing, heights, depth, speeds, tool x choice.
    task         : "cut" or "mark" (None: ``cfg.task``). A cut runs ``min(cut_depth_m, max_cut_depth_m)``
                   below the surface; a mark runs on it.
    """
    task = cfg.task if task is None else task
    if task not in ("cut", "mark"):
        raise TrajectoryError(f"task must be 'cut' or 'mark', got {task!r}")
    P_in = _as_points(path_base_m, "path")
    N_in = _as_points(normals_base, "normals")
    if len(P_in) != len(N_in):
        raise TrajectoryError(f"normals: expected one per path point ({len(P_in)}), got {len(N_in)}")
    if len(P_in) < 2:
        raise TrajectoryError(f"path: needs at least 2 points, got {len(P_in)}")
    N_in = _unit_rows(N_in, "normals")

    keep, s_in, _, P = _resample_points(P_in, cfg.spacing_m)
    # At least one input step wide, so sparse input still has neighbours (two points: plain interpolation).
    sigma_m = max(cfg.spacing_m, float(np.diff(s_in).max()))
    N = smooth_normals(s_in, N_in[keep], _arc_length(P), sigma_m=sigma_m)
    frames = _tool_frames(P, N, cfg.tool_x)
    depth_m = min(cfg.cut_depth_m, cfg.max_cut_depth_m) if task == "cut" else 0.0

    # Approach and retreat keep the tool orientation of the first/last point, above it along the normal.
    n = len(P)
    T = np.zeros((n + 2, 4, 4))
    T[:, 3, 3] = 1.0
    T[1:-1, :3, :3] = frames
    T[0, :3, :3], T[-1, :3, :3] = frames[0], frames[-1]
    T[1:-1, :3, 3] = P - depth_m * N
    T[0, :3, 3] = P[0] + cfg.approach_height_m * N[0]
    T[-1, :3, 3] = P[-1] + cfg.approach_height_m * N[-1]
    names = ["approach", "start", *["path"] * (n - 2), "end", "retreat"]
    poses = list(zip(names, T, strict=True))
    return Trajectory(task=task, poses=poses, path_surface_m=P, normals_base=N, depth_m=depth_m, cfg=cfg,
                      stacked=(T, tuple(M for _, M in poses)))
