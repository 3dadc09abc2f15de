"""Compiled per-pixel and per-scan-line kernels of the tracker (numba, cached on disk).

Each kernel fuses what were several numpy/OpenCV passes over the object's box: on the few hundred
thousand pixels of one box, the per-call overhead of each small numpy call and the memory traffic of
each intermediate array cost more than the arithmetic. ``warm_up()`` loads (or compiles) every kernel
for the argument types the tracker passes, so that cost lands before the first frame, not on it.
"""

from __future__ import annotations

import functools
import time

import numba
import numpy as np

# Division by zero gives inf/nan as in numpy (no per-division check that would stop the loops from
# vectorising): the kernels never keep such a value.
_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}

#: OpenCV's fixed-point tables for 8-bit RGB -> HSV (hsv_shift = 12; H in 0..179).
_HSV_SHIFT = 12
HSV_SDIV = np.array([0] + [int(np.rint((255 << _HSV_SHIFT) / i)) for i in range(1, 256)], dtype=np.int64)
HSV_HDIV = np.array([0] + [int(np.rint((180 << _HSV_SHIFT) / (6.0 * i))) for i in range(1, 256)], dtype=np.int64)
#: The largest hue OpenCV's 8-bit conversion gives (a hue range from 0 to this tests nothing).
HSV_H_MAX = 179


@functools.lru_cache(maxsize=8)
def white_tables(lo: tuple[int, int, int], hi: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, bool]:
    """For the HSV range [lo, hi]: (256,) int64 ``dlo`` / ``dhi`` per V = max(R, G, B): a pixel's V and S
    lie in range exactly when its max - min lies in [dlo[V], dhi[V]] (S grows with it at a fixed V; an
    empty range where V itself is out of range), and whether the hue needs testing at all."""
    v = np.arange(256)[:, None]
    diff = np.arange(256)[None, :]
    s = (diff * HSV_SDIV[v] + (1 << (_HSV_SHIFT - 1))) >> _HSV_SHIFT
    ok = (diff <= v) & (s >= lo[1]) & (s <= hi[1]) & (v >= lo[2]) & (v <= hi[2])
    dlo = np.where(ok.any(axis=1), ok.argmax(axis=1), 256).astype(np.int64)
    dhi = np.where(ok.any(axis=1), 255 - ok[:, ::-1].argmax(axis=1), -1).astype(np.int64)
    # S is monotonic in the difference, so the allowed differences are one run per V.
    assert all(ok[i, dlo[i]:dhi[i] + 1].all() for i in range(256) if dhi[i] >= 0)
    return dlo, dhi, not (lo[0] <= 0 and hi[0] >= HSV_H_MAX)


@numba.njit(**_JIT)
def white_mask(rgb, dlo, dhi, check_h, h_lo, h_hi, hdiv):  # pragma: no cover - compiled
    """(h, w) uint8 255 where the (h, w, 3) uint8 RGB pixel's HSV (OpenCV's 8-bit conversion, H 0-179)
    lies within the range that ``white_tables`` gave ``dlo`` / ``dhi`` / ``check_h`` for (and, when
    ``check_h``, H within [h_lo, h_hi]), else 0: ``cv2.inRange(cv2.cvtColor(rgb, COLOR_RGB2HSV), lo, hi)``
    in one pass, with no HSV image. ``hdiv``: ``HSV_HDIV``."""
    h, w = rgb.shape[0], rgb.shape[1]
    out = np.empty((h, w), dtype=np.uint8)
    for y in range(h):
        for x in range(w):
            out[y, x] = 255 if _white_pixel(rgb, y, x, dlo, dhi, check_h, h_lo, h_hi, hdiv) else 0
    return out


# --- detection ---------------------------------------------------------------------------------------
# Algorithm 1 (``detection.py``): the coarse components' figures, and the target's outline at full
# resolution found from each row's ends inwards, so that the HSV test and the opening touch a band along
# the outline, not the whole box.


@numba.njit(**_JIT)
def _white_pixel(rgb, y, x, dlo, dhi, check_h, h_lo, h_hi, hdiv):  # pragma: no cover - compiled
    """Whether pixel (y, x) of the (h, w, 3) uint8 RGB image lies in the HSV range (see ``white_mask``)."""
    r = np.int64(rgb[y, x, 0])
    g = np.int64(rgb[y, x, 1])
    b = np.int64(rgb[y, x, 2])
    v = max(r, max(g, b))
    diff = v - min(r, min(g, b))
    ok = (diff >= dlo[v]) & (diff <= dhi[v])
    if ok and check_h:
        if v == r:
            hh = g - b
        elif v == g:
            hh = b - r + 2 * diff
        else:
            hh = r - g + 4 * diff
        hh = (hh * hdiv[diff] + (1 << (_HSV_SHIFT - 1))) >> _HSV_SHIFT
        if hh < 0:
            hh += 180
        ok = hh >= h_lo and hh <= h_hi
    return ok


