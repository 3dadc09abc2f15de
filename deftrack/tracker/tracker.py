"""The deformation tracker: detection, then the ``paper`` or ``surface`` method, then smoothing/events.

``track_frame`` handles one frame on its own; ``Tracker`` keeps state across frames (the line's
smoothing, the appear/disappear hysteresis, and the last plane of the object's top, which the next
frame's surface fit starts from instead of RANSAC while the top still lies on it). All per-pixel work
happens inside the object's box.

Confidence, in [0, 1]:
- ``surface``: (share of the scanned lines within the line's span whose maximum supports it) x
  min(1, median deformation along the line / (2 * min_deformation_m)).
- ``paper``: share of the AOI rows whose maximum lies within ``bandwidth_px`` of the chosen column.

Found: ``paper`` reports the aligned column whenever the AOI has depth (the paper's behaviour, also on
an undeformed object). ``surface`` needs a top surface (at least ``MIN_SURFACE_INLIER_FRACTION`` of the
AOI's pixels within ``surface_inlier_m`` of the fitted plane or dome, see ``surface``) and a line
supported by at least ``min_line_points`` maxima whose median deformation reaches ``min_deformation_m``.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from deftrack.core.camera_model import pixel_rays
from deftrack.core.errors import DeftrackError
from deftrack.core.frames import Intrinsics, RGBDFrame
from deftrack.tracker import kernels
from deftrack.tracker.config import DetectionConfig, TrackerConfig
from deftrack.tracker.detection import Detection, detect_object
from deftrack.tracker.fitting import (
    LineModel,
    best_scan_maxima,
    extend_along,
    fit_line,
    image_angle_deg,
    median_of,
)
from deftrack.tracker.paper import paper_line
from deftrack.tracker.result import TrackResult
from deftrack.tracker.surface import FIT_POINTS, Plane, Surface, TopFace, deformation_map, fit_surface
from deftrack.tracker.temporal import EventHysteresis, LineSmoother

#: ``surface`` mode gives up when fewer of the AOI's pixels than this lie on the fitted surface. The fit
#: drops the deformation, so a groove covering half of the top still leaves a surface (with the sides
#: the camera sees, about 40 % of the AOI); a white thing without a top keeps a few per cent.
MIN_SURFACE_INLIER_FRACTION = 0.2
#: Half-width (px) of the window around each scan line's deepest point (its sub-pixel position, and the
#: search band along the fitted curve): wider from ``WIDE_IMAGE_PX`` columns up (1280x720), where the
#: same groove spans more pixels than at 848x480 and below.
PEAK_HALF_WINDOW_PX, PEAK_HALF_WINDOW_WIDE_PX, WIDE_IMAGE_PX = 3, 4, 1000


class _Clock:
    def __init__(self) -> None:
        self.t0 = self.last = time.perf_counter()
        self.ms: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = (now - self.last) * 1e3
        self.last = now

    def total(self) -> dict[str, float]:
        self.ms["total"] = (time.perf_counter() - self.t0) * 1e3
        return self.ms


@functools.lru_cache(maxsize=4)
def _pinhole_axes(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(1, W) and (H, 1) float32 normalised coordinates of the pixel columns and rows of an undistorted
    image, once per camera (the boxes of its frames are slices of them). Not to be written to."""
    xn = ((np.arange(intr.width, dtype=np.float32) - np.float32(intr.ppx)) / np.float32(intr.fx))[None, :]
    yn = ((np.arange(intr.height, dtype=np.float32) - np.float32(intr.ppy)) / np.float32(intr.fy))[:, None]
    return xn, yn


