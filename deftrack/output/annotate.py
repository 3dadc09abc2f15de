"""Annotated frames like the paper's figures: the AOI rectangle, the per-line maxima in blue and the
fitted line or curve in green."""

from __future__ import annotations

import cv2
import numpy as np

from deftrack.tracker.result import TrackResult

# Colours in RGB, as the frames are RGB.
AOI_RGB = (255, 60, 60)
MAXIMA_RGB = (40, 90, 255)
LINE_RGB = (0, 220, 0)
TEXT_RGB = (255, 255, 0)


def annotate(color_rgb: np.ndarray, result: TrackResult) -> np.ndarray:
    """Return an (H, W, 3) uint8 RGB copy of ``color_rgb`` with ``result`` drawn on it."""
    img = np.ascontiguousarray(color_rgb).copy()
    h = img.shape[0]
    thick = max(1, round(h / 360))
    if result.aoi_px is not None:
        x, y, w, hh = (int(v) for v in result.aoi_px)
        cv2.rectangle(img, (x, y), (x + w - 1, y + hh - 1), AOI_RGB, thick)
    if len(result.maxima_px):
        pts = np.round(result.maxima_px).astype(np.int32)
        r = max(1, thick)
        for u, v in pts:
            cv2.circle(img, (int(u), int(v)), r, MAXIMA_RGB, -1)
    if result.found and len(result.line_px) >= 2:
        poly = np.round(result.line_px).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [poly], False, LINE_RGB, thick + 1, cv2.LINE_AA)
    label = (
        f"#{result.frame} {result.mode} "
        + (
            f"found {result.shape} conf {result.confidence:.2f} depth {result.max_deformation_m * 1000:.1f} mm"
            if result.found
            else f"no deformation{': ' + result.reason if result.reason else ''}"
        )
    )
    scale = 0.45 * h / 480
    cv2.putText(img, label, (8, int(22 * h / 480)), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, label, (8, int(22 * h / 480)), cv2.FONT_HERSHEY_SIMPLEX, scale, TEXT_RGB, thick, cv2.LINE_AA)
    return img
