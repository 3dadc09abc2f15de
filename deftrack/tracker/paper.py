"""Algorithms 2 and 3 of the paper: per AOI row the column of maximum depth, then the column where
most of those maxima align within a bandwidth; the deformation is the vertical line there.

``paper_line`` is the vectorised implementation; ``paper_line_reference`` is the same method as plain
per-row Python loops (an independent check and the speed baseline). Both break ties the same way: the
leftmost column of a row's maximum, and the leftmost of equally supported columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PaperLine:
    """Result in AOI-local pixel coordinates (row 0 / column 0 = the AOI box's top-left).

    rows, cols : (K,) int, the maximum-depth column of every AOI row that has valid depth.
    column     : the column with the most maxima within ``bandwidth_px``.
    support    : how many maxima that is.
    """

    rows: np.ndarray
    cols: np.ndarray
    column: int
    support: int


def paper_line(depth: np.ndarray, aoi_mask: np.ndarray, bandwidth_px: int) -> PaperLine | None:
    """depth: (h, w) uint16 (or float) AOI depth; aoi_mask: (h, w) bool. None when no row has depth."""
    d = np.where(aoi_mask, depth, 0)
    peak = d.max(axis=1)
    rows = np.flatnonzero(peak > 0)
    if rows.size == 0:
        return None
    cols = d[rows].argmax(axis=1)
    hist = np.bincount(cols, minlength=d.shape[1])
    # window[c] = maxima in columns c - bandwidth .. c + bandwidth (a running sum; np.convolve's "same"
    # mode would misalign it when the window is wider than the AOI).
    csum = np.concatenate([[0], np.cumsum(hist)])
    c = np.arange(d.shape[1])
    window = csum[np.minimum(c + bandwidth_px + 1, d.shape[1])] - csum[np.maximum(c - bandwidth_px, 0)]
    unique = np.flatnonzero(hist)
    best = int(unique[np.argmax(window[unique])])
    return PaperLine(rows, cols, best, int(window[best]))


def paper_line_reference(depth: np.ndarray, aoi_mask: np.ndarray, bandwidth_px: int) -> PaperLine | None:
    """The same as ``paper_line``, written as the paper describes it: loops over rows and columns."""
    h, w = len(depth), len(depth[0])
    rows: list[int] = []
    cols: list[int] = []
    for r in range(h):
        row_d = depth[r]
        row_m = aoi_mask[r]
        best_c, best_v = -1, 0
        for c in range(w):
            v = row_d[c]
            if row_m[c] and v > best_v:
                best_c, best_v = c, v
        if best_c >= 0:
            rows.append(r)
            cols.append(best_c)
    if not rows:
        return None
    unique = sorted(set(cols))
    best_col, best_count = unique[0], -1
    for u in unique:
        count = 0
        for c in cols:
            if abs(c - u) <= bandwidth_px:
                count += 1
        if count > best_count:
            best_col, best_count = u, count
    return PaperLine(np.array(rows), np.array(cols), int(best_col), int(best_count))
