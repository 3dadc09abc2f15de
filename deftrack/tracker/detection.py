"""Algorithm 1: find the white object and its area of interest (AOI).

Coarse to fine, so that no per-pixel work touches the whole frame: threshold HSV on a decimated view
(about 160 px wide; the HSV test is one compiled pass, ``kernels.white_mask``), clean it with
morphology, take the connected components above ``min_area_px``, pick the target, then redo the
threshold at full resolution inside the target's box, opened by an ellipse of ``morph_kernel_px``. White
parts within about four coarse pixels of each other count as one object (a shaded groove must not cut it
apart). The AOI mask is the convex hull of the target's opened white pixels, eroded by ``edge_erode_px``
to drop flying pixels at the outline, and restricted to pixels with valid depth. The hull needs only each
row's first and last such pixel, so the full-resolution test and opening are made from each row's ends
inwards as far as the outline (``kernels.target_rows``), not over the whole box.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from deftrack.tracker import kernels
from deftrack.tracker.config import DetectionConfig

#: Width of the decimated image the coarse detection runs on (pixels).
COARSE_WIDTH_PX = 160
_GROUP_KERNEL = np.ones((5, 5), np.uint8)


@dataclass
class Detection:
    """The target object in one frame.

    bbox_px   : (x, y, w, h) AOI bounding box in full-resolution colour pixels.
    aoi_mask  : (h, w) bool, the AOI inside ``bbox_px``: object pixels with valid depth.
    depth     : (h, w) uint16 raw depth inside ``bbox_px`` (a C-contiguous copy).
    n_aoi_px  : the number of AOI pixels (True in ``aoi_mask``).
    """

    bbox_px: tuple[int, int, int, int]
    aoi_mask: np.ndarray
    depth: np.ndarray
    n_aoi_px: int

    @property
    def origin_px(self) -> tuple[int, int]:
        return self.bbox_px[0], self.bbox_px[1]


def _kernel(size_px: int) -> np.ndarray | None:
    if size_px <= 1:
        return None
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))


@functools.lru_cache(maxsize=4)
def _half_widths(size_px: int) -> np.ndarray:
    """(size_px,) int64: the half-width of the run of ones in each row of the ellipse ``_kernel(size_px)``
    (-1 for an empty row); [0] when there is no kernel."""
    k = _kernel(size_px)
    if k is None:
        return np.zeros(1, np.int64)
    c = k.shape[1] // 2
    out = np.full(k.shape[0], -1, np.int64)
    for i, row in enumerate(k):
        cols = np.flatnonzero(row)
        if cols.size:
            # OpenCV's ellipse rows are runs centred on the anchor: the interval erosion relies on it.
            assert cols[-1] - cols[0] + 1 == cols.size and cols[0] + cols[-1] == 2 * c
            out[i] = c - cols[0]
    return out


def _white_mask(rgb: np.ndarray, cfg: DetectionConfig, kernel_px: int) -> np.ndarray:
    """(h, w) uint8 0 / 255: the (h, w, 3) RGB pixels (any strides) within the HSV range, opened and closed
    with an ellipse of ``kernel_px``."""
    dlo, dhi, check_h = kernels.white_tables(tuple(cfg.hsv_low), tuple(cfg.hsv_high))
    mask = kernels.white_mask(kernels.writable(rgb), dlo, dhi, check_h, cfg.hsv_low[0], cfg.hsv_high[0],
                              kernels.HSV_HDIV)
    k = _kernel(kernel_px)
    if k is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return mask


def detect_object(color_rgb: np.ndarray, depth: np.ndarray, cfg: DetectionConfig) -> Detection | str:
    """The target white object of one frame, or a one-line reason why there is none.

    color_rgb : (H, W, 3) uint8 RGB; depth: (H, W) uint16 registered to it (0 = no data).
    """
    H, W = depth.shape
    step = max(1, W // COARSE_WIDTH_PX)
    ws, hs = max(1, W // step), max(1, H // step)
    if step == 1:
        small = color_rgb
    elif ws * step == W and hs * step == H:
        # Nearest-neighbour decimation by a whole factor is every step-th pixel: the white test reads a
        # strided view of those alone (cv2.resize costs about as much as a pass over the whole frame).
        small = color_rgb[::step, ::step]
    else:
        small = cv2.resize(color_rgb, (ws, hs), interpolation=cv2.INTER_NEAREST)
    sx, sy = W / ws, H / hs
    coarse = _white_mask(small, cfg, max(1, round(cfg.morph_kernel_px / step)))
    # Parts of one object split by a shaded groove are grouped by a small dilation.
    n, labels = cv2.connectedComponents(cv2.dilate(coarse, _GROUP_KERNEL), connectivity=8)
    target, x, y, w, h, biggest = kernels.coarse_target(labels, n, coarse, sx, sy, W, H, float(cfg.min_area_px),
                                                        cfg.target == "center")
    if target < 0:
        return f"no white object of at least {cfg.min_area_px} px (largest about {int(biggest)} px)"

    pad = int(np.ceil(max(sx, sy))) + cfg.morph_kernel_px
    x0, y0 = max(0, int(x * sx) - pad), max(0, int(y * sy) - pad)
    x1, y1 = min(W, int((x + w) * sx) + pad), min(H, int((y + h) * sy) + pad)
    # The white test opened at full resolution in the target's box, from each row's ends inwards only as far
    # as the target's outline (the hull needs each row's first and last pixel, nothing inside). Other
    # objects' white parts in the box are told apart by the coarse labels of the eroded pixels: the white
    # coarse pixels of two components are at least six coarse pixels apart and each component's cells reach
    # two past its white ones, so an eroded pixel falls outside its own object's cells only where it lies
    # three or more coarse pixels from every white coarse pixel of that object (a sliver the coarse view
    # misses). No closing here: the convex hull fills whatever closing would.
    dlo, dhi, check_h = kernels.white_tables(tuple(cfg.hsv_low), tuple(cfg.hsv_high))
    first, last = kernels.target_rows(kernels.writable(color_rgb[y0:y1, x0:x1]), dlo, dhi, check_h,
                                      cfg.hsv_low[0], cfg.hsv_high[0], kernels.HSV_HDIV,
                                      _half_widths(cfg.morph_kernel_px), labels, target, y0, x0, sy, sx)
    # The AOI is the convex hull of the object's white parts: a box-shaped object's top face, including
    # a groove that is too shaded to pass as white.
    hull = kernels.rows_hull(first, last)
    if hull.shape[0] == 0:
        return "the white object vanished at full resolution"
    bx, by, bw, bh = cv2.boundingRect(hull)
    filled = np.zeros((bh, bw), np.uint8)
    cv2.fillConvexPoly(filled, hull - np.array([bx, by], np.int32), 1)
    X0, Y0 = x0 + bx, y0 + by
    # The hull's fill eroded by an ellipse of 2 edge_erode_px + 1 (as cv2.erode with a zero border), where
    # there is depth: one interval per row of the convex fill; and in the same pass a contiguous copy of the
    # box's depth (a few hundred kB): the kernels that read it per pixel run several times faster on
    # contiguous rows than on a view into the frame, and it is writable also when the frame is not.
    aoi, d, n_aoi = kernels.eroded_convex_aoi(filled, _half_widths(2 * cfg.edge_erode_px + 1),
                                              np.ascontiguousarray(depth), int(Y0), int(X0))
    if n_aoi < 3:
        return "the white object has no valid depth"
    return Detection((int(X0), int(Y0), int(bw), int(bh)), aoi, d, n_aoi)
