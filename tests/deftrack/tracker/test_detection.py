"""Algorithm 1 against the OpenCV passes it replaced (written out here as the reference): the full-resolution
HSV test, opening, external contours kept by their outline's coarse labels, convex hull, fill and erosion
over the whole box. The AOI mask, its box and the depth copy must be the same, pixel for pixel, on scenes
at several camera distances and resolutions, with distractors, holes, a domed top and a hand over the
object; the kernels (coarse components, row ends, hull) each against their OpenCV / numpy counterpart."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deftrack.synthetic.scene import HAND_RGB, Distractor, SceneSpec, render
from deftrack.tracker import kernels
from deftrack.tracker.config import DetectionConfig
from deftrack.tracker.detection import _GROUP_KERNEL, COARSE_WIDTH_PX, _half_widths, _kernel, detect_object

pytestmark = pytest.mark.timeout(300)


def _white(rgb, cfg):
    dlo, dhi, check_h = kernels.white_tables(tuple(cfg.hsv_low), tuple(cfg.hsv_high))
    return kernels.white_mask(np.ascontiguousarray(rgb), dlo, dhi, check_h, cfg.hsv_low[0], cfg.hsv_high[0],
                              kernels.HSV_HDIV)


def _coarse_reference(color_rgb, cfg):
    """The coarse stage as connectedComponentsWithStats and numpy gave it: (labels, target or a reason,
    box, sx, sy, step-decimated shape)."""
    H, W = color_rgb.shape[:2]
    step = max(1, W // COARSE_WIDTH_PX)
    ws, hs = max(1, W // step), max(1, H // step)
    small = color_rgb[::step, ::step] if ws * step == W and hs * step == H else cv2.resize(
        color_rgb, (ws, hs), interpolation=cv2.INTER_NEAREST)
    sx, sy = W / ws, H / hs
    coarse = _white(small, cfg)
    k = _kernel(max(1, round(cfg.morph_kernel_px / step)))
    if k is not None:
        coarse = cv2.morphologyEx(cv2.morphologyEx(coarse, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(cv2.dilate(coarse, _GROUP_KERNEL), connectivity=8)
    areas = np.bincount(labels[coarse > 0], minlength=n)[1:].astype(np.float64) * (sx * sy)
    ok = np.flatnonzero(areas >= cfg.min_area_px) + 1
    if ok.size == 0:
        biggest = int(areas.max()) if areas.size else 0
        return labels, f"no white object of at least {cfg.min_area_px} px (largest about {biggest} px)", None, sx, sy
    if cfg.target == "center":
        c = centroids[ok] * np.array([sx, sy]) - np.array([(W - 1) / 2.0, (H - 1) / 2.0])
        target = int(ok[np.argmin((c * c).sum(axis=1))])
    else:
        target = int(ok[np.argmax(areas[ok - 1])])
    return labels, target, tuple(int(v) for v in stats[target, :4]), sx, sy


def _detect_reference(color_rgb, depth, cfg):
    """The whole detection as OpenCV passes over the target's box: (bbox, AOI mask, depth) or a reason."""
    H, W = depth.shape
    labels, target, box, sx, sy = _coarse_reference(color_rgb, cfg)
    if isinstance(target, str):
        return target
    x, y, w, h = box
    hs, ws = labels.shape
    pad = int(np.ceil(max(sx, sy))) + cfg.morph_kernel_px
    x0, y0 = max(0, int(x * sx) - pad), max(0, int(y * sy) - pad)
    x1, y1 = min(W, int((x + w) * sx) + pad), min(H, int((y + h) * sy) + pad)
    fine = _white(color_rgb[y0:y1, x0:x1], cfg)
    k = _kernel(cfg.morph_kernel_px)
    if k is not None:
        fine = cv2.morphologyEx(fine, cv2.MORPH_OPEN, k)
    ys = np.minimum((np.arange(y0, y1) / sy).astype(np.int64), hs - 1)
    xs = np.minimum((np.arange(x0, x1) / sx).astype(np.int64), ws - 1)
    contours, _ = cv2.findContours(fine, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contours = [c for c in contours if np.any(labels[ys[c[:, 0, 1]], xs[c[:, 0, 0]]] == target)]
    if not contours:
        return "the white object vanished at full resolution"
    hull = cv2.convexHull(np.concatenate(contours))
    filled = np.zeros_like(fine)
    cv2.fillConvexPoly(filled, hull, 1)
    bx, by, bw, bh = cv2.boundingRect(hull)
    filled = filled[by:by + bh, bx:bx + bw]
    X0, Y0 = x0 + bx, y0 + by
    d = depth[Y0:Y0 + bh, X0:X0 + bw]
    ke = _kernel(2 * cfg.edge_erode_px + 1)
    if ke is not None:
        filled = cv2.erode(filled, ke, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    aoi = (filled > 0) & (d != 0)
    if int(np.count_nonzero(aoi)) < 3:
        return "the white object has no valid depth"
    return (X0, Y0, bw, bh), aoi, d


_SHELF = (Distractor((0.47, 0.13), (0.05, 0.04, 0.03)),
          Distractor((0.36, -0.13), (0.06, 0.05, 0.05), yaw_deg=30.0, color_rgb=(200, 40, 40)))
_HAND = (Distractor((0.45, 0.0), (0.03, 0.12, 0.02), color_rgb=HAND_RGB, base_z_m=0.09),)
_SCENES = [
    # The benchmark's scenes: the default camera and the near ones (0.25 m above the object's top).
    SceneSpec(width=1280, height=720, camera_height_m=0.6, groove_angle_deg=20.0, seed=1),
    SceneSpec(width=1280, height=720, camera_height_m=0.36, groove_angle_deg=20.0, seed=1),
    SceneSpec(width=1280, height=720, camera_height_m=0.29, groove_angle_deg=20.0, seed=1),
    SceneSpec(width=640, height=480, groove_angle_deg=20.0, seed=1),
    # Distractors (one white), holes, a domed top, a curved groove, a turned sponge, a hand over it.
    SceneSpec(width=848, height=480, groove="curve", distractors=(Distractor((0.4, 0.1)),), seed=3),
    SceneSpec(width=1280, height=720, camera_height_m=0.35, sponge_top_sag_m=0.008, groove_angle_deg=-35.0,
              hole_fraction=0.05, distractors=_SHELF, seed=4),
    SceneSpec(width=1280, height=720, camera_height_m=0.45, sponge_yaw_deg=37.0, camera_tilt_deg=20.0,
              groove_depth_m=0.015, groove_width_m=0.03, distractors=_HAND, seed=5),
    SceneSpec(width=424, height=240, camera_height_m=0.5, sponge_yaw_deg=-60.0, groove="none",
              hole_fraction=0.02, seed=6),
]
_CONFIGS = [DetectionConfig(), DetectionConfig(target="center"), DetectionConfig(morph_kernel_px=0),
            DetectionConfig(morph_kernel_px=9, edge_erode_px=0), DetectionConfig(hsv_low=(10, 0, 150),
                                                                                   hsv_high=(170, 70, 255))]


@pytest.mark.parametrize("spec", _SCENES, ids=[f"scene{i}" for i in range(len(_SCENES))])
def test_detection_equals_the_whole_box_opencv_reference(spec) -> None:
    frame = render(spec).frame
    for cfg in _CONFIGS:
        got = detect_object(frame.color_rgb, frame.depth, cfg)
        want = _detect_reference(frame.color_rgb, frame.depth, cfg)
        if cfg == _CONFIGS[0]:
            assert not isinstance(want, str), want  # every scene has its object
        if isinstance(want, str):
            assert got == want
            continue
        assert not isinstance(got, str), got
        assert got.bbox_px == want[0]
        assert got.aoi_mask.shape == want[1].shape
        assert int(np.count_nonzero(got.aoi_mask != want[1])) == 0
        assert np.array_equal(got.depth, want[2]) and got.depth.flags.c_contiguous
    # No object large enough: the same one-line reason, with the largest area.
    cfg = DetectionConfig(min_area_px=10**7)
    assert detect_object(frame.color_rgb, frame.depth, cfg) == _detect_reference(frame.color_rgb, frame.depth, cfg)


def test_coarse_target_equals_connected_components_with_stats() -> None:
    """Random blobs (several components, ties in area broken by the first label) and a scene's coarse mask."""
    rng = np.random.default_rng(2)
    frame = render(SceneSpec(width=1280, height=720, distractors=_SHELF, seed=2)).frame
    masks = [_white(frame.color_rgb[::8, ::8], DetectionConfig())]
    for _ in range(30):
        m = (rng.random((int(rng.integers(20, 90)), int(rng.integers(20, 160)))) > 0.93).astype(np.uint8) * 255
        masks.append(cv2.dilate(m, np.ones((3, 3), np.uint8)))
    masks.append(np.zeros((30, 40), np.uint8))
    for m in masks:
        grouped = cv2.dilate(m, _GROUP_KERNEL)
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(grouped, connectivity=8)
        assert np.array_equal(cv2.connectedComponents(grouped, connectivity=8)[1], labels)
        H, W = 8 * m.shape[0], 8 * m.shape[1]
        for min_area in (1.0, 2000.0, 5e4):
            for by_center in (False, True):
                target, x, y, w, h, biggest = kernels.coarse_target(labels, n, m, 8.0, 8.0, W, H, min_area, by_center)
                areas = np.bincount(labels[m > 0], minlength=n)[1:].astype(np.float64) * 64.0
                ok = np.flatnonzero(areas >= min_area) + 1
                assert biggest == (areas.max() if areas.size else 0.0)
                if ok.size == 0:
                    assert target == -1
                    continue
                if by_center:
                    c = centroids[ok] * np.array([8.0, 8.0]) - np.array([(W - 1) / 2.0, (H - 1) / 2.0])
                    want = int(ok[np.argmin((c * c).sum(axis=1))])
                else:
                    want = int(ok[np.argmax(areas[ok - 1])])
                assert target == want
                assert (x, y, w, h) == tuple(int(v) for v in stats[want, :4])


@pytest.mark.parametrize("kernel_px", [0, 3, 5, 9])
def test_target_rows_equal_the_opened_masks_row_ends(kernel_px) -> None:
    """Random white blobs in a box (also touching its border): each row's first and last opened pixel, as
    cv2.morphologyEx(MORPH_OPEN) gives them, when every coarse pixel is the target's; with half of the
    coarse pixels another label, the opening of the eroded pixels in the target's cells only."""
    rng = np.random.default_rng(kernel_px)
    hw = _half_widths(kernel_px)
    k = _kernel(kernel_px)
    dlo, dhi, check_h = kernels.white_tables((0, 0, 150), (179, 70, 255))
    worst = 0
    for _ in range(25):
        h, w = int(rng.integers(10, 120)), int(rng.integers(10, 120))
        seeds = (rng.random((h, w)) > 0.985).astype(np.uint8)
        white = cv2.dilate(seeds, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(rng.integers(3, 25)),) * 2))
        white |= (rng.random((h, w)) > 0.97).astype(np.uint8)  # specks the opening removes
        rgb = np.where(white[..., None] > 0, np.uint8(240), np.uint8(90)).repeat(3, axis=2)
        frame = np.zeros((h + 20, w + 30, 3), np.uint8)
        frame[7:7 + h, 11:11 + w] = rgb
        view = frame[7:7 + h, 11:11 + w]
        labels = np.ones((-(-(h + 20) // 4), -(-(w + 30) // 4)), np.int32)
        for split in (False, True):
            if split:
                labels[:, labels.shape[1] // 2:] = 2
            first, last = kernels.target_rows(view, dlo, dhi, check_h, 0, 179, kernels.HSV_HDIV, hw, labels, 1,
                                              7, 11, 4.0, 4.0)
            mask = white * 255
            if split:
                eroded = mask if k is None else cv2.erode(mask, k)
                cols = np.minimum((np.arange(11, 11 + w) / 4.0).astype(np.int64), labels.shape[1] - 1)
                rows = np.minimum((np.arange(7, 7 + h) / 4.0).astype(np.int64), labels.shape[0] - 1)
                eroded = eroded * (labels[rows][:, cols] == 1)
                opened = eroded if k is None else cv2.dilate(eroded, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
            else:
                opened = mask if k is None else cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
            any_row = opened.any(axis=1)
            want_first = np.where(any_row, opened.argmax(axis=1), w)
            want_last = np.where(any_row, w - 1 - opened[:, ::-1].argmax(axis=1), -1)
            worst = max(worst, int(np.abs(first - want_first).max()), int(np.abs(last - want_last).max()))
    assert worst == 0


def test_rows_hull_equals_opencv_convex_hull() -> None:
    """Each row's two ends of random convex-ish and ragged shapes, a single point and a line."""
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(60):
        h = int(rng.integers(1, 60))
        a = rng.integers(0, 40, h)
        b = a + rng.integers(-3, 40, h)
        b[rng.random(h) < 0.2] = -1  # rows without any
        cases.append((a.astype(np.int64), np.where(b < a, -1, b).astype(np.int64)))
    cases.append((np.array([5], np.int64), np.array([5], np.int64)))
    cases.append((np.arange(10, dtype=np.int64), np.arange(10, dtype=np.int64)))
    cases.append((np.full(4, 3, np.int64), np.full(4, -1, np.int64)))
    for first, last in cases:
        rows = np.flatnonzero(first <= last)
        got = kernels.rows_hull(first, last)
        if rows.size == 0:
            assert got.shape == (0, 2)
            continue
        pts = np.concatenate([np.column_stack([first[rows], rows]), np.column_stack([last[rows], rows])])
        want = cv2.convexHull(pts.astype(np.int32)).reshape(-1, 2)
        assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, want.tolist()))
        # The same polygon: its fill is OpenCV's pixel for pixel.
        size = (int(rows.max()) + 2, int(max(last.max(), first.max())) + 2)
        fill_got, fill_want = np.zeros(size, np.uint8), np.zeros(size, np.uint8)
        cv2.fillConvexPoly(fill_got, got, 1)
        cv2.fillConvexPoly(fill_want, want, 1)
        assert int(np.count_nonzero(fill_got != fill_want)) == 0


def test_warm_up_prepares_every_detection_kernel() -> None:
    """After ``warm_up`` no frame compiles a detection kernel: boxes inside the frame and as large as it,
    read-only frames, both targets, no opening."""
    kernels.warm_up()
    ks = (kernels.coarse_target, kernels.target_rows, kernels.rows_hull, kernels.white_mask,
          kernels.eroded_convex_aoi)
    before = {k: len(k.signatures) for k in ks}
    for spec in (_SCENES[2], _SCENES[7], SceneSpec(width=160, height=120, camera_height_m=0.25, seed=1)):
        frame = render(spec).frame
        for writeable in (True, False):
            frame.color_rgb.setflags(write=writeable)
            frame.depth.setflags(write=writeable)
            for cfg in (DetectionConfig(), DetectionConfig(target="center", morph_kernel_px=0)):
                detect_object(frame.color_rgb, frame.depth, cfg)
    assert {k: len(k.signatures) for k in ks} == before
