"""From a deformation map to a line or curve: per-scan-line maxima, RANSAC line, curve selection.

Scan-line rule ("auto"): find the groove maxima along rows and along columns and keep the direction
with more of them, i.e. the one that crosses the groove on more scan lines: rows when the groove is
within about 45 degrees of the image's vertical, columns otherwise. ``scan`` in the config can force
either. Each scan line gives at most one maximum (sub-pixel: the centroid of the part of its peak above
half the peak's height, near the deepest pixel and over a wide groove's whole bottom, see
``scan_maxima``), and only where the line rises again on both sides (a groove, not a wall).

Fitting works in scan coordinates: ``t`` = the scan line's index (row v, or column u), ``s`` = the
position of the maximum along it. The errors of a maximum are along its scan line, so fitting
``s = p(t)`` is the right least-squares problem, and every scan line the fit spans gets a point.

1. RANSAC on pairs of maxima: the line with most maxima within ``ransac_threshold_px``; then least
   squares on its inliers, twice.
2. Curve (``curve="auto"``/"polynomial"): polynomials of degree 2..``max_poly_degree``, each grown
   from the previous degree's inliers by re-fitting on the points within the threshold. The degree is
   chosen by a robust BIC: ``sum(min(r^2, thr^2)) / sigma^2 + (degree + 1) * ln(n)`` over the maxima,
   with ``sigma`` the inlier residual scale of the quadratic fit (at least 0.5 px); higher degrees are
   tried while each one lowers the criterion. A curve must also deviate from the straight line by at
   least 2 px somewhere along the span.
   ``curve="spline"`` fits a smoothing spline (GCV) to the inliers of that best polynomial instead.
3. Only maxima at least half as deep as their median take part in 1-2 (the rounded, fading ends of a
   groove would bend the fit); ``extend_along`` then follows the groove's ridge next to the fitted
   curve into those ends, and to where the groove leaves the object, and re-fits through it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_smoothing_spline

from deftrack.tracker import kernels
from deftrack.tracker.config import TrackerConfig

#: Residual scale floor for the curve criterion (sub-pixel maxima wobble by about this much), and the
#: least deviation from the straight line, over the span, for a curve to count as one.
_SIGMA_FLOOR_PX = 0.5
_MIN_SAGITTA_PX = 2.0
#: Adaptive RANSAC: hypotheses are drawn in chunks until one all-inlier sample is this likely.
RANSAC_CONFIDENCE = 0.999
RANSAC_CHUNK = 32
#: Scan lines used for the maxima at most (a taller AOI is scanned at a stride).
MAX_SCAN_LINES = 128


@dataclass
class ScanMaxima:
    """Per-scan-line deepest points of the deformation map, in full-image pixels.

    scan : "rows" (t = v, s = u) or "columns" (t = u, s = v).
    t, s : (K,) float; value_m: (K,) smoothed deformation at each maximum, metres.
    n_lines: scan lines (of those scanned) that had any valid AOI pixel.
    """

    scan: str
    t: np.ndarray
    s: np.ndarray
    value_m: np.ndarray
    n_lines: int
    stride: int = 1

    def uv(self) -> np.ndarray:
        """(K, 2) (u, v) pixel coordinates."""
        return np.column_stack([self.s, self.t] if self.scan == "rows" else [self.t, self.s])


@dataclass
class LineModel:
    """A fitted line/curve sampled once per scan line: ``s[i]`` at integer scan index ``t[i]`` (pixels)."""

    scan: str
    t: np.ndarray
    s: np.ndarray
    shape: str
    degree: int
    inliers: np.ndarray
    rms_px: float
    curve: Callable[[np.ndarray], np.ndarray] | None = None

    def uv(self) -> np.ndarray:
        return np.column_stack([self.s, self.t] if self.scan == "rows" else [self.t, self.s])


def extend_along(model: LineModel, defo: np.ndarray, origin_px: tuple[int, int], floor_m: float,
                 deepest_m: float, half_window_px: int) -> LineModel:
    """Follow the groove beyond the supporting maxima, to its fading ends or out through the object's
    side (where scan lines have no surface on one side, so ``scan_maxima`` skips them).

    On each further scan line the deepest point within ``half_window_px`` of the fitted curve counts
    while it is deeper than ``floor_m``, not deeper than 1.5 x ``deepest_m`` (that would be the object's
    side wall) and not at the window's edge (unless that is less than a tenth of ``deepest_m`` deeper than
    the window's centre: the broad bottom of a wide groove); the run of such lines next to the fitted span is added and
    the curve is re-fitted (same degree) through its samples and these points.
    """
    if model.curve is None:
        return model
    x0, y0 = origin_px
    d = defo if model.scan == "rows" else defo.T
    t0, s0 = (y0, x0) if model.scan == "rows" else (x0, y0)
    t, s = kernels.float_vector(model.t), kernels.float_vector(model.s)
    if isinstance(model.curve, Poly):
        # Ridge, span and refit in one compiled call: numpy's per-call overhead on these few hundred points
        # cost more than the work.
        p = model.curve
        widened, c, h, coef, ts, ss = kernels.extend_poly(d, t, s, p.c, p.h, p.coef, int(model.degree), int(t0),
                                                          int(s0), int(half_window_px), float(floor_m),
                                                          float(deepest_m))
        if not widened:
            return model
        return LineModel(model.scan, ts, ss, model.shape, model.degree, model.inliers, model.rms_px,
                         Poly.of(c, h, coef, max(1, model.degree)))
    s_pred = model.curve(np.arange(t0, t0 + d.shape[0], dtype=np.float64))
    widened, ts, t_fit, s_fit = kernels.ridge_span(d, kernels.float_vector(s_pred), t, s, int(t0), int(s0),
                                                   int(half_window_px), float(floor_m), float(deepest_m))
    if not widened:
        return model
    order = np.argsort(t_fit)
    curve = make_smoothing_spline(t_fit[order], s_fit[order])
    return LineModel(model.scan, ts, curve(ts), model.shape, model.degree, model.inliers, model.rms_px, curve)


def scan_maxima(defo: np.ndarray, origin_px: tuple[int, int], scan: str, floor_m: float,
                half_window_px: int) -> ScanMaxima:
    """Groove maxima of each scan line of ``defo`` ((h, w) float32, -1 = invalid), full-image pixels.

    A scan line contributes its deepest point among the positions that have surface-level pixels
    (shallower than ``floor_m``) on *both* sides within the object: a groove, and not the object's
    side wall seen at the AOI's edge (which only falls away). Of a tall AOI only every ``stride``-th
    scan line is used, at most ``MAX_SCAN_LINES`` of them: plenty for the fit, and the output line is
    sampled from the fitted curve on every scan line anyway.

    The position along the line is sub-pixel: the centroid of the part of the peak above half its
    height, over ``half_window_px`` either side of the deepest pixel and the contiguous run around it
    that lies above ``PEAK_RUN_LEVEL`` x the peak (a wide groove's bottom, flat within the depth's
    quantisation: its deepest pixel lies anywhere on that plateau), followed up to
    ``PEAK_RUN_MAX_FACTOR`` x the half window each side. One compiled pass (``kernels.scan_maxima``).
    """
    d = defo if scan == "rows" else defo.T
    stride = -(-d.shape[0] // MAX_SCAN_LINES)
    rows, sub, peak, n_lines = kernels.scan_maxima(d, stride, float(floor_m), int(half_window_px),
                                                   PEAK_RUN_LEVEL, PEAK_RUN_MAX_FACTOR)
    x0, y0 = origin_px
    t0, s0 = (y0, x0) if scan == "rows" else (x0, y0)
    return ScanMaxima(scan, (rows * stride).astype(np.float64) + t0, sub + s0, peak, int(n_lines), stride)


#: See ``scan_maxima``: the run's level as a share of the peak, and how far it is followed (half windows).
PEAK_RUN_LEVEL = 0.8
PEAK_RUN_MAX_FACTOR = 8


def best_scan_maxima(defo: np.ndarray, origin_px: tuple[int, int], scan: str, floor_m: float,
                     half_window_px: int) -> ScanMaxima:
    """``scan_maxima`` along ``scan``; for "auto" along rows and columns, keeping the direction that
    crosses the groove on more scan lines (rows on a tie)."""
    if scan in ("rows", "columns"):
        return scan_maxima(defo, origin_px, scan, floor_m, half_window_px)
    by_rows = scan_maxima(defo, origin_px, "rows", floor_m, half_window_px)
    # Compare the image extent the maxima cover (count x stride), not the counts.
    if by_rows.t.size * by_rows.stride >= defo.shape[1]:
        return by_rows  # the groove crosses more rows than there are columns: columns cannot do better
    by_cols = scan_maxima(defo, origin_px, "columns", floor_m, half_window_px)
    return by_cols if by_cols.t.size * by_cols.stride > by_rows.t.size * by_rows.stride else by_rows


class Poly:
    """A least-squares polynomial ``s(t)`` in a centred, scaled variable (well conditioned at any degree)."""

    def __init__(self, t: np.ndarray, s: np.ndarray, degree: int) -> None:
        # The normal equations summed and solved in one compiled call (``kernels.poly_solve``): numpy's and
        # OpenCV's own overhead per call was most of the cost of a fit to a hundred points, and the curve
        # choice makes several per frame.
        self.c, self.h, self.coef = kernels.poly_solve(kernels.float_vector(t), kernels.float_vector(s), int(degree))
        self.degree = degree

    @classmethod
    def of(cls, c: float, h: float, coef: np.ndarray, degree: int) -> Poly:
        """The polynomial ``sum_k coef[k] ((t - c) / h)^k`` that a compiled fit gave."""
        poly = cls.__new__(cls)
        poly.c, poly.h, poly.coef, poly.degree = c, h, coef, degree
        return poly

    def __call__(self, t: np.ndarray) -> np.ndarray:
        # Horner's scheme (``kernels.poly_eval``): the curve is evaluated several times per frame on every
        # scan line.
        t = np.asarray(t, dtype=np.float64)
        return kernels.poly_eval(kernels.float_vector(t), self.c, self.h, self.coef).reshape(t.shape)


def median_of(values: np.ndarray) -> float:
    """``np.median`` of the (N,) ``values`` (the mean of the two middle ones for an even N; NaN for none),
    by partitioning: np.median's own overhead is most of its cost on the few thousand values here."""
    v = np.asarray(values, dtype=np.float64).ravel()
    n = v.size
    if n == 0:
        return float("nan")
    k = n // 2
    if n % 2:
        return float(np.partition(v, k)[k])
    part = np.partition(v, (k - 1, k))
    return 0.5 * (float(part[k - 1]) + float(part[k]))