def _normalised_grid(intr: Intrinsics, x0: int, y0: int, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised (undistorted) coordinates of a pixel box, as float32 arrays broadcasting to (h, w)."""
    if not intr.has_distortion:
        xn, yn = _pinhole_axes(intr)
        return xn[:, x0:x0 + w], yn[y0:y0 + h]
    vv, uu = np.mgrid[y0:y0 + h, x0:x0 + w]
    rays = pixel_rays(intr, np.column_stack([uu.ravel(), vv.ravel()]))
    return rays[:, 0].reshape(h, w).astype(np.float32), rays[:, 1].reshape(h, w).astype(np.float32)


def _fit_surface(det: Detection, frame: RGBDFrame, cfg: TrackerConfig, rng: np.random.Generator,
                 warm: Plane | None = None) -> tuple[Surface | None, np.ndarray, np.ndarray]:
    x0, y0, w, h = det.bbox_px
    xn, yn = _normalised_grid(frame.intrinsics, x0, y0, w, h)
    step = max(1, int(np.sqrt(det.n_aoi_px / FIT_POINTS)))
    # (3, M) points of the AOI on a grid, and which of them lie at no depth edge: a fit point whose depth
    # differs from a neighbour's 2 px away by more than EDGE_JUMP_M (a flying pixel, a side seen at a
    # grazing angle) may not widen the top face's outline.
    P_t, smooth = kernels.fit_grid(det.depth, det.aoi_mask, xn, yn, step, float(frame.depth_scale_m),
                                   EDGE_JUMP_M / frame.depth_scale_m)
    surface = fit_surface(P_t.T, cfg.surface_inlier_m, cfg.surface_iterations, rng, outline_ok=smooth, warm=warm)
    if surface is not None:
        # The fit points are a grid: the face reaches about half a step beyond the outermost ones. (The
        # mask's erosion at the outline is not added back: where the camera sees a side, it eats the side.)
        px_m = median_of(P_t[2]) / max(frame.intrinsics.fx, frame.intrinsics.fy)
        surface.outline_grow_m = 0.5 * step * px_m
    return surface, xn, yn


#: See ``_fit_surface``: the depth step to a neighbour that marks a depth edge, metres.
EDGE_JUMP_M = 0.005


def _paper(det: Detection, cfg: TrackerConfig) -> tuple[LineModel | None, np.ndarray, float]:
    pl = paper_line(det.depth, det.aoi_mask, cfg.bandwidth_px)
    x0, y0 = det.origin_px
    if pl is None:
        return None, np.zeros((0, 2)), 0.0
    maxima = np.column_stack([pl.cols + x0, pl.rows + y0]).astype(np.float64)
    t = np.arange(pl.rows.min(), pl.rows.max() + 1, dtype=np.float64) + y0
    s = np.full(t.size, float(pl.column + x0))
    inl = np.abs(pl.cols - pl.column) <= cfg.bandwidth_px
    rms = float(np.sqrt(np.mean((pl.cols[inl] - pl.column) ** 2)))
    model = LineModel("rows", t, s, "line", 1, inl, rms)
    return model, maxima, pl.support / pl.rows.size


#: ``max_deformation_m`` is this percentile of the running median of the deformation along the line.
MAX_PERCENTILE = 95.0


#: ``robust_max``'s window (points along the line).
ROBUST_WINDOW = 5


def robust_max(values_m: np.ndarray, window: int = ROBUST_WINDOW) -> float:
    """The deepest deformation along the line, robustly: the ``MAX_PERCENTILE`` percentile of its running
    median over ``window`` (odd) neighbouring points. A few scan lines that see past the object (through the
    groove's open end, say) or flying pixels cannot set it; a run of them shorter than the window, or
    covering less than 5 % of the line, neither; fewer points than the window give their median, none 0.
    (``kernels.robust_deepest``, which the tracker's kernels call.)"""
    return float(kernels.robust_deepest(kernels.float_vector(values_m), int(window), MAX_PERCENTILE))


#: Along the line, a run of pixels without depth this long (pixels) or shorter is bridged (a hole in the
#: depth); a longer one ends the line. Something more than 3 x surface_inlier_m above the surface (a hand,
#: a tool) ends it too: the line is only where the groove is seen.
MAX_DEPTH_GAP_PX = 15


#: ``kernels.line_output``'s arguments where they are not used: the rays of a pinhole camera (computed
#: in the kernel), and the top face's in ``paper`` mode (the deformation map and the surface).
_NO_RAYS = np.zeros((0, 3))
_NO_FACE = (np.zeros((1, 1), np.float32), np.eye(3), np.zeros(3), np.zeros(6), 0, np.zeros((3, 2)),
            np.zeros((3, 2)), 0.0)


def _done(res: TrackResult, clock: _Clock, reason: str = "") -> TrackResult:
    res.reason = reason
    res.timings_ms = clock.total()
    return res


def _surface_line(det: Detection, frame: RGBDFrame, tcfg: TrackerConfig, rng: np.random.Generator,
                  res: TrackResult, clock: _Clock, state: _State | None
                  ) -> tuple[LineModel, Surface, np.ndarray, float, float] | str:
    """``surface`` mode up to the fitted line: (model, plane, deformation map, median deformation along
    the line, confidence), or the reason there is none. Fills ``res.maxima_px`` / ``max_deformation_m``;
    ``state`` (a ``Tracker``'s) gives the previous frame's plane as the fit's warm start and keeps this one's."""
    plane, xn, yn = _fit_surface(det, frame, tcfg, rng, state.plane if state is not None else None)
    if state is not None:
        state.plane = plane.plane if plane is not None else None
    if plane is None:
        return "could not fit the object's surface (too few valid depth pixels)"
    res.surface_model = plane.kind
    if plane.inlier_fraction < MIN_SURFACE_INLIER_FRACTION:
        return (f"the object's top is not a surface: only {plane.inlier_fraction:.0%} of its pixels "
                f"lie within surface_inlier_m {tcfg.surface_inlier_m * 1e3:.1f} mm of the best plane or dome")
    defo = deformation_map(det.depth, det.aoi_mask, xn, yn, plane, frame.depth_scale_m)
    clock.lap("surface")
    floor = 0.5 * tcfg.min_deformation_m
    half = PEAK_HALF_WINDOW_PX if frame.intrinsics.width < WIDE_IMAGE_PX else PEAK_HALF_WINDOW_WIDE_PX
    maxima = best_scan_maxima(defo, det.origin_px, tcfg.scan, floor, half)
    res.maxima_px = maxima.uv()
    clock.lap("maxima")
    fitted = fit_line(maxima, tcfg, rng)
    if isinstance(fitted, str):
        res.max_deformation_m = max(median_of(maxima.value_m) if maxima.value_m.size else 0.0, 0.0)
        if maxima.t.size < tcfg.min_line_points:
            return (f"no deformation reaches min_deformation_m {tcfg.min_deformation_m * 1e3:.1f} mm "
                    f"({maxima.t.size} scan lines reach half of it)")
        return fitted
    median_def, res.max_deformation_m = kernels.support_depths(kernels.float_vector(maxima.value_m), fitted.inliers,
                                                               ROBUST_WINDOW, MAX_PERCENTILE)
    if median_def < tcfg.min_deformation_m:
        # Named apart from max_deformation_m (the robust deepest figure the result reports): the decision
        # is made on the median along the line.
        return (f"median deformation along the line {median_def * 1e3:.1f} mm (deepest "
                f"{res.max_deformation_m * 1e3:.1f} mm) is below min_deformation_m "
                f"{tcfg.min_deformation_m * 1e3:.1f} mm")
    model = extend_along(fitted, defo, det.origin_px, floor, res.max_deformation_m, half)
    scanned = int((fitted.t[-1] - fitted.t[0]) // maxima.stride) + 1
    confidence = min(1.0, int(fitted.inliers.sum()) / scanned) * min(
        1.0, median_def / (2.0 * tcfg.min_deformation_m))
    return model, plane, defo, median_def, confidence


#: Every frame's random draws (the RANSAC samples) start from this seed: a frame's result does not
#: depend on the frames before it through them.
RNG_SEED = 0
_RNG_START = np.random.default_rng(RNG_SEED).bit_generator.state


class _State:
    """What a ``Tracker`` carries from frame to frame besides the smoothing and the events: the last
    fitted plane of the object's top (the next surface fit's warm start, see ``fit_surface``), and a random
    generator that each frame restarts from ``RNG_SEED`` (resetting its state costs a fraction of making
    a new one)."""

    def __init__(self) -> None:
        self.plane: Plane | None = None
        self._rng = np.random.default_rng(RNG_SEED)

    def rng(self) -> np.random.Generator:
        """The generator, restarted: the draws ``np.random.default_rng(RNG_SEED)`` would make."""
        self._rng.bit_generator.state = _RNG_START
        return self._rng


def _run(frame: RGBDFrame, dcfg: DetectionConfig, tcfg: TrackerConfig,
         smoother: LineSmoother | None, state: _State | None = None) -> TrackResult:
    clock = _Clock()
    if frame.color_rgb.shape[:2] != frame.depth.shape[:2] or not frame.aligned:
        raise DeftrackError(
            f"frame {frame.index}: the tracker needs depth aligned to colour pixel for pixel, got colour "
            f"{frame.color_rgb.shape[1]}x{frame.color_rgb.shape[0]} and depth "
            f"{frame.depth.shape[1]}x{frame.depth.shape[0]} (aligned={frame.aligned})")
    res = TrackResult(frame=frame.index, stamp_s=frame.stamp_s, mode=tcfg.mode, found=False)
    det = detect_object(frame.color_rgb, frame.depth, dcfg)
    clock.lap("detect")
    if isinstance(det, str):
        return _done(res, clock, det)
    res.aoi_px = det.bbox_px
    intr = frame.intrinsics
    plane: Surface | None = None
    defo: np.ndarray | None = None
    median_def = 0.0
    if tcfg.mode == "paper":
        model, res.maxima_px, confidence = _paper(det, tcfg)
        clock.lap("maxima")
        if model is None:
            return _done(res, clock, "no AOI row has valid depth")
    else:
        rng = state.rng() if state is not None else np.random.default_rng(RNG_SEED)
        out = _surface_line(det, frame, tcfg, rng, res, clock, state)
        if isinstance(out, str):
            return _done(res, clock, out)
        model, plane, defo, median_def, confidence = out
    clock.lap("fit")

    if smoother is not None:
        model = smoother.update(model)
    x0, y0, w, h = det.bbox_px
    # Pixels, rays, the line on the top face, its depth and camera points in one compiled call: as a dozen
    # numpy calls on a few hundred points their per-call overhead was most of the stage. A lens with
    # distortion has its rays computed here.
    pinhole = not intr.has_distortion
    rays_in = _NO_RAYS if pinhole else pixel_rays(intr, model.uv())
    on_face = plane is not None and defo is not None
    if on_face:
        face = (defo, plane.R_camera_surface, plane.origin_camera_m, plane.coef, plane.newton_steps,
                plane.outline_pq_m, plane._inward_normals(), float(plane.outline_grow_m))
    else:
        face = _NO_FACE
    status, kept, uv, z_line, line_camera_m, d_line, surface_pts, ok, normals, deepest = kernels.line_output(
        kernels.float_vector(model.t), kernels.float_vector(model.s), model.scan == "rows", pinhole, rays_in,
        float(intr.ppx), float(intr.ppy), float(intr.fx), float(intr.fy), x0, y0, w, h, det.depth,
        float(frame.depth_scale_m), on_face, *face, float(tcfg.edge_margin_m), 3.0 * tcfg.surface_inlier_m,
        MAX_DEPTH_GAP_PX, float(median_def), int(tcfg.min_line_points), ROBUST_WINDOW, MAX_PERCENTILE)
    if status == 1:
        return _done(res, clock, f"the deformation's line has only {kept} points on the object's top face "
                                 f"(seen, and edge_margin_m {tcfg.edge_margin_m * 1e3:.1f} mm inside its edge)")
    if status == 2:
        return _done(res, clock, "no valid depth along the line")
    if on_face:
        # The figure of the line the tool follows: what lies on the top face, where it is seen.
        res.deformation_m = d_line
        res.max_deformation_m = deepest
        res.surface_camera_m = surface_pts
        res.on_top_face = ok
        res.top_face = TopFace(plane, tcfg.edge_margin_m)
        res.normal_camera = normals
    res.line_px = uv
    res.depth_m = z_line
    res.line_camera_m = line_camera_m
    res.shape = model.shape
    res.angle_deg = image_angle_deg(uv) if uv.shape[0] >= 2 else 0.0
    res.confidence = min(1.0, max(0.0, float(confidence)))
    res.found = True
    clock.lap("output")
    return _done(res, clock)


def track_frame(frame: RGBDFrame, detection_cfg: DetectionConfig, tracker_cfg: TrackerConfig) -> TrackResult:
    """Track one frame on its own (no smoothing, no events)."""
    return _run(frame, detection_cfg, tracker_cfg, None)


class Tracker:
    """Stateful tracker: ``track(frame)`` per frame in order; ``reset()`` between recordings."""

    def __init__(self, detection_cfg: DetectionConfig, tracker_cfg: TrackerConfig) -> None:
        self.detection_cfg = detection_cfg
        self.tracker_cfg = tracker_cfg
        self._smoother = LineSmoother(tracker_cfg.smoothing_alpha, tracker_cfg.max_jump_px)
        self._events = EventHysteresis(tracker_cfg.appear_frames, tracker_cfg.disappear_frames)
        self._state = _State()
        # The compiled kernels load (or compile) now, not on the first frame.
        kernels.warm_up()

    @property
    def present(self) -> bool:
        """Whether the deformation is currently considered present (after the hysteresis)."""
        return self._events.present

    def reset(self) -> None:
        self._smoother.reset()
        self._events.reset()
        self._state = _State()

    def track(self, frame: RGBDFrame) -> TrackResult:
        result = _run(frame, self.detection_cfg, self.tracker_cfg, self._smoother, self._state)
        result.events = self._events.update(result.found)
        if "disappeared" in result.events:
            self._smoother.reset()
        return result