@numba.njit(**_JIT)
def coarse_target(labels, n, white, sx, sy, width, height, min_area_px, by_center):  # pragma: no cover - compiled
    """The target among the coarse components: (hs, ws) int32 ``labels`` (``n`` of them, 0 = none) of the
    grouped mask, (hs, ws) uint8 ``white`` the coarse HSV test (non-zero = white). A component's area is
    its white pixels times ``sx * sy`` (full-resolution px per coarse px); the target is the largest of
    those with an area >= ``min_area_px``, or with ``by_center`` the one whose centroid (of the grouped
    pixels, times sx, sy) lies nearest the centre of the (width, height) px frame; the first on a tie.
    (label, or -1 when no area is large enough; its x, y, w, h in coarse px; the largest area in px)."""
    hs, ws = labels.shape
    count = np.zeros(n, dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    sum_x = np.zeros(n, dtype=np.int64)
    sum_y = np.zeros(n, dtype=np.int64)
    x_min = np.full(n, ws, dtype=np.int64)
    x_max = np.full(n, -1, dtype=np.int64)
    y_min = np.full(n, hs, dtype=np.int64)
    y_max = np.full(n, -1, dtype=np.int64)
    for y in range(hs):
        for x in range(ws):
            lab = labels[y, x]
            if lab == 0:
                continue
            size[lab] += 1
            sum_x[lab] += x
            sum_y[lab] += y
            x_min[lab] = min(x_min[lab], x)
            x_max[lab] = max(x_max[lab], x)
            y_min[lab] = min(y_min[lab], y)
            y_max[lab] = max(y_max[lab], y)
            if white[y, x] != 0:
                count[lab] += 1
    scale = sx * sy
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    target = -1
    biggest = 0.0
    best = 0.0
    for lab in range(1, n):
        area = np.float64(count[lab]) * scale
        biggest = area if lab == 1 else max(biggest, area)
        if not area >= min_area_px:
            continue
        if by_center:
            dx = sum_x[lab] / np.float64(size[lab]) * sx - cx
            dy = sum_y[lab] / np.float64(size[lab]) * sy - cy
            key = -(dx * dx + dy * dy)
        else:
            key = area
        if target < 0 or key > best:
            target, best = lab, key
    if target < 0:
        return -1, 0, 0, 0, 0, biggest
    return (target, x_min[target], y_min[target], x_max[target] - x_min[target] + 1,
            y_max[target] - y_min[target] + 1, biggest)


#: Columns by which a row's band of HSV tests grows at a time (one loop over them, not one test at a time).
_BAND_STEP_PX = 8


@numba.njit(**_JIT)
def _first_eroded(rgb, xs, ys, labels, target, start, stop, half_widths, dlo, dhi, check_h, h_lo, h_hi,
                  hdiv):  # pragma: no cover - compiled
    """(h,) int64: in each row y of the box ``rgb`` ((h, w, 3) uint8 RGB, any strides: a view mirrored left
    to right gives the last ones), the first column in [start[y], stop[y]] where the HSV test (see
    ``white_mask``) eroded by the structuring element ``half_widths`` ((2r + 1,) int64 half-width of its
    run of ones per row, -1 for an empty row; outside the box counts as white, as in ``cv2.erode``) is
    white and the coarse pixel labels[ys[y], xs[x]] is ``target``; -1 where there is none.

    Each row is searched from its start, first by one HSV test per width of the element's middle row
    (the widest), then past every pixel that rules a column out (by the half-width of the element's row
    that met it). Those HSV tests are made in a band per row that grows from the first column any search
    can reach in it by ``_BAND_STEP_PX`` columns at a time; it holds the length of the white run ending
    at each column, so that a row of the element is one look-up."""
    h, w = rgb.shape[0], rgb.shape[1]
    r = (half_widths.shape[0] - 1) // 2
    reach = 0
    for k in range(2 * r + 1):
        reach = max(reach, half_widths[k])
    # Where each row's search can begin: past the element's middle row's widths of pixels that are not
    # white, tested one per width (every column before a white one has one of them in its middle row).
    mid = half_widths[r]
    begin = np.full(h, w, dtype=np.int64)
    for y in range(h):
        q = start[y] + mid
        while q - mid <= stop[y]:
            if q >= w or _white_pixel(rgb, y, q, dlo, dhi, check_h, h_lo, h_hi, hdiv):
                begin[y] = q - mid
                break
            q += 2 * mid + 1
    band_start = np.full(h, w, dtype=np.int64)
    for y in range(h):
        if begin[y] > stop[y]:
            continue
        for yy in range(max(y - r, 0), min(y + r, h - 1) + 1):
            band_start[yy] = min(band_start[yy], max(begin[y] - reach, 0))
    band_end = band_start.copy()
    runs = np.empty((h, w), dtype=np.int32)
    out = np.full(h, -1, dtype=np.int64)
    for y in range(h):
        x = begin[y]
        i = ys[y]
        while x <= stop[y]:
            if labels[i, xs[x]] != target:
                x += 1
                continue
            nxt = x
            for k in range(2 * r + 1):
                dy = (k + 1) // 2 if k % 2 else -(k // 2)
                hw = half_widths[dy + r]
                yy = y + dy
                if hw < 0 or yy < 0 or yy >= h:
                    continue
                lo, hi = max(x - hw, 0), min(x + hw, w - 1)
                if hi >= band_end[yy]:
                    a = band_end[yy]
                    b = min(max(hi + 1, a + _BAND_STEP_PX), w)
                    run = runs[yy, a - 1] if a > band_start[yy] else 0
                    for xx in range(a, b):
                        ok = _white_pixel(rgb, yy, xx, dlo, dhi, check_h, h_lo, h_hi, hdiv)
                        run = run + 1 if ok else 0
                        runs[yy, xx] = run
                    band_end[yy] = b
                run = runs[yy, hi]
                if run < hi - lo + 1:
                    # Not white at hi - run: no column whose element row covers it.
                    nxt = hi - run + hw + 1
                    break
            if nxt == x:
                out[y] = x
                break
            x = nxt
    return out


@numba.njit(**_JIT)
def target_rows(rgb, dlo, dhi, check_h, h_lo, h_hi, hdiv, half_widths, labels, target, y0, x0, sy,
                sx):  # pragma: no cover - compiled
    """The first and last column ((h,) int64 each; w and -1 in a row without any) in each row of the box
    ``rgb`` ((h, w, 3) uint8 RGB: the frame's pixels from row y0, column x0 on) of the target's white:
    the HSV test (see ``white_mask``) opened by the structuring element ``half_widths`` ((2r + 1,) int64
    half-width of its run of ones per row, -1 for an empty row; as ``cv2.morphologyEx(MORPH_OPEN)`` on the
    box: outside the box counts as white for the erosion, as nothing for the dilation), where only the
    eroded pixels whose coarse pixel has the label ``target`` are dilated. Frame pixel (Y, X) lies in
    coarse pixel (int(Y / sy), int(X / sx)) of the (hs, ws) int32 ``labels`` (clipped into it).

    The eroded pixels are searched from the ends of the target's coarse cells in each row inwards
    (``_first_eroded``), so that the HSV test covers a band along the outline only."""
    h, w = rgb.shape[0], rgb.shape[1]
    hs, ws = labels.shape
    r = (half_widths.shape[0] - 1) // 2
    ys = np.empty(h, dtype=np.int64)
    for y in range(h):
        ys[y] = min(np.int64((y0 + y) / sy), hs - 1)
    xs = np.empty(w, dtype=np.int64)
    for x in range(w):
        xs[x] = min(np.int64((x0 + x) / sx), ws - 1)
    # The target's first and last coarse column in each coarse row the box covers, then as box columns.
    cell_first = np.full(hs, ws, dtype=np.int64)
    cell_last = np.full(hs, -1, dtype=np.int64)
    for i in range(ys[0], ys[h - 1] + 1):
        for j in range(ws):
            if labels[i, j] == target:
                cell_first[i] = min(cell_first[i], j)
                cell_last[i] = j
    start = np.full(h, w, dtype=np.int64)
    stop = np.full(h, -1, dtype=np.int64)
    for y in range(h):
        i = ys[y]
        if cell_last[i] < 0:
            continue
        x = 0
        while x < w and xs[x] < cell_first[i]:
            x += 1
        start[y] = x
        x = w - 1
        while x >= 0 and xs[x] > cell_last[i]:
            x -= 1
        stop[y] = x
    left = _first_eroded(rgb, xs, ys, labels, target, start, stop, half_widths, dlo, dhi, check_h, h_lo,
                         h_hi, hdiv)
    # The last ones: the first in the box mirrored left to right, found at the latest at the first one.
    m_start = np.full(h, w, dtype=np.int64)
    m_stop = np.full(h, -1, dtype=np.int64)
    for y in range(h):
        if left[y] >= 0:
            m_start[y], m_stop[y] = w - 1 - stop[y], w - 1 - left[y]
    m_right = _first_eroded(rgb[:, ::-1], xs[::-1], ys, labels, target, m_start, m_stop, half_widths, dlo,
                            dhi, check_h, h_lo, h_hi, hdiv)
    # The dilation of those: a row's ends are the nearest eroded ends in the element's rows around it.
    first = np.full(h, w, dtype=np.int64)
    last = np.full(h, -1, dtype=np.int64)
    for y in range(h):
        for dy in range(-r, r + 1):
            hw = half_widths[dy + r]
            yy = y + dy
            if hw < 0 or yy < 0 or yy >= h or left[yy] < 0:
                continue
            first[y] = min(first[y], max(left[yy] - hw, 0))
            last[y] = max(last[y], min(w - 1 - m_right[yy] + hw, w - 1))
    return first, last


@numba.njit(**_JIT)
def rows_hull(first, last):  # pragma: no cover - compiled
    """(K, 2) int32 corners (x, y) of the convex hull of the points (first[y], y) and (last[y], y) of the
    rows y with first[y] <= last[y] ((h,) int64 each): Andrew's monotone chain over the points in (y, x)
    order, points on a hull edge dropped (as ``cv2.convexHull``); one point for a single point, two for
    points on a line, none for no row."""
    h = first.shape[0]
    n = 0
    for y in range(h):
        if first[y] <= last[y]:
            n += 1 if first[y] == last[y] else 2
    px = np.empty(n, dtype=np.int64)
    py = np.empty(n, dtype=np.int64)
    k = 0
    for y in range(h):
        if first[y] <= last[y]:
            px[k], py[k] = first[y], y
            k += 1
            if last[y] > first[y]:
                px[k], py[k] = last[y], y
                k += 1
    if n <= 1:
        out = np.empty((n, 2), dtype=np.int32)
        for i in range(n):
            out[i, 0], out[i, 1] = px[i], py[i]
        return out
    chain = np.empty(2 * n, dtype=np.int64)
    m = 0
    # The lower chain forwards, then the upper one backwards; a turn that is not strict drops the middle.
    for sweep in range(2):
        start = m
        for j in range(n):
            i = j if sweep == 0 else n - 1 - j
            while m >= start + 2:
                a, b = chain[m - 2], chain[m - 1]
                cross = (px[b] - px[a]) * (py[i] - py[a]) - (py[b] - py[a]) * (px[i] - px[a])
                if cross > 0:
                    break
                m -= 1
            chain[m] = i
            m += 1
        m -= 1  # each chain's last point is the other's first
    out = np.empty((m, 2), dtype=np.int32)
    for i in range(m):
        out[i, 0], out[i, 1] = px[chain[i]], py[chain[i]]
    return out


@numba.njit(**_JIT)
def deformation_map(depth, valid, xn, yn, lin, const, dome, R, o, c, scale):  # pragma: no cover - compiled
    """(h, w) float32 distance below the surface along its reference normal (metres, deeper = positive),
    averaged over the valid pixels of each 3x3 neighbourhood (OpenCV's reflect-101 border); -1 where the
    pixel itself is not valid.

    depth: (h, w) uint16 raw depth (``scale`` metres per unit); valid: (h, w) bool; xn / yn: float32
    normalised camera coordinates, (1, w) or (h, w) and (h, 1) or (h, w); lin (3,) / const: the plane
    part (below = z * lin . (x, y, 1) + const); dome: add the quadratic terms of coefficients c (6,) in
    the surface frame R (3, 3) with origin o (3,) = origin_camera_m @ R. All float32 as the plane part was.
    """
    h, w = depth.shape
    f = np.float32
    l0, l1, l2 = f(lin[0] * scale), f(lin[1] * scale), f(lin[2] * scale)
    k0 = f(const)
    fs = f(scale)
    r00, r10, r20 = f(R[0, 0]), f(R[1, 0]), f(R[2, 0])
    r01, r11, r21 = f(R[0, 1]), f(R[1, 1]), f(R[2, 1])
    o0, o1 = f(o[0]), f(o[1])
    c3, c4, c5 = f(c[3]), f(c[4]), f(c[5])
    x_rows, y_cols = xn.shape[0] > 1, yn.shape[1] > 1
    # The valid values and counts, summed over each row's 3 neighbours (reflect-101 at the box's edges:
    # the column before the first is the second, the one after the last the last but one), kept for three
    # rows at a time (row r in slot r % 3): the vertical sum needs no more, and they stay in cache.
    hsum = np.empty((3, w), dtype=np.float32)
    hcnt = np.empty((3, w), dtype=np.float32)
    dv = np.empty(w, dtype=np.float32)
    cv = np.empty(w, dtype=np.float32)
    yr = np.empty(w, dtype=np.float32)
    drow = np.empty(w, dtype=depth.dtype)
    out = np.empty((h, w), dtype=np.float32)
    done = 0  # rows summed so far
    for y in range(h):
        while done <= min(y + 1, h - 1):
            r = done
            xr = xn[r] if x_rows else xn[0]
            if y_cols:
                for x in range(w):
                    yr[x] = yn[r, x]
            else:
                yv = yn[r, 0]
                for x in range(w):
                    yr[x] = yv
            # The row into a contiguous buffer first: the depth may be a view into the frame (strides known
            # only at run time), which would keep the arithmetic below from vectorising.
            src = depth[r]
            for x in range(w):
                drow[x] = src[x]
            vrow = valid[r]
            # Branch-free inner loops (one per model) that the compiler can vectorise; the value and the
            # count in one loop.
            if dome:
                for x in range(w):
                    xx, yy = xr[x], yr[x]
                    z = f(drow[x])
                    zs = z * fs
                    p = (r00 * xx + (r10 * yy + r20)) * zs - o0
                    q = (r01 * xx + (r11 * yy + r21)) * zs - o1
                    v = (l0 * xx + (l1 * yy + l2)) * z + k0 + ((c3 * p + c4 * q) * p + c5 * q * q)
                    ok = vrow[x]
                    dv[x] = v if ok else f(0.0)
                    cv[x] = f(1.0) if ok else f(0.0)
            else:
                for x in range(w):
                    v = (l0 * xr[x] + (l1 * yr[x] + l2)) * f(drow[x]) + k0
                    ok = vrow[x]
                    dv[x] = v if ok else f(0.0)
                    cv[x] = f(1.0) if ok else f(0.0)
            hs, hc = hsum[r % 3], hcnt[r % 3]
            if w == 1:
                hs[0], hc[0] = dv[0], cv[0]
            else:
                hs[0] = dv[1] + dv[0] + dv[1]
                hc[0] = cv[1] + cv[0] + cv[1]
                # The interior through shifted slices indexed from 0 (x - 1 as an index costs a wrap-around
                # check per access, which keeps the loop from vectorising); the same sums in the same order.
                hs_in, hc_in = hs[1:w - 1], hc[1:w - 1]
                dl, dm, dr = dv[:w - 2], dv[1:w - 1], dv[2:]
                cl, cm, cr = cv[:w - 2], cv[1:w - 1], cv[2:]
                for x in range(w - 2):
                    hs_in[x] = dl[x] + dm[x] + dr[x]
                    hc_in[x] = cl[x] + cm[x] + cr[x]
                hs[w - 1] = dv[w - 2] + dv[w - 1] + dv[w - 2]
                hc[w - 1] = cv[w - 2] + cv[w - 1] + cv[w - 2]
            done += 1
        ya = y - 1 if y > 0 else min(1, h - 1)
        yb = y + 1 if y < h - 1 else max(h - 2, 0)
        sa, sb, sc = hsum[ya % 3], hsum[y % 3], hsum[yb % 3]
        ca, cb, cc = hcnt[ya % 3], hcnt[y % 3], hcnt[yb % 3]
        vrow, orow = valid[y], out[y]
        for x in range(w):
            num = sa[x] + sb[x] + sc[x]
            den = ca[x] + cb[x] + cc[x]
            orow[x] = num / den if vrow[x] else f(-1.0)
    return out


@numba.njit(**_JIT)
def scan_maxima(d, stride, floor_m, k, run_level, run_factor):  # pragma: no cover - compiled
    """The groove maximum of every ``stride``-th scan line (row) of ``d`` ((n_t, n) float32 deformation,
    -1 = invalid; a transposed view scans columns): ((K,) int64 scan-line indices into ``d``, (K,) float64
    sub-pixel positions along them, (K,) float64 peak depths, the number of scanned lines with any valid
    pixel). See ``fitting.scan_maxima`` for the rule and the position (``peak_centroid_line``)."""
    n_t, n = d.shape
    m = (n_t + stride - 1) // stride
    rows = np.empty(m, dtype=np.int64)
    pos = np.empty(m, dtype=np.float64)
    peaks = np.empty(m, dtype=np.float64)
    count = 0
    n_lines = 0
    for i in range(m):
        r = i * stride
        row = d[r]
        # Branch-free reductions (they vectorise): whether any pixel is valid, the first and last
        # surface-level one, then the deepest value between those and the first position it has.
        n_valid = 0
        first_low = n
        last_low = -1
        for j in range(n):
            v = row[j]
            valid = v > -1.0
            low = valid and v < floor_m
            n_valid += valid
            first_low = min(first_low, j if low else n)
            last_low = max(last_low, j if low else -1)
        if last_low < 0:
            last_low = n - 1
        if n_valid:
            n_lines += 1
        # The deepest value between them from eight running maxima (of finite values the same in any
        # order; a zero is too shallow to count, whatever its sign): no chain of dependent comparisons
        # along the whole line.
        seg = row[first_low + 1:max(last_low, first_low + 1)]
        ns = seg.shape[0]
        m8 = np.full(8, np.float32(-1.0))
        j = 0
        while j + 8 <= ns:
            for q in range(8):
                x = seg[j + q]
                m8[q] = x if x > m8[q] else m8[q]
            j += 8
        best = np.float32(-1.0)
        for q in range(8):
            best = max(best, m8[q])
        while j < ns:
            best = max(best, seg[j])
            j += 1
        if not best >= floor_m:
            continue
        idx = first_low + 1
        while row[idx] != best:
            idx += 1
        rows[count] = i
        pos[count] = peak_centroid_line(d, r, idx, best, k, run_level, run_factor)
        peaks[count] = best
        count += 1
    return rows[:count], pos[:count], peaks[:count], n_lines


@numba.njit(**_JIT)
def peak_centroid_line(d, r, idx, peak, k, run_level, run_factor):  # pragma: no cover - compiled
    """Sub-pixel position along scan line ``d[r]`` of the peak at ``idx`` of height ``peak`` (float32):
    the centroid of the part above half the peak, over ``k`` positions either side and the contiguous run
    around ``idx`` above ``run_level`` x the peak (followed up to 3 k, then ``run_factor`` x k, positions
    while it reaches the window's edge). Positions in ``d``'s columns."""
    n = d.shape[1]
    half = np.float32(0.5) * peak
    level = np.float32(run_level) * peak
    big = k
    out = 0.0
    for stage in range(3):
        if stage == 1:
            big = 3 * k
        elif stage == 2:
            big = run_factor * k
        # The run of positions above the level, followed outwards from the peak up to ``big``.
        right = 0
        while right < big and idx + right + 1 < n and d[r, idx + right + 1] >= level:
            right += 1
        left = 0
        while left < big and idx - left - 1 >= 0 and d[r, idx - left - 1] >= level:
            left += 1
        if big > k:
            reach = right == big or left == big
            a, b = idx - max(left, k), idx + max(right, k)
        else:
            # Only the window: it reaches when a position at its edge lies above the level.
            reach = ((idx + k < n and d[r, idx + k] >= level)
                     or (idx - k >= 0 and d[r, idx - k] >= level))
            a, b = idx - k, idx + k
        num = 0.0
        den = 0.0
        for j in range(max(a, 0), min(b, n - 1) + 1):
            wt = d[r, j] - half
            if wt > 0:
                num += np.float64(wt) * j
                den += wt
        out = num / max(den, 1e-12)
        if not reach:
            break
    return out


@numba.njit(**_JIT)
def cholesky_solve(G, b):  # pragma: no cover - compiled
    """(ok, (k,) x) with ``G x = b`` for the (k, k) symmetric positive definite ``G`` and (k,) ``b`` by a
    Cholesky factorisation; ok is False (x undefined) when ``G`` is not positive definite."""
    k = G.shape[0]
    L = np.zeros((k, k))
    x = np.zeros(k)
    for i in range(k):
        for j in range(i + 1):
            acc = G[i, j]
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            if i == j:
                if not acc > 2.220446049250313e-16:
                    return False, x
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    y = np.zeros(k)
    for i in range(k):
        acc = b[i]
        for m in range(i):
            acc -= L[i, m] * y[m]
        y[i] = acc / L[i, i]
    for i in range(k - 1, -1, -1):
        acc = y[i]
        for m in range(i + 1, k):
            acc -= L[m, i] * x[m]
        x[i] = acc / L[i, i]
    for i in range(k):
        if not np.isfinite(x[i]):
            return False, x
    return True, x


@numba.njit(**_JIT)
def _no_upward_curvature(hpp, hpq, hqq):  # pragma: no cover - compiled
    """The symmetric 2x2 Hessian [[hpp, hpq], [hpq, hqq]] with its positive eigenvalues clipped to zero:
    (changed, hpp, hpq, hqq); changed is False when it has none."""
    mean, half = 0.5 * (hpp + hqq), 0.5 * (hpp - hqq)
    rad = np.sqrt(half * half + hpq * hpq)
    hi, lo = mean + rad, mean - rad
    if hi <= 0.0:
        return False, hpp, hpq, hqq
    if lo >= 0.0:
        return True, 0.0, 0.0, 0.0
    # Only the lower eigenvalue stays: lo * v v^T with v its unit eigenvector.
    if abs(lo - hpp) >= abs(lo - hqq):
        v1, v2 = hpq, lo - hpp
    else:
        v1, v2 = lo - hqq, hpq
    nn = v1 * v1 + v2 * v2
    return True, lo * v1 * v1 / nn, lo * v1 * v2 / nn, lo * v2 * v2 / nn


@numba.njit(**_JIT)
def _fit_height(p, q, h, rows, dome):  # pragma: no cover - compiled
    """(ok, (6,) coefficients) of the least-squares plane (k = 3) or dome (k = 6) ``h = c0 + c1 p + c2 q +
    c3 p^2 + c4 p q + c5 q^2`` through the points where (M,) bool ``rows`` is True, a dome's upward
    curvature clipped to none (and the plane part refitted under the clipped curvature); not ok when
    degenerate (fewer rows than twice the coefficients, or a singular system)."""
    k = 6 if dome else 3
    m = p.shape[0]
    G = np.zeros((k, k))
    b = np.zeros(k)
    a = np.empty(k)
    n = 0
    for i in range(m):
        if not rows[i]:
            continue
        n += 1
        a[0], a[1], a[2] = 1.0, p[i], q[i]
        if dome:
            a[3], a[4], a[5] = p[i] * p[i], p[i] * q[i], q[i] * q[i]
        for j in range(k):
            b[j] += a[j] * h[i]
            for l in range(j + 1):
                G[j, l] += a[j] * a[l]
    out = np.zeros(6)
    if n < 2 * k:
        return False, out
    for j in range(k):
        for l in range(j + 1, k):
            G[j, l] = G[l, j]
    ok, c = cholesky_solve(G, b)
    if not ok:
        return False, out
    out[:k] = c
    if dome:
        changed, cpp, cpq, cqq = _no_upward_curvature(2.0 * c[3], c[4], 2.0 * c[5])
        if changed:
            # A valley is not a top: clip the upward curvature to none and refit the plane part under it
            # (its normal equations: A3^T A3 c3 = A3^T (h - Aq cq)).
            out[3], out[4], out[5] = 0.5 * cpp, cpq, 0.5 * cqq
            rhs = np.empty(3)
            for j in range(3):
                rhs[j] = b[j] - (G[j, 3] * out[3] + G[j, 4] * out[4] + G[j, 5] * out[5])
            ok, c3 = cholesky_solve(np.ascontiguousarray(G[:3, :3]), rhs)
            if not ok:
                return False, out
            out[:3] = c3
    return True, out


@numba.njit(**_JIT)
def trimmed_fit(p, q, h, start, thr_m, dome, rounds):  # pragma: no cover - compiled
    """Trimmed least squares of the plane or dome (see ``_fit_height``) on the (M,) points p, q, h
    (metres, a surface frame) from the inlier mask ``start``: refit on the points within ``thr_m`` until
    the inliers settle, at most ``rounds`` fits. (ok, (6,) coefficients, (M,) inlier mask, (M,) residuals
    h - height); not ok when not even the first fit could be made."""
    m = p.shape[0]
    inl = start.copy()
    new = np.empty(m, dtype=np.bool_)
    r = np.empty(m)
    coef = np.zeros(6)
    have = False
    for _ in range(rounds):
        ok, c = _fit_height(p, q, h, inl, dome)
        if not ok:
            break
        coef = c
        have = True
        same = True
        for i in range(m):
            pi, qi = p[i], q[i]
            r[i] = h[i] - (c[0] + c[1] * pi + c[2] * qi + c[3] * pi * pi + c[4] * pi * qi + c[5] * qi * qi)
            new[i] = abs(r[i]) < thr_m
            same = same and new[i] == inl[i]
        if same:
            return True, coef, inl, r
        inl[:] = new
    if not have:
        return False, coef, inl, r
    c = coef
    for i in range(m):
        pi, qi = p[i], q[i]
        r[i] = h[i] - (c[0] + c[1] * pi + c[2] * qi + c[3] * pi * pi + c[4] * pi * qi + c[5] * qi * qi)
        inl[i] = abs(r[i]) < thr_m
    return True, coef, inl, r


@numba.njit(**_JIT)
def fit_grid(depth, valid, xn, yn, step, scale, jump_limit):  # pragma: no cover - compiled
    """The surface fit's points: every ``step``-th pixel (rows and columns) of the box where (h, w) bool
    ``valid``, in row-major order. ((3, M) float64 rows x z, y z, z: camera frame, metres, with z the raw
    (h, w) uint16 ``depth`` times ``scale`` in float32 and x / y the float32 normalised coordinates, (1, w)
    or (h, w) and (h, 1) or (h, w); (M,) bool: no valid pixel 2 px away (up, down, left, right, clipped at
    the box's border) differs from it by more than ``jump_limit`` raw units.)"""
    h, w = depth.shape
    rows = (h + step - 1) // step
    cols = (w + step - 1) // step
    n = 0
    for i in range(rows):
        for j in range(cols):
            if valid[i * step, j * step]:
                n += 1
    P = np.empty((3, n))
    smooth = np.empty(n, dtype=np.bool_)
    fs = np.float32(scale)
    x_rows, y_cols = xn.shape[0] > 1, yn.shape[1] > 1
    k = 0
    for i in range(rows):
        y = i * step
        for j in range(cols):
            x = j * step
            if not valid[y, x]:
                continue
            d = depth[y, x]
            z = np.float64(np.float32(d) * fs)
            xx = xn[y, x] if x_rows else xn[0, x]
            yy = yn[y, x] if y_cols else yn[y, 0]
            P[0, k] = xx * z
            P[1, k] = yy * z
            P[2, k] = z
            ok = True
            for nb in (depth[y, min(x + 2, w - 1)], depth[y, max(x - 2, 0)],
                       depth[min(y + 2, h - 1), x], depth[max(y - 2, 0), x]):
                if nb != 0 and abs(np.int64(nb) - np.int64(d)) > jump_limit:
                    ok = False
            smooth[k] = ok
            k += 1
    return P, smooth


@numba.njit(**_JIT)
def ridge_along(d, si, k, floor_m, deepest_m):  # pragma: no cover - compiled
    """On every scan line i of ``d`` ((n_t, n) float32 deformation, -1 = invalid; a transposed view scans
    columns), the groove's ridge within ``k`` positions of the predicted position ``si[i]`` ((n_t,) int64,
    clipped into the line): ((n_t,) float64 centroid of the window's part above half its deepest value,
    positions in ``d``'s columns; (n_t,) bool: the ridge counts, see ``fitting.extend_along``)."""
    n_t, n = d.shape
    pos = np.empty(n_t)
    ok = np.empty(n_t, dtype=np.bool_)
    f = np.float32
    for i in range(n_t):
        c = si[i]
        peak = f(-np.inf)
        jbest = 0
        for j in range(2 * k + 1):
            x = min(max(c - k + j, 0), n - 1)
            v = d[i, x]
            if v > peak:
                peak, jbest = v, j
        half = f(0.5) * peak
        num = 0.0
        den = 0.0
        for j in range(2 * k + 1):
            x = min(max(c - k + j, 0), n - 1)
            wt = max(d[i, x] - half, f(0.0))
            num += np.float64(wt) * x
            den += wt
        pos[i] = num / max(den, 1e-12)
        centre = d[i, min(max(c, 0), n - 1)]
        flat_bottom = peak - centre < 0.1 * deepest_m
        ok[i] = (c >= 0 and c < n and peak >= floor_m and peak <= 1.5 * deepest_m
                 and (abs(jbest - k) < k or flat_bottom))
    return pos, ok


@numba.njit(**_JIT)
def eroded_convex_aoi(filled, half_widths, depth, y0, x0):  # pragma: no cover - compiled
    """The AOI of a box and its depth: ((h, w) bool: the (h, w) uint8 0/1 fill of a convex polygon, eroded
    by a symmetric structuring element given as ``half_widths`` ((2r + 1,) int64: the half-width of its run
    of ones in each row, -1 for an empty row; ``cv2.erode`` with a zero border), and where the box's depth
    is not 0; (h, w) a C-contiguous copy of the box's depth; the AOI's pixel count). The box is the (h, w)
    pixels of the (H, W) raw ``depth`` from row y0, column x0 on.

    A convex fill is one run per row, so the erosion is one interval per row (no pass per kernel
    element); a row with a gap (a fill clipped at the border can have one) is checked pixel by pixel
    through the runs of ones either side of each pixel. Each row's run is found from its ends inwards
    (the box is mostly inside the fill), and an empty row counts as one run (of nothing): it empties the
    rows whose erosion reaches it through their intervals alone. The depth is copied row by row in the
    same pass (the kernels that read it per pixel run several times faster on contiguous rows than on a
    view into the frame)."""
    h, w = filled.shape
    r = (half_widths.shape[0] - 1) // 2
    first = np.full(h, w, dtype=np.int64)
    last = np.full(h, -1, dtype=np.int64)
    whole = np.ones(h, dtype=np.bool_)
    for y in range(h):
        row = filled[y]
        a = 0
        while a < w and row[a] == 0:
            a += 1
        if a == w:
            continue
        b = w - 1
        while row[b] == 0:
            b -= 1
        first[y], last[y] = a, b
        # Loops over slices from 0: an index that might be negative costs a wrap-around check per access,
        # which keeps the loop from vectorising.
        seg = row[a:b + 1]
        ones = 0
        for x in range(seg.shape[0]):
            ones += seg[x] != 0
        whole[y] = ones == b - a + 1
    # Ones to the left / right of each pixel including it, for the rows with a gap only (no arrays the
    # size of the box when there is none, as for a fill that lies inside the box).
    gaps = not whole.all()
    left = np.zeros((h, w) if gaps else (1, 1), dtype=np.int32)
    right = np.zeros((h, w) if gaps else (1, 1), dtype=np.int32)
    for y in range(h):
        if not whole[y]:
            run = 0
            for x in range(w):
                run = run + 1 if filled[y, x] else 0
                left[y, x] = run
            run = 0
            for x in range(w - 1, -1, -1):
                run = run + 1 if filled[y, x] else 0
                right[y, x] = run
    out = np.zeros((h, w), dtype=np.bool_)
    box = np.empty((h, w), dtype=depth.dtype)
    count = 0
    for y in range(h):
        src, dst = depth[y0 + y, x0:x0 + w], box[y]
        for x in range(w):
            dst[x] = src[x]
        lo, hi = 0, w - 1
        exact = True
        for dy in range(-r, r + 1):
            hw = half_widths[dy + r]
            if hw < 0:
                continue
            yy = y + dy
            if yy < 0 or yy >= h:
                lo, hi = 1, 0
                break
            lo = max(lo, first[yy] + hw)
            hi = min(hi, last[yy] - hw)
            exact = exact and whole[yy]
        lo, hi = max(lo, 0), min(hi, w - 1)
        if hi < lo:
            continue
        dseg = dst[lo:hi + 1]
        oseg = out[y, lo:hi + 1]
        if exact:
            for i in range(oseg.shape[0]):
                oseg[i] = dseg[i] != 0
                count += oseg[i]
            continue
        for i in range(oseg.shape[0]):
            x = lo + i
            ok = dseg[i] != 0
            if ok:
                for dy in range(-r, r + 1):
                    hw = half_widths[dy + r]
                    yy = y + dy
                    if hw >= 0 and not whole[yy] and (left[yy, x] <= hw or right[yy, x] <= hw):
                        ok = False
                        break
            oseg[i] = ok
            count += ok
    return out, box, count


@numba.njit(**_JIT)
def frame_from_normal(n):  # pragma: no cover - compiled
    """(3, 3) columns e1, e2, n: a right-handed frame whose third axis is the (3,) normal ``n`` made unit."""
    s = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    n0, n1, n2 = n[0] / s, n[1] / s, n[2] / s
    r0, r1, r2 = (1.0, 0.0, 0.0) if abs(n0) < 0.9 else (0.0, 1.0, 0.0)
    d = r0 * n0 + r1 * n1 + r2 * n2
    e0, e1, e2 = r0 - d * n0, r1 - d * n1, r2 - d * n2
    s = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    e0, e1, e2 = e0 / s, e1 / s, e2 / s
    out = np.empty((3, 3))
    out[0, 0], out[1, 0], out[2, 0] = e0, e1, e2
    out[0, 1], out[1, 1], out[2, 1] = n1 * e2 - n2 * e1, n2 * e0 - n0 * e2, n0 * e1 - n1 * e0
    out[0, 2], out[1, 2], out[2, 2] = n0, n1, n2
    return out


@numba.njit(**_JIT)
def surface_points(p, q, R, origin, coef):  # pragma: no cover - compiled
    """(N, 3) camera-frame points of the height field ``h = coef . (1, p, q, p^2, p q, q^2)`` over the (N,)
    (p, q) of the surface frame R (3, 3; columns e1, e2, n) with origin ``origin`` (3,), metres."""
    m = p.shape[0]
    out = np.empty((m, 3))
    for i in range(m):
        pi, qi = p[i], q[i]
        hi = coef[0] + coef[1] * pi + coef[2] * qi + coef[3] * pi * pi + coef[4] * pi * qi + coef[5] * qi * qi
        for k in range(3):
            out[i, k] = R[k, 0] * pi + R[k, 1] * qi + R[k, 2] * hi + origin[k]
    return out


@numba.njit(**_JIT)
def surface_normals(p, q, R, coef):  # pragma: no cover - compiled
    """(N, 3) unit normals (out of the object) of that height field over (N,) (p, q), camera frame."""
    m = p.shape[0]
    out = np.empty((m, 3))
    for i in range(m):
        hp = coef[1] + 2.0 * coef[3] * p[i] + coef[4] * q[i]
        hq = coef[2] + coef[4] * p[i] + 2.0 * coef[5] * q[i]
        x = -hp * R[0, 0] - hq * R[0, 1] + R[0, 2]
        y = -hp * R[1, 0] - hq * R[1, 1] + R[1, 2]
        z = -hp * R[2, 0] - hq * R[2, 1] + R[2, 2]
        s = np.sqrt(x * x + y * y + z * z)
        out[i, 0], out[i, 1], out[i, 2] = x / s, y / s, z / s
    return out


@numba.njit(**_JIT)
def surface_intersect(rays, below, R, origin, coef, steps):  # pragma: no cover - compiled
    """(N, 3) where the (N, 3) rays (z = 1, camera frame) meet that height field lowered by (N,) ``below``
    (metres): ``steps`` Newton steps on the ray parameter from where they meet the plane h = c0 - below."""
    m = rays.shape[0]
    out = np.empty((m, 3))
    o_p = -(origin[0] * R[0, 0] + origin[1] * R[1, 0] + origin[2] * R[2, 0])
    o_q = -(origin[0] * R[0, 1] + origin[1] * R[1, 1] + origin[2] * R[2, 1])
    o_h = -(origin[0] * R[0, 2] + origin[1] * R[1, 2] + origin[2] * R[2, 2])
    c = coef
    for i in range(m):
        x, y, z = rays[i, 0], rays[i, 1], rays[i, 2]
        rp = x * R[0, 0] + y * R[1, 0] + z * R[2, 0]
        rq = x * R[0, 1] + y * R[1, 1] + z * R[2, 1]
        rh = x * R[0, 2] + y * R[1, 2] + z * R[2, 2]
        d = below[i]
        t = (c[0] - d - o_h) / rh
        for _ in range(steps):
            p = o_p + t * rp
            q = o_q + t * rq
            height = c[0] + c[1] * p + c[2] * q + c[3] * p * p + c[4] * p * q + c[5] * q * q
            g = o_h + t * rh - (height - d)
            dg = rh - ((c[1] + 2 * c[3] * p + c[4] * q) * rp + (c[2] + c[4] * p + 2 * c[5] * q) * rq)
            t = t - g / dg
        out[i, 0], out[i, 1], out[i, 2] = x * t, y * t, z * t
    return out


@numba.njit(**_JIT)
def inward_normals(poly):  # pragma: no cover - compiled
    """(K, 2) unit inward normal of each edge ``poly[i] -> poly[i + 1]`` of the convex polygon (K, 2)."""
    k = poly.shape[0]
    cx, cy = 0.0, 0.0
    for j in range(k):
        cx += poly[j, 0]
        cy += poly[j, 1]
    cx, cy = cx / k, cy / k
    out = np.empty((k, 2))
    for j in range(k):
        ex = poly[(j + 1) % k, 0] - poly[j, 0]
        ey = poly[(j + 1) % k, 1] - poly[j, 1]
        length = max(np.sqrt(ex * ex + ey * ey), 1e-12)
        nx, ny = -ey / length, ex / length
        sign = 1.0 if (cx - poly[j, 0]) * nx + (cy - poly[j, 1]) * ny >= 0 else -1.0
        out[j, 0], out[j, 1] = nx * sign, ny * sign
    return out


@numba.njit(**_JIT)
def inside_polygon_m(points, R, origin, poly, inward, grow):  # pragma: no cover - compiled
    """(N,) how far each (N, 3) camera-frame point lies inside the convex polygon (K, 2) ``poly`` in the
    (p, q) plane of the surface frame (R, origin), with (K, 2) unit inward edge normals ``inward``, plus
    ``grow`` (metres; negative outside): the least distance to an edge's line."""
    m, k = points.shape[0], poly.shape[0]
    out = np.empty(m)
    off = np.empty(k)
    for j in range(k):
        off[j] = poly[j, 0] * inward[j, 0] + poly[j, 1] * inward[j, 1]
    for i in range(m):
        x, y, z = points[i, 0] - origin[0], points[i, 1] - origin[1], points[i, 2] - origin[2]
        p = x * R[0, 0] + y * R[1, 0] + z * R[2, 0]
        q = x * R[0, 1] + y * R[1, 1] + z * R[2, 1]
        best = np.inf
        for j in range(k):
            best = min(best, p * inward[j, 0] + q * inward[j, 1] - off[j])
        out[i] = best + grow
    return out


@numba.njit(**_JIT)
def poly_fit(t, s, degree):  # pragma: no cover - compiled
    """Least squares ``s = sum_k coef[k] u^k`` with ``u = (t - c) / h`` over the (N,) float64 ``t``, ``s``
    (c their mean, h max(the largest |t - c|, 1)): the normal equations (diagonal + 1e-12) by Cholesky.
    (c, h, ok, (degree + 1,) coef, the (k, k) system and its (k,) right-hand side); ok is False (coef
    undefined) when the system is not positive definite."""
    n = t.shape[0]
    c = 0.0
    for i in range(n):
        c += t[i]
    c = c / n
    h = 0.0
    for i in range(n):
        h = max(h, abs(t[i] - c))
    h = max(h, 1.0)
    k = degree + 1
    G = np.zeros((k, k))
    b = np.zeros(k)
    v = np.empty(k)
    for i in range(n):
        u = (t[i] - c) / h
        v[0] = 1.0
        for j in range(1, k):
            v[j] = u if j == 1 else v[j - 1] * u
        for j in range(k):
            b[j] += v[j] * s[i]
            for m in range(k):
                G[j, m] += v[j] * v[m]
    for j in range(k):
        G[j, j] += 1e-12
    ok, coef = cholesky_solve(G, b)
    return c, h, ok, coef, G, b


@numba.njit(**_JIT)
def poly_eval(t, c, h, coef):  # pragma: no cover - compiled
    """(N,) ``sum_k coef[k] u^k`` at ``u = (t - c) / h`` for the (N,) float64 ``t``, by Horner's scheme."""
    n, k = t.shape[0], coef.shape[0]
    out = np.empty(n)
    for i in range(n):
        u = (t[i] - c) / h
        if k == 1:
            out[i] = coef[0]
            continue
        acc = u * coef[k - 1] + coef[k - 2]
        for j in range(k - 3, -1, -1):
            acc = acc * u + coef[j]
        out[i] = acc
    return out


@numba.njit(**_JIT)
def line_pair_scores(t, s, i, j, thr):  # pragma: no cover - compiled
    """RANSAC's hypotheses: the line ``s = a t + b`` through each pair of the (N,) points (t, s) indexed by
    (K,) ``i``, ``j`` (pairs with equal t skipped), scored as its points within ``thr`` less 1e-3 x its
    residuals (clipped at ``thr``) over ``thr``. (any pair used, the best score (the first on a tie), (N,)
    absolute residuals of the best line)."""
    n, m = t.shape[0], i.shape[0]
    res = np.empty(n)
    best_res = np.empty(n)
    best = -np.inf
    used = False
    for k in range(m):
        dt = t[j[k]] - t[i[k]]
        if dt == 0:
            continue
        used = True
        a = (s[j[k]] - s[i[k]]) / dt
        b = s[i[k]] - a * t[i[k]]
        count = 0
        clipped = 0.0
        for x in range(n):
            r = abs(s[x] - (a * t[x] + b))
            res[x] = r
            count += r < thr
            clipped += min(r, thr)
        score = count - 1e-3 * clipped / thr
        if score > best:
            best = score
            best_res[:] = res
    return used, best, best_res


@numba.njit(**_JIT)
def hull_candidates(pq, rows):  # pragma: no cover - compiled
    """(K, 2) float32: the points (pq[0, i], pq[1, i]) (float64, rounded to float32) where (M,) bool
    ``rows``, less those strictly inside the octagon of their extreme points along x, y, x + y and x - y
    (which are inside the convex hull and no corner of it): the hull of the rest is the hull of all."""
    m = pq.shape[1]
    n = 0
    for i in range(m):
        n += rows[i]
    pts = np.empty((n, 2), dtype=np.float32)
    k = 0
    for i in range(m):
        if rows[i]:
            pts[k, 0], pts[k, 1] = np.float32(pq[0, i]), np.float32(pq[1, i])
            k += 1
    if n < 9:
        return pts
    # The extremes in counter-clockwise order: max x, max x + y, max y, max y - x, min x, min x + y,
    # min y, max x - y.
    ext = np.zeros(8, dtype=np.int64)
    best = np.full(8, -np.inf)
    for i in range(n):
        x, y = np.float64(pts[i, 0]), np.float64(pts[i, 1])
        # Written out (a tuple indexed in a loop costs several times more).
        if x > best[0]:
            best[0], ext[0] = x, i
        if x + y > best[1]:
            best[1], ext[1] = x + y, i
        if y > best[2]:
            best[2], ext[2] = y, i
        if y - x > best[3]:
            best[3], ext[3] = y - x, i
        if -x > best[4]:
            best[4], ext[4] = -x, i
        if -x - y > best[5]:
            best[5], ext[5] = -x - y, i
        if -y > best[6]:
            best[6], ext[6] = -y, i
        if x - y > best[7]:
            best[7], ext[7] = x - y, i
    # The octagon's edges between distinct extremes: each one's start and direction, once.
    ax, ay = np.empty(8), np.empty(8)
    dx, dy = np.empty(8), np.empty(8)
    edges = 0
    for e in range(8):
        a, b = ext[e], ext[(e + 1) % 8]
        if a == b:
            continue
        ax[edges], ay[edges] = np.float64(pts[a, 0]), np.float64(pts[a, 1])
        dx[edges], dy[edges] = np.float64(pts[b, 0]) - ax[edges], np.float64(pts[b, 1]) - ay[edges]
        edges += 1
    keep = np.ones(n, dtype=np.bool_)
    if edges >= 3:
        for i in range(n):
            x, y = np.float64(pts[i, 0]), np.float64(pts[i, 1])
            inside = True
            for e in range(edges):
                # Strictly left of every edge by more than rounding (a point on an edge is kept).
                if dx[e] * (y - ay[e]) - dy[e] * (x - ax[e]) <= 1e-15:
                    inside = False
                    break
            keep[i] = not inside
    out = np.empty((int(keep.sum()), 2), dtype=np.float32)
    k = 0
    for i in range(n):
        if keep[i]:
            out[k, 0], out[k, 1] = pts[i, 0], pts[i, 1]
            k += 1
    return out


@numba.njit(**_JIT)
def poly_solve(t, s, degree):  # pragma: no cover - compiled
    """``poly_fit``'s polynomial: (c, h, (degree + 1,) coef); where the normal equations are not positive
    definite (fewer distinct t than coefficients), their least-squares solution (numpy's default cut-off)."""
    c, h, ok, coef, G, b = poly_fit(t, s, degree)
    if not ok:
        coef = np.linalg.lstsq(G, b, rcond=2.220446049250313e-16 * G.shape[0])[0]
    return c, h, coef


@numba.njit(**_JIT)
def grow_poly(t, s, start, degree, thr, refits):  # pragma: no cover - compiled
    """The degree-``degree`` polynomial (``poly_solve``) through the (N,) points where ``start``, refitted on
    the points within ``thr`` of it until they settle (at most ``refits`` refits; it stops when a refit
    would take the same points, or no more than degree + 1): (c, h, coef, (N,) inlier mask, (N,) residuals
    poly(t) - s)."""
    n = t.shape[0]
    inl = start.copy()
    new = np.empty(n, dtype=np.bool_)
    c, h, coef = poly_solve(t[inl], s[inl], degree)
    for _ in range(refits):
        r = poly_eval(t, c, h, coef)
        count = 0
        same = True
        for i in range(n):
            r[i] -= s[i]
            new[i] = abs(r[i]) < thr
            count += new[i]
            same = same and new[i] == inl[i]
        if count <= degree + 1 or same:
            return c, h, coef, new.copy(), r
        c, h, coef = poly_solve(t[new], s[new], degree)
        inl[:] = new
    r = poly_eval(t, c, h, coef)
    for i in range(n):
        r[i] -= s[i]
        new[i] = abs(r[i]) < thr
    return c, h, coef, new, r


@numba.njit(**_JIT)
def _std(v):  # pragma: no cover - compiled
    """``np.std`` of the (n,) float64 ``v`` (n >= 1), with numpy's sums."""
    d = v - numpy_sum(v) / v.shape[0]
    return np.sqrt(numpy_sum(d * d) / v.shape[0])


@numba.njit(**_JIT)
def _linspace(lo, hi, num):  # pragma: no cover - compiled
    """``np.linspace(lo, hi, num)`` (num >= 2), its arithmetic."""
    div = num - 1
    delta = hi - lo
    step = delta / div
    out = np.empty(num)
    for i in range(num):
        out[i] = (i / div * delta if step == 0 else i * step) + lo
    out[num - 1] = hi
    return out


@numba.njit(**_JIT)
def curve_fits(t, s, inl, thr, min_points, max_degree, curves, sigma_floor, min_sagitta):  # pragma: no cover
    """The line or curve through the (N,) points (t, s) from RANSAC's inlier mask ``inl`` (see ``fitting``
    steps 1-2): the line refitted by least squares on its points within ``thr`` twice; when at least
    ``min_points`` agree, the polynomials from degree 1 up, each grown (``grow_poly``, three refits) from
    the previous degree's inliers; with ``curves`` degrees 2..``max_degree`` are tried while each lowers
    the robust BIC ``sum(min(r^2, thr^2)) / sigma^2 + (degree + 1) ln(N)`` (sigma the quadratic fit's
    inlier residual scale, at least ``sigma_floor``), and a curve that deviates from the straight line by
    less than ``min_sagitta`` over its inliers' span (50 samples) is the line.

    Returns (ok: the line could be refitted, the number of points agreeing with it, degree, c, h,
    (degree + 1,) coef of the chosen polynomial (``poly_solve``'s form), (N,) its inlier mask); degree 0
    when fewer than ``min_points`` agree (the rest undefined)."""
    n = t.shape[0]
    none = np.zeros(1)
    for _ in range(2):
        if inl.sum() < 2:
            return False, 0, 0, 0.0, 1.0, none, inl
        c, h, coef = poly_solve(t[inl], s[inl], 1)
        inl = np.abs(poly_eval(t, c, h, coef) - s) < thr
    n_agree = inl.sum()
    if n_agree < min_points:
        return True, n_agree, 0, 0.0, 1.0, none, inl
    c1, h1, coef1, inl1, r1 = grow_poly(t, s, inl, 1, thr, 3)
    degree, c, h, coef, best_inl = 1, c1, h1, coef1, inl1
    if curves and max_degree >= 2 and inl1.sum() > 5:
        cd, hd, coefd, inld, rd = grow_poly(t, s, inl1, 2, thr, 3)
        sigma = max(_std(rd[inld]), sigma_floor)
        best = _robust_criterion(r1, thr, sigma, 2, n)
        for deg in range(2, max_degree + 1):
            if deg > 2:
                # The previous degree was chosen (the loop stops at the first that is not).
                if inld.sum() <= deg + 3:
                    break
                cd, hd, coefd, inld, rd = grow_poly(t, s, inld, deg, thr, 3)
            crit = _robust_criterion(rd, thr, sigma, deg + 1, n)
            if crit >= best:
                break
            best, degree, c, h, coef, best_inl = crit, deg, cd, hd, coefd, inld
    if degree > 1:
        span = t[best_inl]
        t_span = _linspace(span.min(), span.max(), 50)
        sagitta = np.abs(poly_eval(t_span, c, h, coef) - poly_eval(t_span, c1, h1, coef1)).max()
        if sagitta < min_sagitta:
            degree, c, h, coef, best_inl = 1, c1, h1, coef1, inl1
    return True, n_agree, degree, c, h, coef, best_inl


@numba.njit(**_JIT)
def run_around(ok, lo, hi):  # pragma: no cover - compiled
    """[new_lo, new_hi]: the span [lo, hi] widened over the (n,) bool ``ok`` entries next to it on both
    sides (up to the first False beyond it, or the ends)."""
    n = ok.shape[0]
    new_lo = lo
    while new_lo > 0 and ok[new_lo - 1]:
        new_lo -= 1
    new_hi = hi
    while new_hi < n - 1 and ok[new_hi + 1]:
        new_hi += 1
    return new_lo, new_hi


@numba.njit(**_JIT)
def strong_maxima(value_m, t, s):  # pragma: no cover - compiled
    """The maxima at least half as deep as their median (``fitting.fit_line``) of the (N,) float64 maxima
    ``value_m`` (N >= 1) at (t, s): ((K,) t, (K,) s, (K,) int64 their indices)."""
    floor = 0.5 * _median(value_m)
    n = value_m.shape[0]
    idx = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(n):
        if value_m[i] >= floor:
            idx[k] = i
            k += 1
    idx = idx[:k]
    return t[idx], s[idx], idx


@numba.njit(**_JIT)
def fitted_curve(t, s, inl, strong_idx, n_maxima, thr, min_points, max_degree, curves, sigma_floor,
                 min_sagitta):  # pragma: no cover - compiled
    """``fitting.fit_line`` past RANSAC: ``curve_fits`` on the (K,) strong maxima (t, s) from RANSAC's
    inlier mask ``inl``, then the chosen polynomial sampled on every integer scan index over its inliers'
    span. ``strong_idx`` ((K,) int64) are the strong maxima's indices among all ``n_maxima``.

    Returns (status: 0 fitted, 1 fewer than ``min_points`` agree with the line, 2 fewer than that are the
    chosen polynomial's inliers; the points agreeing with the line (0 when it could not be refitted); the
    inliers' count; degree, c, h, (degree + 1,) coef (``poly_solve``'s form); (K,) inlier mask; (M,) ts
    the integer scan indices from the inliers' first to their last; (M,) the polynomial at ts; the rms of
    its residuals at its inliers; (n_maxima,) bool: the inliers among all maxima). Past status 0 the
    samples are empty."""
    ok, got, degree, c, h, coef, inl = curve_fits(t, s, inl, thr, min_points, max_degree, curves,
                                                  sigma_floor, min_sagitta)
    if not ok:
        got = 0
    n_inl = inl.sum()
    empty = np.empty(0)
    inliers = np.zeros(n_maxima, dtype=np.bool_)
    if got < min_points:
        return 1, got, n_inl, degree, c, h, coef, inl, empty, empty, 0.0, inliers
    if n_inl < min_points:
        return 2, got, n_inl, degree, c, h, coef, inl, empty, empty, 0.0, inliers
    t_in = t[inl]
    ts = np.arange(np.ceil(t_in.min()), np.floor(t_in.max()) + 1.0)
    ss = poly_eval(ts, c, h, coef)
    r = poly_eval(t_in, c, h, coef) - s[inl]
    rms = np.sqrt(numpy_sum(r * r) / r.shape[0])
    for i in range(inl.shape[0]):
        if inl[i]:
            inliers[strong_idx[i]] = True
    return 0, got, n_inl, degree, c, h, coef, inl, ts, ss, rms, inliers


@numba.njit(**_JIT)
def support_depths(value_m, inliers, window, percentile):  # pragma: no cover - compiled
    """The median and the robust deepest value (``robust_deepest``) of the (N,) float64 maxima ``value_m``
    (metres) where the (N,) bool ``inliers`` (at least one)."""
    v = value_m[inliers]
    return _median(v), robust_deepest(v, window, percentile)


@numba.njit(**_JIT)
def ridge_span(d, s_pred, t, s, t0, s0, k, floor_m, deepest_m):  # pragma: no cover - compiled
    """``fitting.extend_along``'s ridge: on every scan line of ``d`` ((n_t, n) float32, -1 = invalid; a
    transposed view scans columns; ``t0`` / ``s0`` the box's first scan line / position, full-image) the
    ridge within ``k`` of the (n_t,) float64 predicted positions ``s_pred`` (full-image; ``ridge_along``),
    and the span of the curve's (M,) samples ``s`` at the consecutive scan lines ``t`` widened over the
    lines next to it where the ridge counts (``run_around``). (widened; (M',) the widened span's scan
    lines; the samples followed by the ridge's points on the lines added, (F,) t and (F,) s; when not
    widened: t, t, s.)"""
    n_t = d.shape[0]
    si = np.empty(n_t, dtype=np.int64)
    for i in range(n_t):
        si[i] = np.int64(np.rint(s_pred[i])) - s0
    s_meas, ok = ridge_along(d, si, k, floor_m, deepest_m)
    m = t.shape[0]
    lo, hi = np.int64(t[0] - t0), np.int64(t[m - 1] - t0)
    new_lo, new_hi = run_around(ok, lo, hi)
    if new_lo >= lo and new_hi <= hi:
        return False, t, t, s
    n_fit = m + (lo - new_lo) + (new_hi - hi)
    t_fit = np.empty(n_fit)
    s_fit = np.empty(n_fit)
    t_fit[:m], s_fit[:m] = t, s
    j = m
    for lines in ((new_lo, lo), (hi + 1, new_hi + 1)):
        for i in range(lines[0], lines[1]):
            t_fit[j], s_fit[j] = np.float64(t0 + i), s_meas[i] + s0
            j += 1
    ts = np.empty(new_hi - new_lo + 1)
    for i in range(new_lo, new_hi + 1):
        ts[i - new_lo] = np.float64(t0 + i)
    return True, ts, t_fit, s_fit


@numba.njit(**_JIT)
def extend_poly(d, t, s, c, h, coef, degree, t0, s0, k, floor_m, deepest_m):  # pragma: no cover - compiled
    """``fitting.extend_along`` for a polynomial (c, h, coef) sampled at the (M,) consecutive integer scan
    lines ``t`` (full-image) as ``s``: the ridge next to it followed (``ridge_span``) and, when that widens
    the span, the polynomial of the same degree (at least 1) refitted through the samples and the ridge's
    new points. (widened, c, h, coef, (M',) scan lines, (M',) the polynomial there)."""
    n_t = d.shape[0]
    t_all = np.empty(n_t)
    for i in range(n_t):
        t_all[i] = np.float64(t0 + i)
    widened, ts, t_fit, s_fit = ridge_span(d, poly_eval(t_all, c, h, coef), t, s, t0, s0, k, floor_m, deepest_m)
    if not widened:
        return False, c, h, coef, t, s
    c2, h2, coef2 = poly_solve(t_fit, s_fit, max(1, degree))
    return True, c2, h2, coef2, ts, poly_eval(ts, c2, h2, coef2)


@numba.njit(**_JIT)
def plane_inliers(P, abc, thr_m):  # pragma: no cover - compiled
    """(M,) bool: the (3, M) camera-frame points (rows x, y, z, metres) within ``thr_m`` in depth of the
    plane ``1 / z = abc . (x / z, y / z, 1)``, to first order: |(x a + y b) w + c - w| < thr w^2, w = 1 / z."""
    m = P.shape[1]
    out = np.empty(m, dtype=np.bool_)
    a, b, c = abc[0], abc[1], abc[2]
    for i in range(m):
        w = 1.0 / P[2, i]
        out[i] = abs((P[0, i] * a + P[1, i] * b) * w + c - w) < thr_m * w * w
    return out


@numba.njit(**_JIT)
def masked_centre(P, rows):  # pragma: no cover - compiled
    """(3,) the mean of the (3, M) points' columns where (M,) bool ``rows`` (over at least one)."""
    m = P.shape[1]
    out = np.zeros(3)
    n = 0
    for i in range(m):
        if rows[i]:
            n += 1
            out[0] += P[0, i]
            out[1] += P[1, i]
            out[2] += P[2, i]
    n = max(n, 1)
    out[0], out[1], out[2] = out[0] / n, out[1] / n, out[2] / n
    return out


@numba.njit(**_JIT)
def frame_coords(P, R, origin):  # pragma: no cover - compiled
    """(3, M) rows p, q, h: the (3, M) camera-frame points in the frame R (3, 3; columns e1, e2, n) with
    origin ``origin`` (3,), i.e. ``R.T @ (P - origin[:, None])``."""
    m = P.shape[1]
    out = np.empty((3, m))
    for i in range(m):
        x, y, z = P[0, i] - origin[0], P[1, i] - origin[1], P[2, i] - origin[2]
        for j in range(3):
            out[j, i] = x * R[0, j] + y * R[1, j] + z * R[2, j]
    return out


@numba.njit(**_JIT)
def _pairwise_block(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise sum of a[lo:lo + n] for n <= 128: eight accumulators, then the rest in turn."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(**_JIT)
def _pairwise_sum(a, lo, n):  # pragma: no cover - compiled
    """The sum of a[lo:lo + n] in numpy's pairwise order (``np.add.reduce`` of a contiguous float64 vector:
    blocks of at most 128 (``_pairwise_block``), halves (rounded down to a multiple of 8) above), so that it
    is numpy's sum to the bit. The halving runs on an explicit stack: numba's on-disk cache cannot hold a
    recursive function."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    los = np.empty(64, np.int64)
    ns = np.empty(64, np.int64)
    left = np.empty(64)
    phase = np.zeros(64, np.int64)  # 1: the left half is being summed; 2: the right half
    sp = 0
    los[0], ns[0] = lo, n
    while True:
        c_lo, c_n = los[sp], ns[sp]
        if c_n > 128:
            n2 = c_n // 2
            n2 -= n2 % 8
            phase[sp] = 1
            sp += 1
            los[sp], ns[sp], phase[sp] = c_lo, n2, 0
            continue
        value = _pairwise_block(a, c_lo, c_n)
        sp -= 1
        while sp >= 0 and phase[sp] == 2:
            value = left[sp] + value
            sp -= 1
        if sp < 0:
            return value
        left[sp], phase[sp] = value, 2
        n2 = ns[sp] // 2
        n2 -= n2 % 8
        c_lo, c_n = los[sp] + n2, ns[sp] - n2
        sp += 1
        los[sp], ns[sp], phase[sp] = c_lo, c_n, 0


@numba.njit(**_JIT)
def numpy_sum(a):  # pragma: no cover - compiled
    """``float(a.sum())`` of the (n,) float64 ``a`` as numpy sums it (pairwise)."""
    return 0.0 + _pairwise_sum(a, 0, a.shape[0])


@numba.njit(**_JIT)
def _masked_mean(v, rows):  # pragma: no cover - compiled
    """The mean of (M,) ``v`` over the (M,) bool ``rows`` (numpy's sum of the gathered values over their
    count, at least 1)."""
    sel = v[rows]
    return numpy_sum(sel) / max(sel.shape[0], 1)


@numba.njit(**_JIT)
def _median(v):  # pragma: no cover - compiled
    """The median of the (n,) float64 ``v`` (n >= 1; the mean of the two middle ones for an even n)."""
    s = np.sort(v)
    n = s.shape[0]
    k = n // 2
    return s[k] if n % 2 else 0.5 * (s[k - 1] + s[k])


@numba.njit(**_JIT)
def _robust_criterion(r, thr_m, sigma, k, m):  # pragma: no cover - compiled
    """The robust BIC ``sum(min(r^2, thr^2)) / sigma^2 + k ln(m)`` of the (M,) residuals ``r``."""
    t2 = thr_m * thr_m
    c = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        c[i] = min(r[i] * r[i], t2)
    return numpy_sum(c) / (sigma * sigma) + k * np.log(m)


@numba.njit(**_JIT)
def surface_fits(P, start, R, thr_m, rounds, dome, sigma_floor_m):  # pragma: no cover - compiled
    """The surface fit's models on the (3, M) camera-frame points P (rows x, y, z, metres), from the inlier
    mask ``start`` of the seed plane whose frame is R (3, 3; columns e1, e2, n): see ``surface`` steps 2-4.

    In R about the centre of the start inliers: the trimmed plane (``trimmed_fit``, at most ``rounds``
    fits; none from fewer than 10 start inliers), re-centred as its own frame (R_plane, o_plane: origin on
    it at its inliers' centre, normal its own; its height coefficients then all zero), and as
    ``1 / z = abc . (x, y, 1)`` with the number of points within ``thr_m`` of it in depth. With ``dome``:
    the trimmed dome grown from the plane's inliers, re-centred on its normal at its inliers' centre
    (R_dome, o_dome) and fitted again there. Then each model's robust BIC over all M points,
    ``sum(min(r^2, thr^2)) / sigma^2 + k ln(M)`` (k = 3, 6; sigma the MAD scale of the inlier residuals of
    the dome, or of the plane when there is no dome, at least ``sigma_floor_m``).

    Returns (plane ok, R_plane, o_plane, abc, n_near, plane criterion, dome ok, R_dome, o_dome, (6,) dome
    coefficients, dome criterion); not ok: that model could not be fitted (the rest undefined)."""
    m = P.shape[1]
    n_start = 0
    for i in range(m):
        n_start += start[i]
    origin = masked_centre(P, start)
    pqh = frame_coords(P, R, origin)
    p, q, hh = pqh[0], pqh[1], pqh[2]
    zero3 = np.zeros(3)
    eye = np.eye(3)
    if n_start < 10:
        return False, eye, zero3, zero3, 0, 0.0, False, eye, zero3, np.zeros(6), 0.0
    ok_p, coef, inl, r = trimmed_fit(p, q, hh, start, thr_m, False, rounds)
    if not ok_p:
        return False, eye, zero3, zero3, 0, 0.0, False, eye, zero3, np.zeros(6), 0.0
    # The plane in its own frame: origin on it at the inliers' centre, normal its own (exact, no refit).
    pc, qc = _masked_mean(p, inl), _masked_mean(q, inl)
    hc = coef[0] + coef[1] * pc + coef[2] * qc
    o_plane = np.empty(3)
    n_raw = np.empty(3)
    for i in range(3):
        o_plane[i] = origin[i] + (R[i, 0] * pc + R[i, 1] * qc + R[i, 2] * hc)
        n_raw[i] = R[i, 0] * -coef[1] + R[i, 1] * -coef[2] + R[i, 2]
    R_plane = frame_from_normal(n_raw)
    tilt = R_plane[0, 2] * R[0, 2] + R_plane[1, 2] * R[1, 2] + R_plane[2, 2] * R[2, 2]
    r_plane = r * tilt
    # The plane as 1 / z = abc . (x, y, 1): n . X = n . o with n its normal, so abc = n / (n . o).
    n_dot_o = R_plane[0, 2] * o_plane[0] + R_plane[1, 2] * o_plane[1] + R_plane[2, 2] * o_plane[2]
    abc = np.empty(3)
    for i in range(3):
        abc[i] = R_plane[i, 2] / n_dot_o
    near = plane_inliers(P, abc, thr_m)
    n_near = 0
    for i in range(m):
        n_near += near[i]
    ok_d = False
    R_dome, o_dome, coef_d = eye, zero3, np.zeros(6)
    ref, r_ref = inl, r_plane
    if dome:
        got, c1, inl_1, _ = trimmed_fit(p, q, hh, inl, thr_m, True, rounds)
        if got:
            # Re-centre: the frame's normal becomes the dome's normal at its inliers' centre; refit there.
            pcv = np.array([_masked_mean(p, inl_1)])
            qcv = np.array([_masked_mean(q, inl_1)])
            o_d = surface_points(pcv, qcv, R, origin, c1)[0]
            R_d = frame_from_normal(surface_normals(pcv, qcv, R, c1)[0])
            pqh_d = frame_coords(P, R_d, o_d)
            got, c2, inl_2, r2 = trimmed_fit(pqh_d[0], pqh_d[1], pqh_d[2], inl_1, thr_m, True, rounds)
            if got:
                ok_d = True
                R_dome, o_dome, coef_d = R_d, o_d, c2
                ref, r_ref = inl_2, r2
    sel = r_ref[ref]
    sigma = np.nan  # no inliers left: no scale, no criterion prefers the dome
    if sel.shape[0]:
        sigma = max(1.4826 * _median(np.abs(sel - _median(sel))), sigma_floor_m)
    crit_p = _robust_criterion(r_plane, thr_m, sigma, 3, m)
    crit_d = _robust_criterion(r_ref, thr_m, sigma, 6, m) if ok_d else 0.0
    return True, R_plane, o_plane, abc, n_near, crit_p, ok_d, R_dome, o_dome, coef_d, crit_d


@numba.njit(**_JIT)
def surface_outline(P, R, origin, coef, thr_m, below_m, outline_ok):  # pragma: no cover - compiled
    """The fitted surface's figures over all the (3, M) camera-frame fit points, in its frame (R, origin)
    with height coefficients ``coef`` (6,): ((K, 2) float32 hull candidates (``hull_candidates``) of the
    points neither ``thr_m`` above the surface nor ``below_m`` below it, and, unless they are inliers,
    where (M,) bool ``outline_ok``; the number of inliers (|residual| < ``thr_m``); the sum of their
    squared residuals, metres^2)."""
    m = P.shape[1]
    pqh = frame_coords(P, R, origin)
    near = np.empty(m, dtype=np.bool_)
    n_inl = 0
    sumsq = 0.0
    c = coef
    for i in range(m):
        p, q = pqh[0, i], pqh[1, i]
        r = pqh[2, i] - (c[0] + c[1] * p + c[2] * q + c[3] * p * p + c[4] * p * q + c[5] * q * q)
        inl = abs(r) < thr_m
        if inl:
            n_inl += 1
            sumsq += r * r
        near[i] = r < thr_m and r > -below_m and (outline_ok[i] or inl)
    return hull_candidates(pqh, near), n_inl, sumsq


@numba.njit(**_JIT)
def box_indices(uv, x0, y0, w, h):  # pragma: no cover - compiled
    """(N,) int64 column and row indices into the box (x0, y0, w, h) of the (N, 2) pixels (u, v): each
    rounded to the nearest pixel (half to even) and clamped into the box."""
    n = uv.shape[0]
    ui = np.empty(n, dtype=np.int64)
    vi = np.empty(n, dtype=np.int64)
    for i in range(n):
        ui[i] = min(max(np.int64(np.rint(uv[i, 0])) - x0, 0), w - 1)
        vi[i] = min(max(np.int64(np.rint(uv[i, 1])) - y0, 0), h - 1)
    return ui, vi


@numba.njit(**_JIT)
def fill_along(values, ok):  # pragma: no cover - compiled
    """((N,) ``values`` with the entries where (N,) bool ``ok`` is False filled by linear interpolation
    along the line between the nearest ok entries (the first / last ok value beyond them), any ok):
    ``np.interp(i, i[ok], values[ok])``, its arithmetic."""
    n = values.shape[0]
    out = values.copy()
    prev = -1
    for i in range(n):
        if not ok[i]:
            continue
        if prev < 0:
            for j in range(i):
                out[j] = values[i]
        elif i - prev > 1:
            slope = (values[i] - values[prev]) / (i - prev)
            for j in range(prev + 1, i):
                out[j] = slope * (j - prev) + values[prev]
        prev = i
    if prev < 0:
        return out, False
    for j in range(prev + 1, n):
        out[j] = values[prev]
    return out, True


@numba.njit(**_JIT)
def depth_along(depth, ui, vi, scale):  # pragma: no cover - compiled
    """((N,) float64 camera depth (metres) at the box pixels (ui, vi) of the (h, w) raw ``depth`` (``scale``
    metres per unit), the pixels without depth (0) filled along the line (``fill_along``); any had depth)."""
    n = ui.shape[0]
    z = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        raw = depth[vi[i], ui[i]]
        z[i] = np.float64(raw) * scale
        ok[i] = raw > 0
    return fill_along(z, ok)


@numba.njit(**_JIT)
def line_on_face(defo, ui, vi, rays, R, origin, coef, steps, poly, inward, grow, margin_m, above_m, max_gap,
                 fallback_m):  # pragma: no cover - compiled
    """The line's points on the object's top face, for the line's (N,) box pixels (ui, vi) seen along
    (N, 3) ``rays`` (z = 1, camera frame), with the (h, w) float32 deformation map ``defo`` (-1 = no depth)
    and the surface (R, origin, coef; ``steps`` Newton steps, see ``surface_intersect``) whose outline is
    the convex polygon ``poly`` (K, 2) with inward normals ``inward``, grown by ``grow`` (metres).

    Per point: ``d_raw`` the map's value; ``d_line`` that with the points without depth filled along the
    line (``fill_along``; ``fallback_m`` everywhere when none has depth); the point on the surface straight
    above (along the surface frame's normal) the groove's bottom, which lies ``d_line`` below the surface
    along the ray (where the tool meets the object is above the bottom, not where the viewing ray enters
    the surface: seen at an angle those differ by depth x tan(angle), 1.6 mm for a 10 mm groove seen 9 deg
    off); ``ok``: that point lies ``margin_m`` inside the outline and is seen (not more than ``above_m``
    above the surface, and in no run of more than ``max_gap`` points without depth); the unit surface
    normal there. Returns (d_raw, d_line, (N, 3) points, ok, [a, b) the longest run of ok points (the
    first of equal ones; (0, 0) when none), (N, 3) normals)."""
    n = ui.shape[0]
    d_raw = np.empty(n)
    has = np.empty(n, dtype=np.bool_)
    for i in range(n):
        d_raw[i] = np.float64(defo[vi[i], ui[i]])
        has[i] = d_raw[i] > -0.5
    d_line, seen = fill_along(d_raw, has)
    if not seen:
        d_line[:] = fallback_m
    bottom = surface_intersect(rays, d_line, R, origin, coef, steps)
    pqh = frame_coords(np.ascontiguousarray(bottom.T), R, origin)
    pts = surface_points(pqh[0], pqh[1], R, origin, coef)
    inside = inside_polygon_m(pts, R, origin, poly, inward, grow)
    ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ok[i] = inside[i] >= margin_m and not (d_raw[i] > -0.5 and d_raw[i] < -above_m)
    # Runs without depth longer than max_gap end the line.
    i = 0
    while i < n:
        if has[i]:
            i += 1
            continue
        j = i
        while j < n and not has[j]:
            j += 1
        if j - i > max_gap:
            ok[i:j] = False
        i = j
    a, b = 0, 0
    i = 0
    while i < n:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j < n and ok[j]:
            j += 1
        if j - i > b - a:
            a, b = i, j
        i = j
    pqh = frame_coords(np.ascontiguousarray(pts.T), R, origin)
    normals = surface_normals(pqh[0], pqh[1], R, coef)
    return d_raw, d_line, pts, ok, a, b, normals


@numba.njit(**_JIT)
def line_output(t, s, rows, pinhole, rays_in, ppx, ppy, fx, fy, x0, y0, w, h, depth, scale, on_face, defo, R, origin,
                coef, steps, poly, inward, grow, margin_m, above_m, max_gap, fallback_m, min_points, window,
                percentile):  # pragma: no cover - compiled
    """From the fitted line's (N,) samples ``s`` at the scan lines ``t`` (rows scanned: t = v; else t = u)
    to the tracker's output, in one pass: the pixels, their box indices (x0, y0, w, h; ``box_indices``),
    their rays (pinhole: (u - ppx) / fx, (v - ppy) / fy, 1; otherwise the (N, 3) ``rays_in``), with
    ``on_face`` the line on the top face (``line_on_face`` with the (h, w) float32 map ``defo`` and the
    surface R, origin, coef, steps, poly, inward, grow; kept: its longest run of ok points, [a, b)) and its
    robust deepest value (``robust_deepest`` over ``window``), then the
    (h, w) raw ``depth`` (``scale`` m per unit) along the kept pixels (``depth_along``; without any, with
    ``on_face`` the surface's depth along the rays) and the camera-frame points. The rays are
    ``camera_model.normalised_from_pixels``'s arithmetic for a pinhole camera.

    Returns (status: 0 done, 1 fewer than ``min_points`` points on the face, 2 no depth along the line
    (not ``on_face``); the points kept (b - a); (M, 2) pixels (u, v); (M,) their depth, metres; (M, 3)
    camera-frame points on the line at that depth, metres; and with ``on_face`` (else empty): (M,)
    deformation along the line, metres, (M, 3) camera-frame points on the surface above the groove's
    bottom, metres, (M,) bool on the top face, (M, 3) unit normals, camera frame; the robust deepest
    deformation, metres (0 without ``on_face``)). Past status 0 only the count is defined: status 1
    returns empty arrays, status 2 the kept pixels with the rays (z = 1) in place of the points."""
    n = t.shape[0]
    uv = np.empty((n, 2))
    for i in range(n):
        if rows:
            uv[i, 0], uv[i, 1] = s[i], t[i]
        else:
            uv[i, 0], uv[i, 1] = t[i], s[i]
    ui, vi = box_indices(uv, x0, y0, w, h)
    if pinhole:
        rays = np.empty((n, 3))
        for i in range(n):
            rays[i, 0] = (uv[i, 0] - ppx) / fx
            rays[i, 1] = (uv[i, 1] - ppy) / fy
            rays[i, 2] = 1.0
    else:
        rays = rays_in
    a, b = 0, n
    d_line = np.empty(0)
    pts = np.empty((0, 3))
    ok = np.empty(0, dtype=np.bool_)
    normals = np.empty((0, 3))
    deepest = 0.0
    if on_face:
        _, d_line, pts, ok, a, b, normals = line_on_face(defo, ui, vi, rays, R, origin, coef, steps, poly, inward,
                                                         grow, margin_m, above_m, max_gap, fallback_m)
        if b - a < min_points:
            return 1, b - a, uv[:0], d_line[:0], pts[:0], d_line[:0], pts[:0], ok[:0], normals[:0], 0.0
        d_line, pts, ok, normals = d_line[a:b], pts[a:b], ok[a:b], normals[a:b]
        deepest = robust_deepest(d_line, window, percentile)
    uv, ui, vi, rays = uv[a:b], ui[a:b], vi[a:b], rays[a:b]
    z, seen = depth_along(depth, ui, vi, scale)
    if not seen:
        if not on_face:
            return 2, b - a, uv, z, rays, d_line, pts, ok, normals, deepest
        z = surface_intersect(rays, np.zeros(b - a), R, origin, coef, steps)[:, 2].copy()
    cam = np.empty((b - a, 3))
    for i in range(b - a):
        for j in range(3):
            cam[i, j] = rays[i, j] * z[i]
    return 0, b - a, uv, z, cam, d_line, pts, ok, normals, deepest


@numba.njit(**_JIT)
def robust_max(v, window, percentile):  # pragma: no cover - compiled
    """The ``percentile`` (linear interpolation between order statistics, numpy's default) of the running
    median over ``window`` (odd) neighbouring values of the (N,) float64 ``v`` (N >= window, finite)."""
    n = v.shape[0] - window + 1
    running = np.empty(n)
    # The window kept sorted as it slides: the value leaving it is replaced by the one entering, moved
    # to its place (a few values: a library sort's set-up costs more than the work).
    buf = np.empty(window)
    for j in range(window):
        x = v[j]
        k = j
        while k > 0 and buf[k - 1] > x:
            buf[k] = buf[k - 1]
            k -= 1
        buf[k] = x
    running[0] = buf[window // 2]
    for i in range(1, n):
        old, x = v[i - 1], v[i + window - 1]
        p = 0
        while p < window - 1 and buf[p] != old:
            p += 1
        if x >= buf[p]:
            while p < window - 1 and buf[p + 1] < x:
                buf[p] = buf[p + 1]
                p += 1
        else:
            while p > 0 and buf[p - 1] > x:
                buf[p] = buf[p - 1]
                p -= 1
        buf[p] = x
        running[i] = buf[window // 2]
    # The two order statistics the percentile lies between, by selection (no full sort): the lower one
    # partitioned into place, the upper one the least of those after it.
    pos = (n - 1) * percentile / 100.0
    lo = int(np.floor(pos))
    part = np.partition(running, lo)
    below = part[lo]
    above = below
    if lo + 1 < n:
        above = part[lo + 1]
        for i in range(lo + 2, n):
            above = min(above, part[i])
    return below + (pos - lo) * (above - below)


@numba.njit(**_JIT)
def robust_deepest(v, window, percentile):  # pragma: no cover - compiled
    """The deepest of the (N,) float64 values along a line, robustly: ``robust_max`` over ``window``
    neighbours; the median when there are fewer than ``window``, 0 for none."""
    n = v.shape[0]
    if n >= window:
        return robust_max(v, window, percentile)
    return _median(v) if n > 0 else 0.0


@numba.njit(**_JIT)
def smooth_line(t_new, s_new, t_old, s_old, alpha, max_jump):  # pragma: no cover - compiled
    """The exponential moving average of a line (positions ``s`` at ascending, unique scan indices ``t``)
    with the previous one, on the scan lines both share: ((N,) ``alpha s_new + (1 - alpha) s_old`` there,
    ``s_new`` elsewhere; whether it applied: they share at least half of the new line's scan lines and the
    mean move over them is at most ``max_jump``)."""
    n, m = t_new.shape[0], t_old.shape[0]
    i_new = np.empty(min(n, m), dtype=np.int64)
    i_old = np.empty(min(n, m), dtype=np.int64)
    k = 0
    a, b = 0, 0
    while a < n and b < m:
        if t_new[a] < t_old[b]:
            a += 1
        elif t_new[a] > t_old[b]:
            b += 1
        else:
            i_new[k], i_old[k] = a, b
            k += 1
            a += 1
            b += 1
    out = s_new.copy()
    if k == 0 or k < 0.5 * n:
        return out, False
    move = 0.0
    for j in range(k):
        move += abs(s_new[i_new[j]] - s_old[i_old[j]])
    if not move / k <= max_jump:
        return out, False
    for j in range(k):
        out[i_new[j]] = alpha * s_new[i_new[j]] + (1.0 - alpha) * s_old[i_old[j]]
    return out, True


def float_vector(values: np.ndarray) -> np.ndarray:
    """(N,) C-contiguous float64 of ``values``: the one type the kernels' 1-D float arguments are compiled
    for (see warm_up)."""
    return np.ascontiguousarray(values, dtype=np.float64).reshape(-1)


def writable(a: np.ndarray) -> np.ndarray:
    """``a`` itself, or a copy when it is read-only (a frame decoded straight from a buffer): numba
    compiles a kernel apart for read-only arrays, and ``warm_up`` prepares the writable ones only."""
    return a if a.flags.writeable else a.copy()


_warm = False


def warm_up() -> float:
    """Load (from the on-disk cache) or compile every kernel for the types the tracker passes; returns
    the seconds it took (0 once done). ``Tracker()`` calls it: the cost lands before the first frame."""
    global _warm
    if _warm:
        return 0.0
    t0 = time.perf_counter()
    rgb = np.zeros((4, 4, 3), np.uint8)
    dlo, dhi, _ = white_tables((0, 0, 0), (179, 255, 255))
    for view in (rgb, rgb[::2, ::2]):
        white_mask(view, dlo, dhi, True, 0, 179, HSV_HDIV)
    # Detection: the target's box is a view into the frame, or a contiguous one (the whole frame, a copy).
    labels = np.ones((2, 2), np.int32)
    coarse_target(labels, 2, np.zeros((2, 2), np.uint8), 2.0, 2.0, 4, 4, 1.0, True)
    for view in (rgb, rgb[1:, 1:]):
        first, last = target_rows(view, dlo, dhi, True, 0, 179, HSV_HDIV, np.zeros(1, np.int64), labels, 1, 0, 0,
                                  2.0, 2.0)
        rows_hull(first, last)
    # The box's depth is a view into the frame; a box as wide as the frame is a contiguous one.
    depths = (np.ones((4, 8), np.uint16)[:, 2:6], np.ones((4, 4), np.uint16))
    valid = np.ones((4, 4), bool)
    grids = ((np.zeros((1, 4), np.float32), np.zeros((4, 1), np.float32)),
             (np.zeros((4, 4), np.float32), np.zeros((4, 4), np.float32)))
    for depth in depths:
        for xn, yn in grids:
            deformation_map(depth, valid, xn, yn, np.zeros(3), 0.0, True, np.eye(3), np.zeros(3), np.zeros(6), 1e-3)
            fit_grid(depth, valid, xn, yn, 2, 1e-3, 5.0)
    d = np.zeros((4, 4), np.float32)
    for dd in (d, d.T):
        scan_maxima(dd, 1, 0.001, 3, 0.8, 8)
    for dd in (d, d.T):
        ridge_along(dd, np.zeros(4, np.int64), 2, 0.001, 0.01)
    pts = np.zeros(12)
    for dome in (False, True):
        trimmed_fit(pts, pts, pts, np.ones(12, bool), 0.001, dome, 5)
    cholesky_solve(np.eye(3), np.zeros(3))
    tt = np.arange(4.0)
    _, _, _, coef, _, _ = poly_fit(tt, tt, 1)
    poly_eval(tt, 0.0, 1.0, coef)
    idx = np.zeros(2, np.int64)
    line_pair_scores(tt, tt, idx, idx + 1, 1.0)
    hull_candidates(np.zeros((3, 12)), np.ones(12, np.bool_))
    # The frame's depth, writable or not (a frame decoded straight from a buffer).
    frame_depth = np.ones((4, 4), np.uint16)
    read_only = frame_depth.copy()
    read_only.setflags(write=False)
    for depth in (frame_depth, read_only):
        eroded_convex_aoi(np.ones((2, 2), np.uint8), np.zeros(3, np.int64), depth, 1, 1)
    R, o, c, v = np.eye(3), np.zeros(3), np.zeros(6), np.zeros(2)
    frame_from_normal(np.array([0.0, 0.0, 1.0]))
    surface_points(v, v, R, o, c)
    surface_normals(v, v, R, c)
    rays = np.ones((2, 3))
    surface_intersect(rays, v, R, o, c, 1)
    inside_polygon_m(rays, R, o, np.zeros((3, 2)), inward_normals(np.eye(3, 2)), 0.0)
    P, rows = np.ones((3, 12)), np.ones(12, np.bool_)
    plane_inliers(P, np.ones(3), 0.001)
    frame_coords(P, R, masked_centre(P, rows))
    surface_outline(P, R, masked_centre(P, rows), c, 0.001, 0.03, rows)
    for dome in (False, True):
        surface_fits(P, rows, R, 0.001, 5, dome, 0.0002)
    numpy_sum(tt)
    ui, vi = box_indices(np.zeros((2, 2)), 0, 0, 4, 4)
    for depth in depths:
        depth_along(depth, ui, vi, 1e-3)
    line_on_face(d, ui, vi, rays, R, o, c, 1, np.eye(3, 2), inward_normals(np.eye(3, 2)), 0.0, 0.0, 0.0045, 15, 0.0)
    robust_max(tt, 3, 95.0)
    smooth_line(tt, tt, tt, tt, 0.5, 8.0)
    poly_solve(tt, tt, 1)
    grow_poly(tt, tt, np.ones(4, np.bool_), 1, 1.0, 3)
    for curves in (False, True):
        curve_fits(tt, tt, np.ones(4, np.bool_), 1.0, 3, 3, curves, 0.5, 2.0)
    run_around(np.ones(4, np.bool_), 1, 2)
    ts, ss, idx = strong_maxima(tt, tt, tt)
    for curves in (False, True):
        fitted_curve(ts, ss, np.ones(ts.shape[0], np.bool_), idx, 4, 1.0, 3, 3, curves, 0.5, 2.0)
    support_depths(tt, np.ones(4, np.bool_), 5, 95.0)
    robust_deepest(tt, 5, 95.0)
    for dd in (d, d.T):
        ridge_span(dd, tt, tt[1:3], tt[1:3], 0, 0, 2, 0.001, 0.01)
        extend_poly(dd, tt[1:3], tt[1:3], 0.0, 1.0, coef, 1, 0, 0, 2, 0.001, 0.01)
    # The tracker's output, pinhole or not, on the top face or not (paper mode).
    for pinhole in (True, False):
        for on_face in (False, True):
            line_output(tt, tt, True, pinhole, np.ones((4, 3)), 0.0, 0.0, 1.0, 1.0, 0, 0, 4, 4, frame_depth, 1e-3,
                        on_face, d, R, o, c, 1, np.eye(3, 2), inward_normals(np.eye(3, 2)), 0.0, 0.0, 0.0045, 15,
                        0.0, 3, 5, 95.0)
    _warm = True
    return time.perf_counter() - t0