def ransac_rounds_needed(inlier_fraction: float, sample_size: int, confidence: float = RANSAC_CONFIDENCE) -> float:
    """Hypotheses needed to draw one all-inlier sample with ``confidence`` (the adaptive RANSAC bound)."""
    good = inlier_fraction**sample_size
    if good >= 1.0:
        return 0.0
    if good <= 0.0:
        return float("inf")
    return float(np.log(1.0 - confidence) / np.log(1.0 - good))


def _ransac_line(t: np.ndarray, s: np.ndarray, iterations: int, thr: float,
                 rng: np.random.Generator) -> np.ndarray | None:
    """Inlier mask of the best line ``s = a t + b`` through a pair of the points: adaptive RANSAC (at most
    ``iterations`` pairs, in chunks, stopping once the best line's support makes a better one unlikely);
    None when no pair spans a line. (``kernels.curve_fits`` refits it by least squares.)

    The pairs are the draws ``rng.integers(0, n, k)`` for the first points of a chunk of k, then for
    the second ones, chunk after chunk: drawn all at once for every chunk there may be (one call; numpy's
    Generator gives the same numbers in one call as in consecutive calls with the same bound). The frame
    draws nothing after this, so the draws left unused change nothing."""
    n = t.size
    best_score, best_res = -np.inf, None
    done, needed = 0, float(iterations)
    draws = rng.integers(0, n, 2 * iterations)
    while done < min(iterations, needed):
        k = min(RANSAC_CHUNK, iterations - done)
        i = draws[2 * done:2 * done + k]
        j = draws[2 * done + k:2 * done + 2 * k]
        done += k
        # The chunk's hypotheses scored in one compiled pass (no (k, N) residual arrays).
        used, score, res = kernels.line_pair_scores(t, s, i, j, float(thr))
        if not used:
            continue
        if score > best_score:
            best_score, best_res = float(score), res
            needed = ransac_rounds_needed(float(np.count_nonzero(best_res < thr)) / n, 2)
    return None if best_res is None else best_res < thr


