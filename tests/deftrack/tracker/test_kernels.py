"""The compiled kernels against the numpy/OpenCV passes they replace (those are written out here as the
reference): the HSV test bit for bit over every 8-bit colour, the deformation map and the scan-line maxima
to float32 rounding on rendered scenes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deftrack.synthetic.scene import SceneSpec, render
from deftrack.tracker import kernels
from deftrack.tracker.config import DetectionConfig, TrackerConfig
from deftrack.tracker.detection import detect_object
from deftrack.tracker.fitting import PEAK_RUN_LEVEL, PEAK_RUN_MAX_FACTOR, scan_maxima
from deftrack.tracker.surface import deformation_map
from deftrack.tracker.tracker import _fit_surface

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize(("lo", "hi"), [((0, 0, 150), (179, 70, 255)), ((10, 20, 30), (100, 200, 240)),
                                        ((170, 5, 5), (179, 250, 250)), ((0, 0, 0), (0, 255, 255))])
def test_white_mask_equals_opencv_hsv_in_range_on_every_colour(lo, hi) -> None:
    code = np.arange(1 << 24, dtype=np.uint32)
    rgb = np.stack([(code >> 16) & 255, (code >> 8) & 255, code & 255], -1).astype(np.uint8).reshape(4096, 4096, 3)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    assert int(hsv[..., 0].max()) == kernels.HSV_H_MAX
    want = cv2.inRange(hsv, lo, hi)
    dlo, dhi, check_h = kernels.white_tables(lo, hi)
    got = kernels.white_mask(rgb, dlo, dhi, check_h, lo[0], hi[0], kernels.HSV_HDIV)
    assert int(np.count_nonzero(got != want)) == 0
    # A strided view (the coarse detection's) reads the same pixels; the hue, tested or not, agrees.
    got = kernels.white_mask(rgb[::7, ::5], dlo, dhi, True, lo[0], hi[0], kernels.HSV_HDIV)
    assert int(np.count_nonzero(got != want[::7, ::5])) == 0


def _deformation_map_reference(z_raw, valid, xn, yn, surface, depth_scale_m):
    """The numpy/OpenCV passes the kernel replaced: the plane (and dome) part per pixel, then a 3x3 box
    filter of the valid values over the 3x3 count of valid pixels."""
    R, c = surface.R_camera_surface, surface.coef
    o = surface.origin_camera_m @ R
    scale = np.float32(depth_scale_m)
    lin = c[1] * R[:, 0] + c[2] * R[:, 1] - R[:, 2]
    const = c[0] - c[1] * o[0] - c[2] * o[1] + o[2]
    f = np.float32
    dv = np.add(f(lin[0] * scale) * xn, f(lin[1] * scale) * yn + f(lin[2] * scale), dtype=np.float32)
    np.multiply(dv, z_raw, out=dv, casting="unsafe")
    dv += f(const)
    if surface.kind == "dome":
        zs = z_raw.astype(np.float32) * scale
        p = (f(R[0, 0]) * xn + (f(R[1, 0]) * yn + f(R[2, 0]))) * zs - f(o[0])
        q = (f(R[0, 1]) * xn + (f(R[1, 1]) * yn + f(R[2, 1]))) * zs - f(o[1])
        dv += (f(c[3]) * p + f(c[4]) * q) * p + f(c[5]) * q * q
    vf = valid.astype(np.float32)
    num = cv2.blur(dv * vf, (3, 3))
    den = cv2.blur(vf, (3, 3))
    out = np.where(valid, num / np.where(den > 0, den, 1.0), -1.0).astype(np.float32)
    return out


def _scene(sag_m: float, camera_height_m: float, angle_deg: float, groove_width_m: float | None = None):
    kw = {} if groove_width_m is None else {"groove_width_m": groove_width_m}
    frame = render(SceneSpec(width=1280, height=720, camera_height_m=camera_height_m, groove_angle_deg=angle_deg,
                             sponge_top_sag_m=sag_m, hole_fraction=0.02, seed=3, **kw)).frame
    det = detect_object(frame.color_rgb, frame.depth, DetectionConfig())
    assert not isinstance(det, str), det
    surface, xn, yn = _fit_surface(det, frame, TrackerConfig(), np.random.default_rng(0))
    return frame, det, surface, xn, yn


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg"), [(0.0, 0.6, 20.0), (0.008, 0.35, -35.0),
                                                                     (0.0, 0.29, 70.0)])
def test_deformation_map_equals_the_box_filter_reference(sag_m, camera_height_m, angle_deg) -> None:
    frame, det, surface, xn, yn = _scene(sag_m, camera_height_m, angle_deg)
    assert surface.kind == ("dome" if sag_m else "plane")
    got = deformation_map(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    want = _deformation_map_reference(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    assert np.array_equal(got == -1.0, want == -1.0)
    # float32 sums in a different order: within a few float32 roundings of values of ~0.01-0.3 m.
    assert float(np.abs(got - want).max()) <= 1e-7


def _window_centroid_reference(d, rows, idx, peak, k, big):
    n = d.shape[1]
    offs = np.arange(-big, big + 1)
    pos = idx[:, None] + offs[None, :]
    inside = (pos >= 0) & (pos < n)
    vals = d[rows[:, None], np.clip(pos, 0, n - 1)]
    above = inside & (vals >= (PEAK_RUN_LEVEL * peak)[:, None])
    if big > k:
        run = np.empty_like(above)
        run[:, big:] = np.logical_and.accumulate(above[:, big:], axis=1)
        run[:, :big + 1] = np.logical_and.accumulate(above[:, big::-1], axis=1)[:, ::-1]
        reach = run[:, 0] | run[:, -1]
        run[:, big - k:big + k + 1] = True
        inside &= run
    else:
        reach = above[:, 0] | above[:, -1]
    wts = np.where(inside, np.maximum(vals - 0.5 * peak[:, None], 0.0), 0.0)
    return (wts * pos).sum(axis=1) / np.maximum(wts.sum(axis=1), 1e-12), reach


def _scan_maxima_reference(defo, scan, floor_m, k):
    """The numpy passes the kernel replaced: ((K,) scan index, (K,) sub-pixel position, (K,) peak, lines)."""
    d_all = defo if scan == "rows" else defo.T
    stride = -(-d_all.shape[0] // 128)
    d = d_all[::stride]
    valid = d > -1.0
    n_lines = int(np.count_nonzero(valid.any(axis=1)))
    low = valid & (d < floor_m)
    n = d.shape[1]
    first_low = np.where(low.any(axis=1), low.argmax(axis=1), n)
    last_low = n - 1 - low[:, ::-1].argmax(axis=1)
    pos = np.arange(n)[None, :]
    interior = (pos > first_low[:, None]) & (pos < last_low[:, None])
    dd = np.where(interior, d, np.float32(-1.0))
    idx = dd.argmax(axis=1)
    rows = np.arange(d.shape[0])
    peak = dd[rows, idx]
    keep = peak >= floor_m
    rows, idx, peak = rows[keep], idx[keep], peak[keep]
    out, todo = _window_centroid_reference(d, rows, idx, peak, k, k)
    for big in (3 * k, PEAK_RUN_MAX_FACTOR * k):
        if not todo.any():
            break
        sel = np.flatnonzero(todo)
        out[sel], reach = _window_centroid_reference(d, rows[sel], idx[sel], peak[sel], k, big)
        todo = np.zeros_like(todo)
        todo[sel] = reach
    return rows * stride, out, peak.astype(np.float64), n_lines


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg", "width_m"),
                         [(0.0, 0.6, 20.0, None), (0.008, 0.35, -35.0, None), (0.0, 0.29, 70.0, 0.03)])
def test_scan_maxima_equal_the_numpy_reference(sag_m, camera_height_m, angle_deg, width_m) -> None:
    frame, det, surface, xn, yn = _scene(sag_m, camera_height_m, angle_deg, width_m)
    defo = deformation_map(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    x0, y0 = det.origin_px
    crossed = 0
    for scan in ("rows", "columns"):
        for half in (3, 4):
            got = scan_maxima(defo, det.origin_px, scan, 0.0015, half)
            t, s, peak, n_lines = _scan_maxima_reference(defo, scan, 0.0015, half)
            t0, s0 = (y0, x0) if scan == "rows" else (x0, y0)
            assert got.n_lines == n_lines
            assert np.array_equal(got.t, t + t0)
            assert np.array_equal(got.value_m, peak)
            # Sums of float32 weights in a different order: within 1e-4 px.
            assert float(np.abs(got.s - (s + s0)).max()) <= 1e-4
            crossed = max(crossed, t.size)
    assert crossed > 20  # the groove crosses one of the directions on many scan lines


def _trimmed_fit_reference(p, q, h, start, thr_m, dome, rounds=5):
    """The numpy version the kernel replaced: least squares by np.linalg.solve, the dome's upward curvature
    clipped through np.linalg.eigh, refit on the points within ``thr_m`` until the inliers settle."""
    A = np.column_stack([np.ones_like(p), p, q] + ([p * p, p * q, q * q] if dome else []))
    inl, coef = start, None
    for _ in range(rounds):
        if inl.sum() < 2 * A.shape[1]:
            break
        G, b = A[inl].T @ A[inl], A[inl].T @ h[inl]
        c = np.zeros(6)
        c[:A.shape[1]] = np.linalg.solve(G, b)
        if dome:
            w, v = np.linalg.eigh(np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]]))
            if w.max() > 0:
                H = (v * np.minimum(w, 0.0)) @ v.T
                c[3:] = (0.5 * H[0, 0], H[0, 1], 0.5 * H[1, 1])
                c[:3] = np.linalg.solve(G[:3, :3], b[:3] - G[:3, 3:] @ c[3:])
        coef = c
        r = h - A @ c[:A.shape[1]]
        new = np.abs(r) < thr_m
        if np.array_equal(new, inl):
            return coef, inl, r
        inl = new
    r = h - A @ coef[:A.shape[1]]
    return coef, np.abs(r) < thr_m, r


@pytest.mark.parametrize(("curv", "dome"), [(0.0, False), (-2.0, True), (0.0, True), (3.0, True)])
def test_trimmed_fit_equals_the_numpy_reference(curv, dome) -> None:
    """A top (flat, domed, or a valley the dome may not follow) with a groove over a third of it and noise."""
    rng = np.random.default_rng(7)
    p, q = rng.uniform(-0.05, 0.05, 600), rng.uniform(-0.04, 0.04, 600)
    h = 0.002 + 0.01 * p - 0.02 * q + curv * (p * p + 0.5 * q * q) + rng.normal(0.0, 0.0003, 600)
    h[np.abs(p - 0.01) < 0.015] -= 0.01
    start = np.abs(h - 0.002 - 0.01 * p + 0.02 * q) < 0.004
    ok, coef, inl, r = kernels.trimmed_fit(p, q, h, start, 0.0015, dome, 5)
    want = _trimmed_fit_reference(p, q, h, start, 0.0015, dome)
    assert ok
    assert np.array_equal(inl, want[1])
    assert float(np.abs(coef - want[0]).max()) <= 1e-9
    assert float(np.abs(r - want[2]).max()) <= 1e-12
    if dome and curv > 0:
        assert coef[3] <= 1e-12 and coef[5] <= 1e-12  # a valley is clipped to no upward curvature


def test_fit_grid_equals_the_numpy_gather() -> None:
    frame, det, _, xn, yn = _scene(0.0, 0.35, 20.0)
    step, limit = 5, 0.005 / frame.depth_scale_m
    P_t, smooth = kernels.fit_grid(det.depth, det.aoi_mask, xn, yn, step, frame.depth_scale_m, limit)
    m = det.aoi_mask[::step, ::step]
    z = (det.depth[::step, ::step][m].astype(np.float32) * np.float32(frame.depth_scale_m)).astype(np.float64)
    shape = det.depth.shape
    xs = np.broadcast_to(xn, shape)[::step, ::step][m]
    ys = np.broadcast_to(yn, shape)[::step, ::step][m]
    assert np.array_equal(P_t, np.vstack([xs * z, ys * z, z]))
    h, w = shape
    d = det.depth.astype(np.int64)
    rows, cols = np.arange(0, h, step), np.arange(0, w, step)
    ok = np.ones(m.shape, bool)
    for nb in (d[rows][:, np.minimum(cols + 2, w - 1)], d[rows][:, np.maximum(cols - 2, 0)],
               d[np.minimum(rows + 2, h - 1)][:, cols], d[np.maximum(rows - 2, 0)][:, cols]):
        ok &= (nb == 0) | (np.abs(nb - d[rows][:, cols]) <= limit)
    assert np.array_equal(smooth, ok[m])
    assert 0 < np.count_nonzero(~smooth) < smooth.size  # the outline's depth edges, and not everywhere


def _ridge_along_reference(d, si, k, floor_m, deepest_m):
    """The numpy passes the kernel replaced (``extend_along``'s windows around the predicted curve)."""
    n_t, n_s = d.shape
    win = np.clip(si[:, None] + np.arange(-k, k + 1)[None, :], 0, n_s - 1)
    vals = d[np.arange(n_t)[:, None], win]
    j = vals.argmax(axis=1)
    peak = vals[np.arange(n_t), j]
    wts = np.maximum(vals - 0.5 * peak[:, None], 0.0)
    s_meas = (wts * win).sum(axis=1) / np.maximum(wts.sum(axis=1), 1e-12)
    flat_bottom = peak - vals[:, k] < 0.1 * deepest_m
    ok = ((si >= 0) & (si < n_s) & (peak >= floor_m) & (peak <= 1.5 * deepest_m)
          & ((np.abs(j - k) < k) | flat_bottom))
    return s_meas, ok


@pytest.mark.parametrize("width_m", [None, 0.03])
def test_ridge_along_equals_the_numpy_reference(width_m) -> None:
    frame, det, surface, xn, yn = _scene(0.0, 0.35, 20.0, width_m)
    defo = deformation_map(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    maxima = scan_maxima(defo, det.origin_px, "rows", 0.0015, 4)
    # A straight line through the maxima, run past the box on both sides (clipped windows, off-box lines).
    a, b = np.polyfit(maxima.t, maxima.s, 1)
    t = np.arange(defo.shape[0]) + det.origin_px[1]
    for shift in (0.0, 3.0, 40.0):
        si = np.rint(a * t + b + shift).astype(np.int64) - det.origin_px[0]
        pos, ok = kernels.ridge_along(defo, si, 4, 0.0015, 0.01)
        want_pos, want_ok = _ridge_along_reference(defo, si, 4, 0.0015, 0.01)
        assert np.array_equal(ok, want_ok)
        assert float(np.abs(pos - want_pos).max()) <= 1e-4
        assert 0 < np.count_nonzero(ok) or shift == 40.0


def test_a_read_only_frame_needs_no_kernel_compiled_on_it() -> None:
    """A frame decoded straight from a buffer is read-only; the tracker copies what a kernel reads from it,
    so the kernels run with the signatures ``warm_up`` prepared and give the same result."""
    from deftrack.tracker.tracker import track_frame

    kernels.warm_up()
    frame = render(SceneSpec(groove_angle_deg=20.0, seed=5)).frame
    want = track_frame(frame, DetectionConfig(), TrackerConfig())
    before = {k: len(k.signatures) for k in (kernels.white_mask, kernels.deformation_map, kernels.fit_grid)}
    frame.color_rgb.setflags(write=False)
    frame.depth.setflags(write=False)
    got = track_frame(frame, DetectionConfig(), TrackerConfig())
    assert got.found and np.array_equal(got.line_px, want.line_px)
    assert {k: len(k.signatures) for k in before} == before


@pytest.mark.parametrize("erode_px", [0, 1, 3, 5])
def test_eroded_convex_aoi_equals_opencv_erode(erode_px) -> None:
    """Random convex hulls (also touching the box's border), eroded as cv2.erode with an ellipse and a zero
    border, restricted to valid depth; the box's depth copied out of the frame's."""
    from deftrack.tracker.detection import _half_widths, _kernel

    rng = np.random.default_rng(erode_px)
    for _ in range(40):
        h, w = int(rng.integers(5, 80)), int(rng.integers(5, 80))
        pts = np.column_stack([rng.integers(-5, w + 5, 12), rng.integers(-5, h + 5, 12)]).astype(np.int32)
        filled = np.zeros((h, w), np.uint8)
        cv2.fillConvexPoly(filled, cv2.convexHull(pts), 1)
        depth = (rng.random((h, w)) > 0.1).astype(np.uint16) * 500
        k = _kernel(2 * erode_px + 1)
        want = filled if k is None else cv2.erode(filled, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        want = want.view(bool) & (depth != 0)
        # The box lies inside a larger frame's depth: its copy comes back with the AOI.
        y0, x0 = int(rng.integers(0, 4)), int(rng.integers(0, 4))
        frame_depth = np.zeros((h + 6, w + 6), np.uint16)
        frame_depth[y0:y0 + h, x0:x0 + w] = depth
        got, box, count = kernels.eroded_convex_aoi(filled, _half_widths(2 * erode_px + 1), frame_depth, y0, x0)
        assert np.array_equal(got, want) and count == int(np.count_nonzero(want))
        assert np.array_equal(box, depth) and box.flags.c_contiguous


def _frame_reference(n):
    n = n / np.sqrt(n @ n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ n) * n
    e1 /= np.sqrt(e1 @ e1)
    return np.column_stack([e1, np.cross(n, e1), n])


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg"), [(0.0, 0.6, 20.0), (0.008, 0.35, -35.0)])
def test_surface_geometry_kernels_equal_the_numpy_reference(sag_m, camera_height_m, angle_deg) -> None:
    """The fitted surface's points, normals, ray intersections and the distance inside its outline (the
    numpy passes the kernels replaced, written out here) on a plane and a dome, to float64 rounding."""
    frame, det, surface, _, _ = _scene(sag_m, camera_height_m, angle_deg)
    assert surface.kind == ("dome" if sag_m else "plane")
    R, o, c = surface.R_camera_surface, surface.origin_camera_m, surface.coef
    for n in (np.array([0.1, -0.2, -0.97]), np.array([0.95, 0.1, 0.3]), R[:, 2]):
        assert float(np.abs(kernels.frame_from_normal(n) - _frame_reference(n)).max()) <= 1e-15
    rng = np.random.default_rng(1)
    p, q = rng.uniform(-0.05, 0.05, 300), rng.uniform(-0.04, 0.04, 300)
    h = c[0] + c[1] * p + c[2] * q + c[3] * p * p + c[4] * p * q + c[5] * q * q
    want_pts = np.column_stack([p, q, h]) @ R.T + o
    assert float(np.abs(surface.point_at(p, q) - want_pts).max()) <= 1e-15
    hp, hq = c[1] + 2 * c[3] * p + c[4] * q, c[2] + c[4] * p + 2 * c[5] * q
    nrm = np.column_stack([-hp, -hq, np.ones_like(p)]) @ R.T
    want_n = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    assert float(np.abs(surface.normal_at(p, q) - want_n).max()) <= 1e-15
    # Rays through those points, 0-10 mm below the surface: Newton's steps as the numpy loop made them.
    rays = want_pts / want_pts[:, 2:3]
    below = rng.uniform(0.0, 0.01, p.size)
    r_pqh, o_pqh = rays @ R, -o @ R
    t = (c[0] - below - o_pqh[2]) / r_pqh[:, 2]
    for _ in range(4 if surface.kind == "dome" else (1 if c[1] or c[2] else 0)):
        pp, qq = o_pqh[0] + t * r_pqh[:, 0], o_pqh[1] + t * r_pqh[:, 1]
        g = o_pqh[2] + t * r_pqh[:, 2] - (surface.height(pp, qq) - below)
        dg = r_pqh[:, 2] - ((c[1] + 2 * c[3] * pp + c[4] * qq) * r_pqh[:, 0]
                            + (c[2] + c[4] * pp + 2 * c[5] * qq) * r_pqh[:, 1])
        t = t - g / dg
    assert float(np.abs(surface.intersect(rays, below) - rays * t[:, None]).max()) <= 1e-15
    poly = surface.outline_pq_m
    edge = np.roll(poly, -1, axis=0) - poly
    inward = np.column_stack([-edge[:, 1], edge[:, 0]]) / np.linalg.norm(edge, axis=1)[:, None]
    inward *= np.where(((poly.mean(axis=0) - poly) * inward).sum(axis=1) >= 0, 1.0, -1.0)[:, None]
    assert float(np.abs(kernels.inward_normals(poly) - inward).max()) <= 1e-15
    pq = surface.to_pqh(want_pts)[:, :2]
    want_in = (pq @ inward.T - (poly * inward).sum(axis=1)).min(axis=1) + surface.outline_grow_m
    got_in = surface.inside_outline_m(want_pts)
    assert float(np.abs(got_in - want_in).max()) <= 1e-15
    assert 0 < np.count_nonzero(got_in > 0) < got_in.size  # points inside and outside the outline


def _poly_reference(t, s, degree):
    """The numpy/OpenCV fit the kernels replaced: the centred, scaled Vandermonde normal equations."""
    c = float(t.sum()) / t.size
    h = max(float(np.abs(t - c).max()), 1.0)
    u = (t - c) / h
    V = np.column_stack([u**k for k in range(degree + 1)])
    G = V.T @ V
    G.flat[::degree + 2] += 1e-12
    ok, coef = cv2.solve(G, (V.T @ s).reshape(-1, 1), flags=cv2.DECOMP_CHOLESKY)
    assert ok
    return lambda tt: np.polyval(coef[::-1, 0], (tt - c) / h)


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_poly_fit_equals_the_numpy_reference(degree) -> None:
    """A curve through 150 noisy scan-line maxima over 400 px, evaluated on every scan line."""
    from deftrack.tracker.fitting import Poly

    rng = np.random.default_rng(degree)
    t = np.sort(rng.uniform(100.0, 500.0, 150))
    s = 300.0 + 0.2 * t + 1e-4 * (t - 300.0) ** 2 + rng.normal(0.0, 0.5, t.size)
    ts = np.arange(90.0, 511.0)
    got, want = Poly(t, s, degree)(ts), _poly_reference(t, s, degree)(ts)
    assert float(np.abs(got - want).max()) <= 1e-9


def test_hull_candidates_give_opencvs_hull_of_all_the_points() -> None:
    """The outline's hull from the candidates equals cv2.convexHull of every point, corner for corner: on
    random clouds (also with duplicates and a grid's collinear rows) and on a scene's fit points."""
    rng = np.random.default_rng(3)
    clouds = [rng.normal(0.0, 0.02, (2, 1500)), np.mgrid[0:30, 0:40].reshape(2, -1) * 0.002,
              np.repeat(rng.uniform(-0.05, 0.05, (2, 200)), 3, axis=1), rng.uniform(0.0, 0.01, (2, 5))]
    frame, det, surface, xn, yn = _scene(0.008, 0.35, -35.0)
    P_t, _ = kernels.fit_grid(det.depth, det.aoi_mask, xn, yn, 3, frame.depth_scale_m, 5.0)
    clouds.append(((P_t.T - surface.origin_camera_m) @ surface.R_camera_surface).T[:2])
    for pq in clouds:
        pq = np.ascontiguousarray(pq, dtype=np.float64)
        rows = rng.random(pq.shape[1]) < 0.9
        cand = kernels.hull_candidates(pq, rows)
        want = cv2.convexHull(np.ascontiguousarray(pq[:, rows].T, dtype=np.float32))
        assert np.array_equal(cv2.convexHull(cand), want)
        assert cand.shape[0] <= rows.sum()
    assert cand.shape[0] < 0.5 * rows.sum()  # most of a top's points are dropped before the hull


def test_ransac_scores_equal_the_numpy_reference() -> None:
    """Each chunk's best line (score and residuals) as the numpy (k, N) arrays gave it."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0.0, 300.0, 120))
    s = 0.3 * t + 50.0 + rng.normal(0.0, 0.5, t.size)
    s[::7] += rng.uniform(-30.0, 30.0, s[::7].size)
    t[5] = t[6]  # a pair with equal t is skipped
    for _ in range(20):
        i, j = rng.integers(0, t.size, 32), rng.integers(0, t.size, 32)
        i[0], j[0] = 5, 6
        used, score, res = kernels.line_pair_scores(t, s, i, j, 2.0)
        dt = t[j] - t[i]
        ok = dt != 0
        ii, jj, dt = i[ok], j[ok], dt[ok]
        a = (s[jj] - s[ii]) / dt
        b = s[ii] - a * t[ii]
        want_res = np.abs(s[None, :] - (a[:, None] * t[None, :] + b[:, None]))
        want = (want_res < 2.0).sum(axis=1) - 1e-3 * np.minimum(want_res, 2.0).sum(axis=1) / 2.0
        c = int(np.argmax(want))
        assert used and abs(score - want[c]) <= 1e-12
        assert float(np.abs(res - want_res[c]).max()) <= 1e-12


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg"), [(0.0, 0.6, 20.0), (0.008, 0.35, -35.0)])
def test_surface_fit_passes_equal_the_numpy_reference(sag_m, camera_height_m, angle_deg) -> None:
    """The surface fit's passes over its points (the numpy code they replaced, written out here): which
    points lie near a plane in depth, the centre of a subset, the points in a surface frame, and over all
    the fit points the inliers' count and squared residuals and the outline's hull."""
    frame, det, surface, xn, yn = _scene(sag_m, camera_height_m, angle_deg)
    P_t, smooth = kernels.fit_grid(det.depth, det.aoi_mask, xn, yn, 3, frame.depth_scale_m, 5.0)
    abc = surface.plane.abc
    for thr in (0.0015, 0.004):
        w = 1.0 / P_t[2]
        want = np.abs((P_t[0] * abc[0] + P_t[1] * abc[1]) * w + abc[2] - w) < thr * w * w
        got = kernels.plane_inliers(P_t, kernels.float_vector(abc), thr)
        assert np.array_equal(got, want) and 0 < want.sum() < want.size
        centre = P_t[:, want].sum(axis=1) / want.sum()
        assert float(np.abs(kernels.masked_centre(P_t, want) - centre).max()) <= 1e-15
    R, o, c = surface.R_camera_surface, surface.origin_camera_m, surface.coef
    pqh = R.T @ (P_t - o[:, None])
    assert float(np.abs(kernels.frame_coords(P_t, R, o) - pqh).max()) <= 1e-15
    for thr, outline_ok in ((0.0015, smooth), (0.003, np.ones(smooth.size, dtype=bool))):
        r_all = pqh[2] - (c[0] + c[1] * pqh[0] + c[2] * pqh[1] + c[3] * pqh[0] ** 2 + c[4] * pqh[0] * pqh[1]
                          + c[5] * pqh[1] ** 2)
        inl = np.abs(r_all) < thr
        near = (r_all < thr) & (r_all > -0.03) & (outline_ok | inl)
        cand, n_inl, sumsq = kernels.surface_outline(P_t, R, o, c, thr, 0.03, outline_ok)
        assert n_inl == int(inl.sum())
        assert abs(np.sqrt(sumsq / n_inl) - np.sqrt(np.mean(r_all[inl] ** 2))) <= 1e-15
        want_hull = cv2.convexHull(np.ascontiguousarray(pqh[:2, near].T, dtype=np.float32))
        assert np.array_equal(cv2.convexHull(cand), want_hull)


def _interp_reference(values, ok):
    """The numpy fill the kernel replaced (None when nothing is ok)."""
    if ok.all():
        return values
    if not ok.any():
        return None
    i = np.arange(values.size)
    return np.interp(i, i[ok], values[ok])


def test_fill_along_and_depth_along_equal_np_interp() -> None:
    """Filling the points without depth along a line, as np.interp did: gaps inside, at both ends, a
    single valid point, none, all; and the depth sampled at a line's box pixels from a raw frame."""
    rng = np.random.default_rng(4)
    for ok in (rng.random(300) < 0.7, rng.random(300) < 0.05, np.r_[np.zeros(20, bool), np.ones(260, bool),
                                                                      np.zeros(20, bool)],
               np.eye(1, 300, 140, dtype=bool)[0], np.zeros(300, bool), np.ones(300, bool)):
        values = np.where(ok, rng.uniform(0.001, 0.02, ok.size), -1.0)
        got, any_ok = kernels.fill_along(values, ok)
        want = _interp_reference(values, ok)
        assert any_ok == (want is not None)
        if want is not None:
            assert float(np.abs(got - want).max()) == 0.0
    frame = render(SceneSpec(groove_angle_deg=20.0, hole_fraction=0.05, seed=6)).frame
    det = detect_object(frame.color_rgb, frame.depth, DetectionConfig())
    assert not isinstance(det, str), det
    x0, y0, w, h = det.bbox_px
    v = np.arange(y0 - 3.0, y0 + h + 3.0)
    uv = np.column_stack([x0 + 0.5 * w + 0.3 * (v - y0) - 20.0 + 0.5, v])
    ui, vi = kernels.box_indices(uv, x0, y0, w, h)
    assert np.array_equal(ui, np.clip(np.rint(uv[:, 0]).astype(np.int64) - x0, 0, w - 1))
    assert np.array_equal(vi, np.clip(np.rint(uv[:, 1]).astype(np.int64) - y0, 0, h - 1))
    raw = det.depth[vi, ui]
    assert 0 < np.count_nonzero(raw == 0) < raw.size
    z, any_ok = kernels.depth_along(det.depth, ui, vi, float(frame.depth_scale_m))
    assert any_ok and float(np.abs(z - _interp_reference(raw * frame.depth_scale_m, raw > 0)).max()) == 0.0


def _line_on_face_reference(surface, defo, ui, vi, rays, margin_m, above_m, max_gap, fallback_m):
    """The numpy passes the kernel replaced: sample, fill, the surface above the bottom, the outline test,
    the depth gaps, the longest run, the normals."""
    d_raw = defo[vi, ui].astype(np.float64)
    filled = _interp_reference(d_raw, d_raw > -0.5)
    d_line = filled if filled is not None else np.full(ui.size, fallback_m)
    # The surface points straight above (along its normal) the groove bottom.
    pqh = surface.to_pqh(surface.intersect(rays, d_line))
    pts = surface.point_at(pqh[:, 0], pqh[:, 1])
    ok = (surface.inside_outline_m(pts) >= margin_m) & ~((d_raw > -0.5) & (d_raw < -above_m))
    gap = d_raw <= -0.5
    if gap.any():
        edges = np.flatnonzero(np.diff(np.r_[0, gap.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a > max_gap:
                ok[a:b] = False
    a, b = 0, 0
    if ok.any():
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
        starts, stops = edges[::2], edges[1::2]
        k = int(np.argmax(stops - starts))
        a, b = int(starts[k]), int(stops[k])
    pqh = surface.to_pqh(pts)
    return d_raw, d_line, pts, ok, a, b, surface.normal_at(pqh[:, 0], pqh[:, 1])


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg"), [(0.0, 0.6, 20.0), (0.008, 0.35, -35.0),
                                                                     (0.0, 0.29, 70.0)])
def test_line_on_face_equals_the_numpy_reference(sag_m, camera_height_m, angle_deg) -> None:
    """A line across the whole box (out over the object's sides, through holes and a gap longer than the
    limit) on a plane and a dome: every per-point figure to float64 rounding, the run exactly."""
    from deftrack.core.camera_model import pixel_rays

    frame, det, surface, xn, yn = _scene(sag_m, camera_height_m, angle_deg)
    defo = deformation_map(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    x0, y0, w, h = det.bbox_px
    t = np.arange(-5.0, h + 5.0)
    uv = np.column_stack([x0 + 0.5 * w + 0.2 * (t - 0.5 * h), y0 + t])
    ui, vi = kernels.box_indices(uv, x0, y0, w, h)
    defo = defo.copy()
    defo[vi[30:50], ui[30:50]] = -1.0  # a gap longer than the limit
    defo[vi[70:74], ui[70:74]] = -1.0  # and a bridged one
    rays = pixel_rays(frame.intrinsics, uv)
    for margin_m in (0.0, 0.01):
        got = kernels.line_on_face(defo, ui, vi, rays, surface.R_camera_surface, surface.origin_camera_m,
                                   surface.coef, surface.newton_steps, surface.outline_pq_m,
                                   kernels.inward_normals(surface.outline_pq_m), float(surface.outline_grow_m),
                                   margin_m, 0.0045, 15, 0.005)
        want = _line_on_face_reference(surface, defo, ui, vi, rays, margin_m, 0.0045, 15, 0.005)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert float(np.abs(got[2] - want[2]).max()) <= 1e-15
        assert np.array_equal(got[3], want[3]) and 0 < want[3].sum() < want[3].size
        assert (got[4], got[5]) == (want[4], want[5]) and want[5] - want[4] > 20
        assert float(np.abs(got[6] - want[6]).max()) <= 1e-15
    none = np.full_like(defo, -1.0)
    got = kernels.line_on_face(none, ui, vi, rays, surface.R_camera_surface, surface.origin_camera_m, surface.coef,
                               surface.newton_steps, surface.outline_pq_m,
                               kernels.inward_normals(surface.outline_pq_m), float(surface.outline_grow_m), 0.0,
                               0.0045, 15, 0.005)
    assert np.all(got[1] == 0.005) and (got[4], got[5]) == (0, 0)


def _robust_max_reference(v, window):
    """The numpy figure the kernel replaced: the 95th percentile of the running median."""
    running = np.median(np.lib.stride_tricks.sliding_window_view(v, window), axis=1)
    return float(np.percentile(running, 95.0))


def test_robust_max_and_smooth_line_equal_the_numpy_reference() -> None:
    """The robust deepest figure on noisy profiles with spikes (windows 3, 5, 7), and the line's smoothing
    over the scan lines two lines share, as np.intersect1d and the numpy average gave them."""
    rng = np.random.default_rng(8)
    for n in (5, 6, 40, 333):
        v = 0.008 + rng.normal(0.0, 0.0005, n)
        v[rng.integers(0, n, max(1, n // 20))] += 0.02
        for window in (3, 5, 7):
            if n >= window:
                assert kernels.robust_max(v, window, 95.0) == _robust_max_reference(v, window)
    # The sliding sorted window and the selection of the two order statistics on 300 more profiles, a third
    # of them quantised to 1 mm (ties within a window and between running medians) and runs of spikes:
    # no difference from the fully sorted running medians interpolated as the kernel does; from numpy's
    # percentile (which interpolates from the upper order statistic past the midpoint) within an ulp.
    worst_sorted = worst_numpy = 0.0
    for trial in range(300):
        n = int(rng.integers(7, 600))
        v = 0.008 + rng.normal(0.0, 0.002, n)
        if trial % 3 == 0:
            v = np.round(v, 3)
        start = int(rng.integers(0, n - 3))
        v[start:start + int(rng.integers(1, 4))] += 0.02
        for window in (3, 5, 7):
            got = kernels.robust_max(v, window, 95.0)
            running = np.sort(np.median(np.lib.stride_tricks.sliding_window_view(v, window), axis=1))
            pos = (running.size - 1) * 95.0 / 100.0
            lo = int(np.floor(pos))
            hi = min(lo + 1, running.size - 1)
            worst_sorted = max(worst_sorted, abs(got - (running[lo] + (pos - lo) * (running[hi] - running[lo]))))
            worst_numpy = max(worst_numpy, abs(got - _robust_max_reference(v, window)))
    assert worst_sorted == 0.0
    assert worst_numpy <= 2e-16
    for lo_old, hi_old, shift in ((100, 300, 0.5), (150, 260, 3.0), (250, 400, 0.2), (100, 300, 9.0)):
        t_new, t_old = np.arange(120.0, 320.0), np.arange(float(lo_old), float(hi_old))
        s_new = 0.3 * t_new + rng.normal(0.0, 0.4, t_new.size)
        s_old = 0.3 * t_old + shift + rng.normal(0.0, 0.4, t_old.size)
        common, i_new, i_old = np.intersect1d(t_new, t_old, assume_unique=True, return_indices=True)
        applies = (common.size >= 0.5 * t_new.size
                   and float(np.mean(np.abs(s_new[i_new] - s_old[i_old]))) <= 8.0)
        want = s_new.copy()
        if applies:
            want[i_new] = 0.5 * s_new[i_new] + 0.5 * s_old[i_old]
        got, smoothed = kernels.smooth_line(t_new, s_new, t_old, s_old, 0.5, 8.0)
        assert smoothed == applies and np.array_equal(got, want)
    assert not kernels.smooth_line(t_new, s_new, t_new + 1000.0, s_new, 0.5, 8.0)[1]


def _grow_poly_reference(t, s, start, degree, thr):
    """The numpy loop the kernel replaced: fit on the inliers, take the points within thr, refit (at most
    three refits), stopping when they settle."""
    from deftrack.tracker.fitting import Poly

    inl = start
    poly = Poly(t[inl], s[inl], degree)
    for _ in range(3):
        r = poly(t) - s
        new = np.abs(r) < thr
        if new.sum() <= degree + 1 or np.array_equal(new, inl):
            return poly, new, r
        poly = Poly(t[new], s[new], degree)
        inl = new
    r = poly(t) - s
    return poly, np.abs(r) < thr, r


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_grow_poly_and_run_around_equal_the_numpy_reference(degree) -> None:
    """The curve grown from a rough start through maxima with outliers, as the numpy loop grew it; a
    degenerate fit (all points on two scan lines) solved by least squares as np.linalg.lstsq solved it; and
    the run of good scan lines around a span, as the numpy index search found it."""
    from deftrack.tracker.fitting import Poly

    rng = np.random.default_rng(10 + degree)
    t = np.sort(rng.uniform(100.0, 500.0, 150))
    s = 300.0 + 0.2 * t + 1e-4 * (t - 300.0) ** 2 + rng.normal(0.0, 0.5, t.size)
    s[::9] += rng.uniform(-20.0, 20.0, s[::9].size)
    start = np.abs(s - 300.0 - 0.2 * t - 1e-4 * (t - 300.0) ** 2) < 1.5
    start[:40] = False
    poly, inl, r = _grow_poly_reference(t, s, start, degree, 2.0)
    c, h, coef, got_inl, got_r = kernels.grow_poly(t, s, start, degree, 2.0, 3)
    assert np.array_equal(got_inl, inl) and float(np.abs(got_r - r).max()) <= 1e-9
    assert abs(c - poly.c) <= 1e-12 and abs(h - poly.h) <= 1e-12
    tt = np.repeat([200.0, 300.0], 10000)
    ss = rng.normal(0.0, 1.0, tt.size)
    _, _, ok, _, G, b = kernels.poly_fit(tt, ss, degree + 1)
    assert not ok  # two scan lines cannot carry a curve: the fallback
    want = np.linalg.lstsq(G, b, rcond=None)[0]
    assert float(np.abs(kernels.poly_solve(tt, ss, degree + 1)[2] - want).max()) <= 1e-9 * float(np.abs(want).max())
    assert float(np.abs(Poly(tt, ss, degree + 1).coef - want).max()) <= 1e-9 * float(np.abs(want).max())
    for _ in range(50):
        ok = rng.random(200) < 0.9
        lo = int(rng.integers(0, 150))
        hi = lo + int(rng.integers(0, 50))
        bad = np.flatnonzero(~ok)
        new_lo = int(bad[bad < lo].max()) + 1 if np.any(bad < lo) else 0
        new_hi = int(bad[bad > hi].min()) - 1 if np.any(bad > hi) else ok.size - 1
        assert kernels.run_around(ok, lo, hi) == (new_lo, new_hi)


def test_numpy_sum_is_numpys_pairwise_sum() -> None:
    """The sums inside the fused kernels are numpy's to the bit: lengths below, at and above its blocks of
    8 and 128 and their halvings, values over ten orders of magnitude."""
    rng = np.random.default_rng(21)
    for n in [*range(0, 140), 255, 256, 257, 600, 1500, 4097, 100_001]:
        v = rng.normal(size=n) * 10.0 ** rng.uniform(-5.0, 5.0, n)
        assert kernels.numpy_sum(v) == float(v.sum()), n


def _surface_fits_reference(P_t, start, R, thr):
    """The numpy steps ``kernels.surface_fits`` replaced (``fit_surface`` before): the plane and the dome
    fitted, re-centred and compared, through the same per-point kernels."""
    from deftrack.tracker.fitting import median_of

    def mean_of(values, rows):
        return float(values[rows].sum()) / max(int(np.count_nonzero(rows)), 1)

    origin = kernels.masked_centre(P_t, start)
    pqh = kernels.frame_coords(P_t, R, origin)
    ok, coef, inl, r = kernels.trimmed_fit(pqh[0], pqh[1], pqh[2], start, thr, False, 5)
    assert ok
    pc, qc = mean_of(pqh[0], inl), mean_of(pqh[1], inl)
    o_plane = origin + R @ np.array([pc, qc, coef[0] + coef[1] * pc + coef[2] * qc])
    R_plane = kernels.frame_from_normal(R @ np.array([-coef[1], -coef[2], 1.0]))
    r_plane = r * (R_plane[:, 2] @ R[:, 2])
    abc = R_plane[:, 2] / (R_plane[:, 2] @ o_plane)
    n_near = int(np.count_nonzero(kernels.plane_inliers(P_t, abc, thr)))
    ok, c1, inl_1, _ = kernels.trimmed_fit(pqh[0], pqh[1], pqh[2], inl, thr, True, 5)
    assert ok
    pc, qc = np.array([mean_of(pqh[0], inl_1)]), np.array([mean_of(pqh[1], inl_1)])
    o_dome = kernels.surface_points(pc, qc, R, origin, c1)[0]
    R_dome = kernels.frame_from_normal(kernels.surface_normals(pc, qc, R, c1)[0])
    pqh_d = kernels.frame_coords(P_t, R_dome, o_dome)
    ok, c2, inl_2, r2 = kernels.trimmed_fit(pqh_d[0], pqh_d[1], pqh_d[2], inl_1, thr, True, 5)
    assert ok
    sel = r2[inl_2]
    sigma = max(1.4826 * median_of(np.abs(sel - median_of(sel))), 0.0002)
    m = P_t.shape[1]
    crit = [float(np.minimum(rr * rr, thr * thr).sum() / (sigma * sigma) + k * np.log(m))
            for rr, k in ((r_plane, 3), (r2, 6))]
    return R_plane, o_plane, abc, n_near, crit[0], R_dome, o_dome, c2, crit[1]


@pytest.mark.parametrize(("sag_m", "camera_height_m", "angle_deg"), [(0.0, 0.6, 20.0), (0.008, 0.35, -35.0),
                                                                     (0.0, 0.29, 70.0)])
def test_surface_fits_equal_the_numpy_reference(sag_m, camera_height_m, angle_deg) -> None:
    """The surface fit's models in one compiled call, as the numpy steps between the per-point kernels gave
    them: the trimmed plane in its own frame and as 1 / z = abc . (x, y, 1), the re-centred dome, and both
    criteria (the 3 x 3 products summed in another order: within 1e-15 m and a relative 1e-12)."""
    frame, det, surface, xn, yn = _scene(sag_m, camera_height_m, angle_deg)
    P_all, _ = kernels.fit_grid(det.depth, det.aoi_mask, xn, yn, 3, frame.depth_scale_m, 5.0)
    P_t = np.ascontiguousarray(P_all[:, ::-(-P_all.shape[1] // 600)])
    start = kernels.plane_inliers(P_t, kernels.float_vector(surface.plane.abc), 0.0015)
    R = kernels.frame_from_normal(-surface.plane.abc / np.linalg.norm(surface.plane.abc))
    want = _surface_fits_reference(P_t, start, R, 0.0015)
    got = kernels.surface_fits(P_t, start, R, 0.0015, 5, True, 0.0002)
    assert got[0] and got[6]
    got = got[1:6] + got[7:]
    for name, g, w in zip(("R_plane", "o_plane", "abc", "n_near", "crit_plane", "R_dome", "o_dome", "coef_dome",
                           "crit_dome"), got, want, strict=True):
        g, w = np.asarray(g, dtype=float), np.asarray(w, dtype=float)
        if name.startswith("crit"):
            assert abs(float(g) - float(w)) <= 1e-12 * abs(float(w)), name
        elif name == "abc":
            assert float(np.abs(g - w).max()) <= 1e-12 * float(np.abs(w).max()), name
        else:
            assert float(np.abs(g - w).max()) <= 1e-15, (name, float(np.abs(g - w).max()))
    plane_only = kernels.surface_fits(P_t, start, R, 0.0015, 5, False, 0.0002)
    assert plane_only[0] and not plane_only[6]
    assert np.array_equal(plane_only[1], got[0]) and plane_only[4] == got[3]
    few = np.zeros(start.size, dtype=bool)
    few[:9] = True
    assert not kernels.surface_fits(P_t, few, R, 0.0015, 5, True, 0.0002)[0]


def _curve_fits_reference(t, s, inl, thr, min_points, max_degree):
    """The numpy steps ``kernels.curve_fits`` replaced (``fit_line`` before, past RANSAC's draws)."""
    from deftrack.tracker.fitting import Poly

    for _ in range(2):
        inl = np.abs(Poly(t[inl], s[inl], 1)(t) - s) < thr
    if inl.sum() < min_points:
        return int(inl.sum()), 0, None, None

    def grow(start, degree):
        c, h, coef, got, r = kernels.grow_poly(t, s, start, degree, thr, 3)
        return Poly.of(c, h, coef, degree), got, r

    fits = {1: grow(inl, 1)}
    degree = 1
    fits[2] = grow(fits[1][1], 2)
    sigma = max(float(np.std(fits[2][2][fits[2][1]])), 0.5)

    def criterion(deg):
        r = fits[deg][2]
        return float(np.minimum(r * r, thr * thr).sum() / (sigma * sigma) + (deg + 1) * np.log(t.size))

    best = criterion(1)
    for deg in range(2, max_degree + 1):
        if deg not in fits:
            if fits[deg - 1][1].sum() <= deg + 3:
                break
            fits[deg] = grow(fits[deg - 1][1], deg)
        c = criterion(deg)
        if c >= best:
            break
        best, degree = c, deg
    if degree > 1:
        t_span = np.linspace(t[fits[degree][1]].min(), t[fits[degree][1]].max(), 50)
        if np.abs(fits[degree][0](t_span) - fits[1][0](t_span)).max() < 2.0:
            degree = 1
    return int(inl.sum()), degree, fits[degree][0], fits[degree][1]


@pytest.mark.parametrize("bend", [0.0, 2e-4, 2e-3, 1e-5])
def test_curve_fits_equal_the_numpy_reference(bend) -> None:
    """The line's refit, the polynomials grown from it and the degree chosen, in one compiled call, as the
    numpy steps chose them: straight and bent maxima with outliers, a bend too small to count as a curve,
    and too few points agreeing."""
    rng = np.random.default_rng(31)
    for trial in range(20):
        t = np.sort(rng.choice(np.arange(100.0, 520.0), 120, replace=False))
        s = 300.0 + 0.3 * t + bend * (t - 300.0) ** 2 + 1e-7 * (t - 300.0) ** 3 + rng.normal(0.0, 0.4, t.size)
        s[::7] += rng.uniform(-30.0, 30.0, s[::7].size)
        a, b = int(rng.integers(0, t.size)), int(rng.integers(0, t.size))
        while t[a] == t[b]:
            b = int(rng.integers(0, t.size))
        slope = (s[b] - s[a]) / (t[b] - t[a])
        inl = np.abs(s - (s[a] + slope * (t - t[a]))) < 2.0
        min_points = 10 if trial % 5 else 200
        n_agree, degree, poly, poly_inl = _curve_fits_reference(t, s, inl, 2.0, min_points, 3)
        ok, got_agree, got_degree, c, h, coef, got_inl = kernels.curve_fits(t, s, inl, 2.0, min_points, 3, True,
                                                                            0.5, 2.0)
        assert ok and got_agree == n_agree
        if n_agree < min_points:
            assert got_degree == 0
            continue
        assert got_degree == degree and np.array_equal(got_inl, poly_inl)
        assert (c, h) == (poly.c, poly.h) and np.array_equal(coef, poly.coef)
    # Without curves the line; with no pair of distinct scan lines among the inliers, no line at all.
    ok, _, degree, *_ = kernels.curve_fits(t, s, inl, 2.0, 10, 3, False, 0.5, 2.0)
    assert ok and degree in (0, 1)
    one = np.zeros(t.size, dtype=bool)
    one[0] = True
    assert not kernels.curve_fits(t, s, one, 2.0, 10, 3, True, 0.5, 2.0)[0]


def test_fitted_curve_and_extend_poly_equal_their_steps() -> None:
    """``fitted_curve`` is ``curve_fits`` and the chosen polynomial's samples, rms and inliers among all
    maxima as numpy computed them from it; ``strong_maxima`` the maxima at least half as deep as their
    median; ``extend_poly`` the ridge, its span and the refit through them as ``ridge_along``,
    ``run_around`` and ``poly_solve`` give them, on a map with a groove that runs on past the samples."""
    from deftrack.tracker.fitting import Poly

    rng = np.random.default_rng(41)
    statuses = set()
    for trial in range(20):
        n = 150
        t = np.sort(rng.choice(np.arange(100.0, 520.0), n, replace=False))
        s = 300.0 + 0.3 * t + 2e-4 * (trial % 3) * (t - 300.0) ** 2 + rng.normal(0.0, 0.4, n)
        s[::7] += rng.uniform(-30.0, 30.0, s[::7].size)
        value = rng.uniform(0.001, 0.01, n)
        ts_, ss_, idx = kernels.strong_maxima(value, t, s)
        strong = value >= 0.5 * float(np.median(value))
        assert np.array_equal(idx, np.flatnonzero(strong)) and np.array_equal(ts_, t[strong])
        assert np.array_equal(ss_, s[strong])
        inl = np.abs(ss_ - 300.0 - 0.3 * ts_) < 6.0
        min_points = 10 if trial % 4 else 500
        ok, got, degree, c, h, coef, want_inl = kernels.curve_fits(ts_, ss_, inl, 2.0, min_points, 3, True, 0.5, 2.0)
        status, got2, n_inl, degree2, c2, h2, coef2, inl2, ts, ss, rms, inliers = kernels.fitted_curve(
            ts_, ss_, inl, idx, n, 2.0, min_points, 3, True, 0.5, 2.0)
        assert (got2, degree2, c2, h2, n_inl) == (got if ok else 0, degree, c, h, int(want_inl.sum()))
        assert np.array_equal(coef2, coef) and np.array_equal(inl2, want_inl)
        # With as many points needed as agree with the line: refused (2) exactly when the chosen polynomial
        # keeps fewer inliers.
        if ok and got >= 3:
            status_at = kernels.fitted_curve(ts_, ss_, inl, idx, n, 2.0, int(got), 3, True, 0.5, 2.0)[0]
            chosen = kernels.curve_fits(ts_, ss_, inl, 2.0, int(got), 3, True, 0.5, 2.0)[6]
            statuses.add(status_at)
            assert status_at == (2 if chosen.sum() < got else 0)
        if got < min_points:
            assert status == 1 and ts.size == 0
            continue
        assert status == 0
        poly = Poly.of(c, h, coef, degree)
        t_in = ts_[want_inl]
        want_ts = np.arange(np.ceil(t_in.min()), np.floor(t_in.max()) + 1.0)
        r = poly(t_in) - ss_[want_inl]
        assert np.array_equal(ts, want_ts) and np.array_equal(ss, poly(want_ts))
        assert rms == float(np.sqrt((r * r).sum() / r.size))
        want_all = np.zeros(n, dtype=bool)
        want_all[idx[want_inl]] = True
        assert np.array_equal(inliers, want_all)
        # A groove along the curve, 60 px longer than the samples either side, in a map that starts at (x0, y0).
        x0, y0 = 40, 80
        hh, ww = int(want_ts[-1]) + 100 - y0, 600
        defo = np.full((hh, ww), 0.0005, np.float32)
        lines = np.arange(y0, y0 + hh)
        on = (lines >= want_ts[0] - 60) & (lines <= want_ts[-1] + 60)
        cols = np.rint(poly(lines.astype(float))).astype(int) - x0
        for i in np.flatnonzero(on & (cols >= 3) & (cols < ww - 3)):
            defo[i, cols[i] - 3:cols[i] + 4] = np.float32([0.002, 0.005, 0.008, 0.009, 0.008, 0.005, 0.002])
        widened, c3, h3, coef3, ts3, ss3 = kernels.extend_poly(defo, ts, ss, c, h, coef, degree, y0, x0, 4, 0.001,
                                                               0.009)
        # The same map as a transposed view (how a column scan passes it): the same result.
        as_view = kernels.extend_poly(np.ascontiguousarray(defo.T).T, ts, ss, c, h, coef, degree, y0, x0, 4, 0.001,
                                      0.009)
        assert as_view[:3] == (widened, c3, h3)
        assert all(np.array_equal(x, y) for x, y in zip(as_view[3:], (coef3, ts3, ss3), strict=True))
        si = np.rint(poly(lines.astype(float))).astype(np.int64) - x0
        s_meas, ok_lines = kernels.ridge_along(defo, si, 4, 0.001, 0.009)
        s_meas += x0
        lo, hi = int(ts[0] - y0), int(ts[-1] - y0)
        new_lo, new_hi = kernels.run_around(ok_lines, lo, hi)
        assert widened == (new_lo < lo or new_hi > hi) and widened
        t_fit = np.concatenate((ts, lines[new_lo:lo], lines[hi + 1:new_hi + 1]))
        s_fit = np.concatenate((ss, s_meas[new_lo:lo], s_meas[hi + 1:new_hi + 1]))
        refit = Poly(t_fit, s_fit, max(1, degree))
        assert (c3, h3) == (refit.c, refit.h) and np.array_equal(coef3, refit.coef)
        assert np.array_equal(ts3, lines[new_lo:new_hi + 1]) and np.array_equal(ss3, refit(ts3))
    assert statuses == {0, 2}   # both outcomes of the inliers' count were met


def test_line_output_equals_its_steps() -> None:
    """``line_output`` is the pixels, box indices, rays, line on the face, robust deepest value, depth along
    the kept pixels and camera points as the separate steps give them, on a tracked frame: on the face
    (surface mode) and not (paper mode, with the tracker's stand-in face arguments), rows and columns
    scanned, pinhole rays computed in the kernel and a lens's rays passed in; without depth along the line
    the surface's depth on the face and a refusal off it; a line off the face refused."""
    from deftrack.core.camera_model import pixel_rays
    from deftrack.tracker.tracker import _NO_FACE, MAX_DEPTH_GAP_PX, MAX_PERCENTILE, ROBUST_WINDOW, robust_max

    frame = render(SceneSpec(width=848, height=480, groove_angle_deg=25.0, hole_fraction=0.03, seed=5)).frame
    det = detect_object(frame.color_rgb, frame.depth, DetectionConfig())
    cfg = TrackerConfig()
    rng = np.random.default_rng(0)
    surface, xn, yn = _fit_surface(det, frame, cfg, rng)
    defo = deformation_map(det.depth, det.aoi_mask, xn, yn, surface, frame.depth_scale_m)
    x0, y0, w, h = det.bbox_px
    intr = frame.intrinsics
    scale = float(frame.depth_scale_m)
    cam = (float(intr.ppx), float(intr.ppy), float(intr.fx), float(intr.fy), x0, y0, w, h)
    face = (defo, surface.R_camera_surface, surface.origin_camera_m, surface.coef, surface.newton_steps,
            surface.outline_pq_m, surface._inward_normals(), float(surface.outline_grow_m))
    args = (float(cfg.edge_margin_m), 3.0 * cfg.surface_inlier_m, MAX_DEPTH_GAP_PX, 0.004, 3, ROBUST_WINDOW,
            MAX_PERCENTILE)
    no_depth = np.zeros_like(det.depth)
    for rows in (True, False):
        if rows:
            t = np.arange(y0 + 5.0, y0 + h - 5.0)
            s = x0 + w / 2 + 0.3 * (t - t.mean()) + rng.normal(0.0, 0.3, t.size)
            uv = np.column_stack([s, t])
        else:
            t = np.arange(x0 + 5.0, x0 + w - 5.0)
            s = y0 + h / 2 + 0.2 * (t - t.mean()) + rng.normal(0.0, 0.3, t.size)
            uv = np.column_stack([t, s])
        ui, vi = kernels.box_indices(uv, x0, y0, w, h)
        pinhole_rays = pixel_rays(intr, uv)
        # A lens's rays: not the pinhole's, so that a kernel computing its own would be seen.
        lens_rays = pinhole_rays * np.array([1.01, 0.99, 1.0]) + np.array([2e-3, -1e-3, 0.0])
        for pinhole, rays in ((True, pinhole_rays), (False, lens_rays)):
            rays_in = np.zeros((0, 3)) if pinhole else lens_rays
            _, d_line, pts, ok, a, b, normals = kernels.line_on_face(defo, ui, vi, rays, *face[1:], *args[:4])
            assert b - a >= 3
            for on_face in (True, False):
                lo, hi = (a, b) if on_face else (0, t.size)
                got = kernels.line_output(t, s, rows, pinhole, rays_in, *cam, det.depth, scale, on_face,
                                          *(face if on_face else _NO_FACE), *args)
                status, kept, uv_k, z_k, cam_k, d_k, pts_k, ok_k, n_k, deepest = got
                z_want, seen = kernels.depth_along(det.depth, ui[lo:hi], vi[lo:hi], scale)
                assert seen and status == 0 and kept == hi - lo
                assert np.array_equal(uv_k, uv[lo:hi]) and np.array_equal(z_k, z_want)
                assert np.array_equal(cam_k, rays[lo:hi] * z_want[:, None])
                if on_face:
                    assert np.array_equal(d_k, d_line[a:b]) and np.array_equal(pts_k, pts[a:b])
                    assert np.array_equal(ok_k, ok[a:b]) and np.array_equal(n_k, normals[a:b])
                    assert deepest == robust_max(d_line[a:b])
                else:
                    assert d_k.size == 0 and deepest == 0.0
                # No depth along the line: on the face the surface's depth along the rays, off it a refusal.
                got = kernels.line_output(t, s, rows, pinhole, rays_in, *cam, no_depth, scale, on_face,
                                          *(face if on_face else _NO_FACE), *args)
                if on_face:
                    assert got[0] == 0 and got[1] == b - a
                    want = surface.intersect(rays[a:b])[:, 2]
                    assert np.array_equal(got[3], want) and np.array_equal(got[4], rays[a:b] * want[:, None])
                else:
                    assert got[0] == 2 and got[1] == t.size
    # A line off the face (every pixel clamped to the box's edge, outside the outline) is refused.
    far = kernels.line_output(t, s + 5 * h, False, True, np.zeros((0, 3)), *cam, det.depth, scale, True, *face,
                              *args)
    assert far[0] == 1 and far[1] == 0


def test_support_depths_and_robust_deepest() -> None:
    """The support's median and its robust deepest value as numpy's median and ``robust_max`` give them;
    fewer values than the window give their median, none 0."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 4, 5, 6, 40, 301):
        v = rng.uniform(0.001, 0.02, n)
        inl = rng.random(n) < 0.7
        inl[0] = True
        median, deepest = kernels.support_depths(v, inl, 5, 95.0)
        sel = v[inl]
        assert median == float(np.median(sel))
        want = float(kernels.robust_max(sel, 5, 95.0)) if sel.size >= 5 else float(np.median(sel))
        assert deepest == want == kernels.robust_deepest(sel, 5, 95.0)
    assert kernels.robust_deepest(np.zeros(0), 5, 95.0) == 0.0