def fit_line(maxima: ScanMaxima, cfg: TrackerConfig, rng: np.random.Generator) -> LineModel | str:
    """The line or curve through the maxima, or a one-line reason why there is none.

    Only the maxima at least half as deep as their median take part: the shallow, fading ends of a
    groove are rounded and would bend the fit (``extend_along`` follows the groove into them later).
    """
    if maxima.t.size < cfg.min_line_points:
        return f"only {maxima.t.size} scan lines reach half of min_deformation_m (need {cfg.min_line_points})"
    t, s, strong_idx = kernels.strong_maxima(kernels.float_vector(maxima.value_m), kernels.float_vector(maxima.t),
                                             kernels.float_vector(maxima.s))
    thr = cfg.ransac_threshold_px
    inl = _ransac_line(t, s, cfg.ransac_iterations, thr, rng)
    if inl is None:
        return f"no line through the deepest points (0 of {t.size} agree, need {cfg.min_line_points})"
    # Steps 1-2 past RANSAC's draws in one compiled call: the line's least squares, the polynomials grown
    # from it, the degree the criterion and the sagitta choose, and the chosen one's samples.
    status, got, n_inl, degree, c, h, coef, inl, ts, ss, rms, inliers = kernels.fitted_curve(
        t, s, inl, strong_idx, maxima.t.size, float(thr), int(cfg.min_line_points), int(cfg.max_poly_degree),
        cfg.curve != "never", _SIGMA_FLOOR_PX, _MIN_SAGITTA_PX)
    if status == 1:
        return f"no line through the deepest points ({got} of {t.size} agree, need {cfg.min_line_points})"
    if status == 2:
        return f"no line through the deepest points ({n_inl} of {t.size} agree)"
    curve: Callable[[np.ndarray], np.ndarray] = Poly.of(c, h, coef, degree)
    shape = "line" if degree == 1 else "curve"
    if cfg.curve == "spline" and degree > 1 and n_inl > 5:
        # The spline replaces the polynomial's samples and rms that the kernel computed (a few microseconds;
        # the spline's fit costs milliseconds).
        t_in = t[inl]
        spline = make_smoothing_spline(t_in, s[inl])
        t_lo, t_hi = float(t_in.min()), float(t_in.max())
        slope = float(np.polyfit(t_in, s[inl], 1)[0])

        def curve(tt: np.ndarray) -> np.ndarray:
            # A spline extrapolates wildly: continue it beyond its data with the straight line's slope.
            inner = np.clip(tt, t_lo, t_hi)
            return spline(inner) + slope * (tt - inner)

        ss = curve(ts)
        r = curve(t_in) - s[inl]
        rms = float(np.sqrt((r * r).sum() / r.size))
    return LineModel(maxima.scan, ts, ss, shape, degree, inliers, float(rms), curve)


def image_angle_deg(uv: np.ndarray) -> float:
    """Angle of the chord of an ordered (N, 2) polyline from the image's vertical axis, degrees in
    (-90, 90]: positive when the line leans right going down the image."""
    d = uv[-1] - uv[0]
    if d[1] < 0 or (d[1] == 0 and d[0] < 0):
        d = -d
    return float(np.degrees(np.arctan2(d[0], d[1])))
