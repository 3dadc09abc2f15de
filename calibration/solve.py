"""``deftrack-calibrate solve``: detect the board in every image, solve with every method, validate, pick.

Rule for the best method (:func:`pick_best`): the lowest leave-one-out reprojection RMS in pixels, i.e.
how well a solution computed without an image predicts where that image's corners are, the figure the
table prints for every method (``loo_px``), among the solutions that agree with the joint refinement
within its uncertainty; within a small tie margin the joint refinement. It rewards accuracy on data the
solution has not seen, so a method cannot win by fitting noise. Without leave-one-out the score on all
images decides (corner residuals whitened by the corner noise plus the robot's pose noise, see
:func:`calibration.solvers.whitened_rms`).

The images' detection runs side by side on threads, and the leave-one-out folds in forked processes
beside the solves (:mod:`calibration.workers`: the closed forms' folds from before the solves on all
images, each refinement's folds after its solve); each image's detection is remembered by its content
(:mod:`calibration.detection_cache`); none of it changes a result.
"""

from __future__ import annotations

import datetime
import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from calibration.calib_file import TRANSFORM_KEY, HandEyeCalibration
from calibration.closed_forms import SUBSET_METHODS, leave_one_out_subsets
from calibration.dataset import Dataset, Sample, decode_image_gray
from calibration.detect import MIN_CORNERS as MIN_BOARD_CORNERS
from calibration.detect import BoardDetector, BoardPose, Detection
from calibration.detection_cache import DetectionCache
from calibration.metrics import (
    axxb_residuals,
    constant_scatter_mm,
    motion_geometry,
    overall_rms_px,
    per_sample_rms_px,
)
from calibration.model import CONSTANT_NAME, robot_motion
from calibration.solvers import (
    HAND_EYE_METHODS,
    REFINED,
    REFINED_PX,
    ROBOT_WORLD_METHODS,
    FoldStart,
    NoiseModel,
    Observation,
    Projector,
    expected_rms_px,
    held_out_start,
    pixel_sigma_from_pnp,
    pixels_start,
    refine_held_out,
    refine_pixels,
    refine_pixels_held_out,
    refine_with_noise,
    solve_hand_eye_subsets,
    solve_opencv,
    uncertainty,
    whitened_rms_many,
)
from calibration.workers import Forked, blas_single_threaded, default_workers, map_ordered
from deftrack.core.errors import CalibrationError
from deftrack.core.transforms import rotation_angle_deg, transform_error
from deftrack.core.yamlio import read_yaml

log = logging.getLogger(__name__)

ALL_METHODS = (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS, REFINED, REFINED_PX)
REFINEMENTS = (REFINED, REFINED_PX)
MIN_SAMPLES = 3


@dataclass
class SolveOptions:
    #: Images whose own PnP fit is worse than this are rejected (blur, a mis-detected corner).
    max_pnp_rms_px: float = 2.0
    #: A corner this many times the image's corner noise off the image's own board fit is dropped.
    corner_outlier_sigmas: float = 5.0
    #: After the solve, an image fitting worse than max(this, outlier_factor x median) is rejected.
    outlier_min_px: float = 3.0
    outlier_factor: float = 5.0
    #: The chosen solution must reproject all images within this, else the solve fails.
    max_rms_px: float = 15.0
    #: Two robot poses closer than this are one pose taken twice.
    duplicate_mm: float = 0.1
    duplicate_deg: float = 0.01
    #: Weak-geometry thresholds (warnings), and the motion below which no solve is attempted.
    warn_min_samples: int = 10
    warn_min_rotation_deg: float = 15.0
    warn_axis_spread: float = 0.2
    min_rotation_deg: float = 2.0
    #: Below these the solve still runs but the result is marked untrusted (see :func:`trust_reasons`).
    trust_min_samples: int = 6
    trust_min_rotation_deg: float = 10.0
    trust_min_axis_spread: float = 0.1
    #: Held-out images may reproject this many times worse than the noise model predicts.
    trust_max_held_out_factor: float = 3.0
    #: One image's held-out error this many times the median marks its robot pose as wrong.
    trust_sample_factor: float = 4.0
    #: The robot's reported-pose noise per axis at the reported TCP, weighed by the joint refinement.
    robot_sigma_mm: float = 0.05
    robot_sigma_deg: float = 0.01
    leave_one_out: bool = True
    methods: tuple[str, ...] = ALL_METHODS
    #: Threads for the images' detection; more than one also runs the leave-one-out folds in forked processes
    #: (None: the CPUs this process may use; the results do not depend on it).
    workers: int | None = None
    #: Remember each image's detection by its content (:mod:`calibration.detection_cache`).
    cache_detections: bool = True


@dataclass
class MethodResult:
    """One method's solution and its quality (NaN where it failed; ``error`` says why)."""

    name: str
    X: np.ndarray | None = None
    Y: np.ndarray | None = None
    rotation_deg: float = float("nan")
    translation_mm: float = float("nan")
    scatter_mm: float = float("nan")
    reprojection_rms_px: float = float("nan")
    loo_rms_px: float = float("nan")
    #: (n,) each image's reprojection RMS under the solution solved without it.
    loo_per_sample_px: np.ndarray | None = None
    #: RMS of the residuals on all images whitened by the fitted noise model (1: as small as the noise allows).
    score: float = float("nan")
    #: Standard error of X under the fitted noise model (refined only): RMS translation and rotation error.
    std_translation_mm: float = float("nan")
    std_rotation_deg: float = float("nan")
    error: str = ""
    #: Why the solution may not be chosen although it ran ("" when it may), see :func:`disagreement`.
    excluded: str = ""
    #: The noise model the joint refinement fitted (refined only).
    noise: NoiseModel | None = None

    def to_dict(self) -> dict:
        return {
            "rotation_deg": _num(self.rotation_deg), "translation_mm": _num(self.translation_mm),
            "scatter_mm": _num(self.scatter_mm), "reprojection_rms_px": _num(self.reprojection_rms_px),
            "loo_rms_px": _num(self.loo_rms_px), "score": _num(self.score),
            **({"std_translation_mm": _num(self.std_translation_mm),
                "std_rotation_deg": _num(self.std_rotation_deg)} if np.isfinite(self.std_translation_mm) else {}),
            **({"error": self.error} if self.error else {}),
            **({"excluded": self.excluded} if self.excluded else {}),
        }


def _num(v: float) -> float | None:
    return None if not np.isfinite(v) else round(float(v), 6)


def _noise_dict(refined: MethodResult | None) -> dict | None:
    """The noise model the refinement fitted (robot noise per axis at the reported TCP, corner noise per axis)."""
    if refined is None or refined.noise is None:
        return None
    n = refined.noise
    return {"pixel_sigma_px": _num(n.pixel_sigma_px), "robot_sigma_mm": _num(n.robot_sigma_m * 1000.0),
            "robot_sigma_deg": _num(n.robot_sigma_deg)}


@dataclass
class SolveReport:
    setup: str
    method: str
    X: np.ndarray
    Y: np.ndarray
    methods: dict[str, MethodResult]
    samples_used: list[str]
    samples_rejected: list[tuple[str, str]]
    warnings: list[str] = field(default_factory=list)
    per_sample_rms_px: dict[str, float] = field(default_factory=dict)
    geometry: dict = field(default_factory=dict)
    #: False when the data cannot support the result; ``reasons`` says why, one line each.
    trusted: bool = True
    reasons: list[str] = field(default_factory=list)
    #: The held-out RMS (px) the noise model with the stated robot noise predicts.
    expected_held_out_px: float = float("nan")

    @property
    def best(self) -> MethodResult:
        return self.methods[self.method]

    @property
    def key(self) -> str:
        return TRANSFORM_KEY[self.setup]

    def to_dict(self) -> dict:
        b = self.best
        return {
            "setup": self.setup,
            self.key: [[float(v) for v in row] for row in self.X],
            CONSTANT_NAME[self.setup]: [[float(v) for v in row] for row in self.Y],
            "method": self.method,
            "methods": {name: m.to_dict() for name, m in self.methods.items()},
            "rotation_deg": _num(b.rotation_deg),
            "translation_mm": _num(b.translation_mm),
            "scatter_mm": _num(b.scatter_mm),
            "reprojection_rms_px": _num(b.reprojection_rms_px),
            "loo_rms_px": _num(b.loo_rms_px),
            "std_translation_mm": _num(self.methods[REFINED].std_translation_mm) if REFINED in self.methods
            else None,
            "std_rotation_deg": _num(self.methods[REFINED].std_rotation_deg) if REFINED in self.methods else None,
            "noise": _noise_dict(self.methods.get(REFINED)),
            "samples_used": len(self.samples_used),
            "samples_rejected": [{"sample": n, "reason": r} for n, r in self.samples_rejected],
            "warnings": list(self.warnings),
            "geometry": {k: round(float(v), 4) for k, v in self.geometry.items()},
            "trusted": self.trusted,
            "reasons": list(self.reasons),
            "expected_held_out_px": _num(self.expected_held_out_px),
        }


def detect_samples(dataset: Dataset, detector: BoardDetector, options: SolveOptions
                   ) -> tuple[list[str], list[Observation], list[tuple[str, str]]]:
    """(names, observations, rejected (name, reason)) for every sample of ``dataset``.

    The images are read, detected and fitted side by side (:func:`calibration.workers.map_ordered`; each
    thread its own OpenCV detector), then taken in order; a duplicate pose's image is detected for nothing
    but never counts, and its read error, if any, is not raised. A detection already made of the same
    image content (``options.cache_detections``) is taken from the cache."""
    local = threading.local()
    cache = DetectionCache(detector) if options.cache_detections else None

    def detect(s: Sample) -> tuple[Detection, BoardPose, int] | str | CalibrationError:
        own = detector if options.workers == 1 else getattr(local, "detector", None)
        if own is None:  # OpenCV's detector objects are not shared between threads
            own = local.detector = BoardDetector(detector.board, detector.intrinsics)
        try:
            data = s.image_path.read_bytes()
        except OSError:
            return CalibrationError(f"{s.image_path}: not a readable image")
        key = cache.key(data) if cache is not None else ""
        known = cache.get(key, detector.board.corners_board_m) if cache is not None else None
        if known is None:
            try:
                known = own.detect(decode_image_gray(data, s.image_path))
            except CalibrationError as exc:
                return exc
            if cache is not None:
                cache.put(key, *known)
        det, why = known
        return why if det is None else drop_outlier_corners(own, det, options)

    found = map_ordered(detect, dataset.samples, options.workers)
    names, obs, rejected = [], [], []
    kept_poses: list[tuple[str, np.ndarray]] = []
    for s, result in zip(dataset.samples, found, strict=True):
        T_base_flange = dataset.T_base_flange(s)
        dup = next((n for n, T in kept_poses
                    if np.linalg.norm(T[:3, 3] - T_base_flange[:3, 3]) * 1000.0 < options.duplicate_mm
                    and rotation_angle_deg(T[:3, :3].T @ T_base_flange[:3, :3]) < options.duplicate_deg), None)
        if dup is not None:
            rejected.append((s.name, f"duplicate pose of {dup}"))
            continue
        if isinstance(result, CalibrationError):
            raise result
        if isinstance(result, str):
            rejected.append((s.name, result))
            continue
        det, pose, dropped = result
        if dropped:
            log.info("sample %s: %d corner(s) off the board's fit dropped", s.name, dropped)
        if not pose.rms_px <= options.max_pnp_rms_px:
            rejected.append((s.name, f"board pose fit {pose.rms_px:.2f} px > {options.max_pnp_rms_px} px"))
            continue
        kept_poses.append((s.name, T_base_flange))
        names.append(s.name)
        obs.append(Observation(robot_motion(dataset.setup, T_base_flange), pose.T_camera_board,
                               det.points_board_m, det.points_px, dataset.T_flange_tcp))
    for n, r in rejected:
        log.warning("sample %s rejected: %s", n, r)
    return names, obs, rejected


def drop_outlier_corners(detector: BoardDetector, det: Detection, options: SolveOptions
                         ) -> tuple[Detection, BoardPose, int]:
    """(detection, its PnP pose, corners dropped): corners whose distance from the image's own board fit is
    beyond ``options.corner_outlier_sigmas`` times the image's corner noise are removed one at a time, the
    worst first, and the pose refitted. A corner that a line drawn over the image or a reflection has
    moved is wrong in x and y together, so it goes as a whole; the joint refinement's robust loss then
    only has to deal with what is left. The noise is estimated robustly from the median distance (for
    Gaussian noise of sigma per axis the distance's median is 1.1774 sigma), floored at 0.1 px."""
    pose = detector.pose(det)
    dropped = 0
    while len(det.ids) > MIN_BOARD_CORNERS and dropped < len(det.ids) // 4 and np.all(np.isfinite(pose.T_camera_board)):
        e = np.linalg.norm(detector.project(pose.T_camera_board, det.points_board_m) - det.points_px, axis=1)
        sigma = max(float(np.median(e)) / 1.1774, 0.1)
        worst = int(np.argmax(e))
        if e[worst] <= options.corner_outlier_sigmas * sigma:
            break
        keep = np.arange(len(e)) != worst
        det = Detection(det.ids[keep], det.points_px[keep], det.points_board_m[keep])
        pose = detector.pose(det)
        dropped += 1
    return det, pose, dropped


@dataclass
class _Context:
    setup: str
    project: Projector
    #: The noise model every method is scored with (the refinement's fitted one, else the stated one).
    noise: NoiseModel
    #: The corner noise the pixel refinement fitted (a leave-one-out fold starts from it).
    pixel_sigma_px: float | None = None
    #: Per refinement, what its leave-one-out folds share (:class:`calibration.solvers.FoldStart`); a
    #: refinement without one has every fold fail.
    fold_starts: dict[str, FoldStart] = field(default_factory=dict)
    n_images: int = 0


def _solve_fold(name: str, obs: list[Observation], i: int) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of the OpenCV method ``name`` on ``obs`` without image i."""
    return solve_opencv(name, obs[:i] + obs[i + 1:])


def _refined_folds(name: str, ctx: _Context) -> list[tuple[np.ndarray, np.ndarray] | Exception]:
    """Per image i, (X, Y) of refinement ``name`` without image i, or why that fold failed. Every fold starts
    from the full solution (the joint refinement keeps the noise model the full solve fitted, a property of
    the robot and camera, not of one image: its fold is one weighted solve; the pixel refinement starts from
    the corner noise it fitted), all folds solved side by side."""
    start = ctx.fold_starts.get(name)
    if start is None:
        n = ctx.n_images
        return [CalibrationError(f"{name}: the noise model became singular (degenerate views)")] * n
    if name == REFINED:
        return refine_held_out(ctx.project, start)
    return refine_pixels_held_out(ctx.project, start)


def _evaluate(name: str, X: np.ndarray, Y: np.ndarray, obs: list[Observation], project: Projector) -> MethodResult:
    rot, trans = axxb_residuals(X, obs)
    return MethodResult(name, X, Y, rot, trans, constant_scatter_mm(X, obs), overall_rms_px(X, Y, obs, project))


def closed_form_held_out(obs: list[Observation], project: Projector, methods: Sequence[str]
                         ) -> dict[str, list[float | None] | Exception]:
    """Per closed form of ``methods`` (the refinements are skipped): per image i the pixel RMS of its corners
    under the method solved without image i (None where that fold fails), or the exception its folds
    raised. A method of :mod:`calibration.closed_forms` has all its folds solved in one pass."""
    out: dict[str, list[float | None] | Exception] = {}
    for name in methods:
        if name in REFINEMENTS:
            continue
        try:
            if name in SUBSET_METHODS:
                out[name] = held_out_rms_px(solve_hand_eye_subsets(name, obs, leave_one_out_subsets(len(obs))),
                                            obs, project)
                continue
            values: list[float | None] = []
            for i in range(len(obs)):
                try:
                    X, Y = _solve_fold(name, obs, i)
                except CalibrationError:
                    values.append(None)
                    continue
                values.append(float(per_sample_rms_px(X, Y, [obs[i]], project)[0]))
            out[name] = values
        except Exception as exc:  # noqa: BLE001 - raised where the method is scored (add_leave_one_out)
            out[name] = exc
    return out


def _refinement_held_out(r: MethodResult, obs: list[Observation], ctx: _Context) -> list[float | None]:
    """Per image i the pixel RMS of its corners under refinement ``r`` solved without image i (None where
    that fold fails), every fold started from the full solution (and its fitted noise)."""
    try:  # (a pixel refinement that ran has fitted its corner noise: without it there is no start)
        if r.name == REFINED:
            ctx.fold_starts[r.name] = held_out_start(obs, r.X, r.Y, ctx.project, ctx.noise, ctx.setup)
        elif ctx.pixel_sigma_px is not None:
            ctx.fold_starts[r.name] = pixels_start(obs, r.X, r.Y, ctx.project, ctx.pixel_sigma_px)
    except np.linalg.LinAlgError:
        pass  # its folds fail, as each fold's own whitening would
    return held_out_rms_px(_refined_folds(r.name, ctx), obs, ctx.project)


def held_out_rms_px(folds: list[tuple[np.ndarray, np.ndarray] | Exception], obs: list[Observation],
                    project: Projector) -> list[float | None]:
    """Per image k, the pixel RMS of its corners under fold k's (X, Y) (None where the fold failed), every
    image under its own fold's solution in one vectorised pass."""
    ok = [k for k, f in enumerate(folds) if not isinstance(f, Exception)]
    out: list[float | None] = [None] * len(folds)
    if ok:
        X = np.array([folds[k][0] for k in ok])
        Y = np.array([folds[k][1] for k in ok])
        for k, v in zip(ok, per_sample_rms_px(X, Y, [obs[k] for k in ok], project), strict=True):
            out[k] = float(v)
    return out


def _context(setup: str, obs: list[Observation], project: Projector, options: SolveOptions,
             results: dict[str, MethodResult] | None = None) -> _Context:
    """The noise model every method is scored with: the refinement's fitted one, else the stated one."""
    stated = NoiseModel(pixel_sigma_from_pnp(obs, project), options.robot_sigma_mm / 1000.0, options.robot_sigma_deg)
    results = results or {}
    fitted = results.get(REFINED)
    pixels = results.get(REFINED_PX)
    return _Context(setup, project, fitted.noise if fitted is not None and fitted.noise is not None else stated,
                    pixels.noise.pixel_sigma_px if pixels is not None and pixels.noise is not None else None,
                    n_images=len(obs))


def forking(options: SolveOptions) -> bool:
    """Whether leave-one-out work runs in processes of its own (:class:`calibration.workers.Forked`): with more
    than one worker, where the platform forks."""
    workers = default_workers() if options.workers is None else options.workers
    return workers > 1 and Forked.available()


@dataclass
class ClosedFormFolds:
    """:func:`closed_form_held_out` of ``obs`` being computed in a process of its own, started before the
    solves on all images (it needs none of them), so that it runs beside them."""

    obs: list[Observation]
    child: Forked

    @classmethod
    def start(cls, obs: list[Observation], project: Projector, options: SolveOptions) -> ClosedFormFolds | None:
        if len(obs) <= MIN_SAMPLES or not forking(options):
            return None
        return cls(obs, Forked(lambda _: closed_form_held_out(obs, project, options.methods), None))


def add_leave_one_out(setup: str, results: dict[str, MethodResult], obs: list[Observation], project: Projector,
                      options: SolveOptions, closed_forms: ClosedFormFolds | None = None) -> None:
    """Fill ``loo_rms_px`` of every successful method (needs more than the minimum sample count).
    ``closed_forms``: the closed forms' folds already started on ``obs`` (used only if ``obs`` is the same
    list; else stopped)."""
    if closed_forms is not None and closed_forms.obs is not obs:
        closed_forms.child.cancel()  # started on images the outlier check has since changed
        closed_forms = None
    if len(obs) <= MIN_SAMPLES:
        return
    ctx = _context(setup, obs, project, options, results)
    todo = [r for r in results.values() if not r.error]
    refinements = [r for r in todo if r.name in REFINEMENTS]
    # Every (method, fold) is independent; a closed form (but Tsai's) or a refinement solves all its folds in
    # one stacked pass. Their numpy holds Python's lock for most of its time, so two threads would only
    # take turns at it: with more than one worker each refinement's folds run in a process of their own
    # while this one does the closed forms (unless those run already, see ClosedFormFolds).
    children = ([(r.name, Forked(lambda r: _refinement_held_out(r, obs, ctx), r)) for r in refinements]
                if forking(options) else [])
    held: dict[str, list[float | None] | Exception] = {}
    try:
        held.update(closed_forms.child.result() if closed_forms is not None else
                    closed_form_held_out(obs, project, [r.name for r in todo]))
        if not children:
            held.update({r.name: _refinement_held_out(r, obs, ctx) for r in refinements})
    finally:
        for name, child in children:  # every child waited for, also when this one raised
            try:
                held[name] = child.result()
            except Exception as exc:  # noqa: BLE001 - raised below as the in-process folds would raise it
                held[name] = exc
    for r in todo:
        per_fold = held[r.name]
        if isinstance(per_fold, Exception):
            raise per_fold
        r.loo_per_sample_px = None if any(v is None for v in per_fold) else np.array(per_fold)
        if r.loo_per_sample_px is not None:
            r.loo_rms_px = float(np.sqrt(np.mean(r.loo_per_sample_px ** 2)))


def solve_observations(setup: str, obs: list[Observation], project: Projector,
                       options: SolveOptions | None = None, leave_one_out: bool | None = None
                       ) -> dict[str, MethodResult]:
    """Every requested method on ``obs``; the refinement starts from the closed form that reprojects best."""
    options = options or SolveOptions()
    ctx = _context(setup, obs, project, options)
    results: dict[str, MethodResult] = {}
    for name in options.methods:
        if name in REFINEMENTS:
            continue
        try:
            X, Y = solve_opencv(name, obs)
            results[name] = _evaluate(name, X, Y, obs, project)
        except CalibrationError as exc:
            results[name] = MethodResult(name, error=str(exc))
        except Exception as exc:  # noqa: BLE001 - an OpenCV failure is one method's result, not the run's
            results[name] = MethodResult(name, error=f"{name}: {exc.__class__.__name__}: {exc}".splitlines()[0])
    ok = [r for r in results.values() if not r.error and np.isfinite(r.reprojection_rms_px)]
    start = min(ok, key=lambda r: r.reprojection_rms_px) if ok else None
    for name in (m for m in REFINEMENTS if m in options.methods):
        if start is None:
            results[name] = MethodResult(name, error=f"{name}: no closed-form solution to start from")
            continue
        try:
            if name == REFINED:
                X, Y, fitted = refine_with_noise(obs, start.X, start.Y, project, ctx.noise, setup)
            else:
                X, Y, sigma_px = refine_pixels(obs, start.X, start.Y, project)
                fitted = NoiseModel(sigma_px, 0.0, 0.0)
            results[name] = _evaluate(name, X, Y, obs, project)
            results[name].noise = fitted
            if name == REFINED:
                results[name].std_translation_mm, results[name].std_rotation_deg = uncertainty(
                    obs, X, Y, project, fitted, setup)
        except CalibrationError as exc:
            results[name] = MethodResult(name, error=str(exc))
    scored = _context(setup, obs, project, options, results)
    done = [r for r in results.values() if not r.error]
    if done:  # every solution scored in one pass
        per_image = whitened_rms_many(obs, [r.X for r in done], [r.Y for r in done], project, scored.noise, setup)
        for r, w in zip(done, per_image, strict=True):
            r.score = float(np.sqrt(np.mean(w ** 2)))
    if options.leave_one_out if leave_one_out is None else leave_one_out:
        add_leave_one_out(setup, results, obs, project, options)
    return results


def usable_results(results: dict[str, MethodResult]) -> list[MethodResult]:
    """The methods that gave a solution; raises :class:`CalibrationError` with every reason when none did."""
    ok = [r for r in results.values() if not r.error and np.isfinite(r.reprojection_rms_px)]
    if not ok:
        reasons = "; ".join(r.error for r in results.values() if r.error) or "no method ran"
        raise CalibrationError(f"every solver failed: {reasons}")
    return ok


#: Held-out RMS figures closer than this fraction are a tie, which the joint refinement wins.
LOO_TIE = 0.02
#: A solution further than this many of the joint refinement's standard errors from it is not chosen.
MAX_DISAGREEMENT_SIGMAS = 3.0


def disagreement(result: MethodResult, results: dict[str, MethodResult]) -> str:
    """Why ``result`` may not be chosen ("" when it may): it lies further from the joint refinement (the
    maximum-likelihood solution under the fitted noise model) than its uncertainty allows. A fit that
    predicts held-out pixels better by that much does it by absorbing the robot's pose errors into the
    camera transform (fitting pixels with the robot taken as exact can move it centimetres), which would
    misplace every point the camera sees."""
    ref = results.get(REFINED)
    if (result.name == REFINED or ref is None or ref.error or ref.X is None
            or not np.isfinite(ref.std_translation_mm) or not np.isfinite(ref.std_rotation_deg)):
        return ""
    dt_m, dr_deg = transform_error(result.X, ref.X)
    limit_mm = MAX_DISAGREEMENT_SIGMAS * ref.std_translation_mm
    limit_deg = MAX_DISAGREEMENT_SIGMAS * ref.std_rotation_deg
    if dt_m * 1000.0 <= limit_mm and dr_deg <= limit_deg:
        return ""
    return (f"{dt_m * 1000.0:.1f} mm / {dr_deg:.2f} deg from {REFINED}, beyond {MAX_DISAGREEMENT_SIGMAS:g} of its "
            f"standard errors ({limit_mm:.1f} mm / {limit_deg:.2f} deg)")


def pick_best(results: dict[str, MethodResult]) -> str:
    """The method whose solutions predict held-out images best: the lowest leave-one-out reprojection RMS
    in pixels (the figure the table prints for every method), among the solutions that agree with the joint
    refinement within its uncertainty (:func:`disagreement`); within ``LOO_TIE`` of it, the joint refinement.
    Where no leave-one-out was run, the lowest
    score on all images (residuals in units of the fitted noise, which a fit cannot lower by chasing one
    image's robot error)."""
    ok = usable_results(results)
    for r in ok:
        r.excluded = disagreement(r, results)
    ok = [r for r in ok if not r.excluded] or ok

    def key(r: MethodResult) -> tuple[float, float, float]:
        return (r.loo_rms_px if np.isfinite(r.loo_rms_px) else np.inf,
                r.score if np.isfinite(r.score) else np.inf, r.reprojection_rms_px)
    best = min(ok, key=key)
    ml = results.get(REFINED)
    if (ml is not None and ml in ok and best is not ml and np.isfinite(ml.loo_rms_px)
            and ml.loo_rms_px <= (1.0 + LOO_TIE) * best.loo_rms_px):
        # A difference this small is within the leave-one-out figure's own scatter: no evidence against
        # the maximum-likelihood solution.
        return REFINED
    return best.name


def geometry_warnings(obs: list[Observation], options: SolveOptions) -> tuple[dict, list[str]]:
    """Measures of the robot motion, the warnings they call for; raises when no solve can succeed."""
    geo = motion_geometry([o.G for o in obs])
    if geo["max_rotation_deg"] < options.min_rotation_deg:
        raise CalibrationError(
            f"near-degenerate motion: the samples differ by at most {geo['max_rotation_deg']:.2f} deg of "
            f"rotation (need well over {options.min_rotation_deg} deg; rotate the tool between samples)"
        )
    warns = []
    if len(obs) < options.warn_min_samples:
        warns.append(f"only {len(obs)} samples (use {options.warn_min_samples} or more for a reliable result)")
    if geo["max_rotation_deg"] < options.warn_min_rotation_deg:
        warns.append(f"little rotation between samples (at most {geo['max_rotation_deg']:.1f} deg; aim for "
                     f"{options.warn_min_rotation_deg:.0f} deg or more)")
    if geo["axis_spread"] < options.warn_axis_spread:
        warns.append(f"rotations are nearly about one axis (spread {geo['axis_spread']:.2f}); rotate about "
                     "at least two different axes")
    return geo, warns


def rotations_look_like_degrees(dataset: Dataset) -> str:
    """A reason ("" if none): rotation vectors longer than 2 pi in ``samples.yaml`` (in radians one is at
    most pi; a tool pointing down is near pi, which written in degrees is near 180)."""
    written = [s.tcp_pose for s in dataset.samples if s.tcp_pose is not None]
    if len(written) < len(dataset.samples):  # samples made in code, not read from a file: read the file
        data = read_yaml(dataset.root / "samples.yaml", "samples file", CalibrationError)
        written = [np.asarray(e["tcp_pose"], dtype=float) for e in data.get("samples", [])
                   if isinstance(e, dict) and "tcp_pose" in e]
    norms = [float(np.linalg.norm(v[3:])) for v in written]
    if norms and max(norms) > 2.0 * np.pi:
        return (f"robot rotations look like degrees: tcp_pose rotation vectors up to {max(norms):.1f} long in "
                f"{dataset.root / 'samples.yaml'} (in radians they are at most pi); write them in radians")
    return ""


def trust_reasons(obs: list[Observation], names: list[str], geo: dict, best: MethodResult,
                  expected_px: float, options: SolveOptions) -> list[str]:
    """Why the result cannot be trusted, one line each (empty: it can)."""
    reasons = []
    if len(obs) < options.trust_min_samples:
        reasons.append(f"too few samples: {len(obs)} used (need {options.trust_min_samples} for a trusted result, "
                       f"{options.warn_min_samples} or more recommended)")
    if geo["max_rotation_deg"] < options.trust_min_rotation_deg:
        reasons.append(f"too little rotation: the samples differ by at most {geo['max_rotation_deg']:.1f} deg "
                       f"(need {options.trust_min_rotation_deg:g}; aim for {options.warn_min_rotation_deg:g} or more)")
    if geo["axis_spread"] < options.trust_min_axis_spread:
        reasons.append(f"rotations about one axis only (planar motion, axis spread {geo['axis_spread']:.2f}, need "
                       f"{options.trust_min_axis_spread:g}): the camera's offset along that axis is undetermined")
    held_out = best.loo_per_sample_px
    if held_out is not None and np.isfinite(expected_px):
        median = float(np.median(held_out))
        bad = [(names[i], e) for i, e in enumerate(held_out)
               if e > options.trust_sample_factor * median and e > options.trust_max_held_out_factor * expected_px]
        if bad:
            listed = ", ".join(f"{n} ({e:.1f} px)" for n, e in bad[:5])
            reasons.append(f"robot poses that do not fit the others: held out, {listed} against a median of "
                           f"{median:.2f} px; check those poses or leave those samples out")
        if best.loo_rms_px > options.trust_max_held_out_factor * expected_px:
            reasons.append(f"held-out images reproject at {best.loo_rms_px:.2f} px RMS, "
                           f"{best.loo_rms_px / expected_px:.0f}x the {expected_px:.2f} px that the corner noise and "
                           f"the stated robot accuracy ({options.robot_sigma_mm:g} mm, {options.robot_sigma_deg:g} "
                           "deg) support; check the poses, or state the robot's accuracy (--robot-sigma-mm/-deg)")
    return reasons


def solve_dataset(dataset: Dataset, options: SolveOptions | None = None) -> SolveReport:
    """Detect, solve with every method, reject images the solution contradicts, validate and pick the best.

    The BLAS library runs on one thread meanwhile (:func:`calibration.workers.blas_single_threaded`)."""
    with blas_single_threaded():
        return _solve_dataset(dataset, options or SolveOptions())


def _solve_dataset(dataset: Dataset, options: SolveOptions) -> SolveReport:
    bad = [m for m in options.methods if m not in ALL_METHODS]
    if bad:
        raise CalibrationError(f"unknown method(s) {', '.join(bad)}; expected some of {', '.join(ALL_METHODS)}")
    degrees = rotations_look_like_degrees(dataset)
    if degrees:
        # Refused before the work: no solution of such poses means anything.
        raise CalibrationError(degrees)
    detector = BoardDetector(dataset.board, dataset.intrinsics)
    names, obs, rejected = detect_samples(dataset, detector, options)
    project = detector.project
    started: list[ClosedFormFolds] = []
    try:
        return _solve_samples(dataset, options, names, obs, rejected, project, started)
    finally:
        for closed_forms in started:  # (a no-op for one whose result was taken)
            closed_forms.child.cancel()


def _solve_samples(dataset: Dataset, options: SolveOptions, names: list[str], obs: list[Observation],
                   rejected: list[tuple[str, str]], project: Projector, started: list[ClosedFormFolds]
                   ) -> SolveReport:
    """:func:`solve_dataset` from the detected samples; a leave-one-out started here is put in ``started``."""
    for _ in range(2):
        if len(obs) < MIN_SAMPLES:
            detail = "; ".join(f"{n}: {r}" for n, r in rejected[:5])
            raise CalibrationError(
                f"{dataset.root}: too few usable samples: {len(obs)} of {len(dataset.samples)} "
                f"(need at least {MIN_SAMPLES})" + (f"; rejected {detail}" if detail else "")
            )
        geo, warns = geometry_warnings(obs, options)
        if options.leave_one_out and not started:
            # The closed forms' folds need none of the solves on all images: they run beside them.
            started += [c for c in [ClosedFormFolds.start(obs, project, options)] if c is not None]
        results = solve_observations(dataset.setup, obs, project, options, leave_one_out=False)
        # Images that contradict the rest are found by plain pixels: they also inflate the fitted noise
        # model the score relies on, so the score is only trusted once they are gone.
        best = min(usable_results(results), key=lambda r: r.reprojection_rms_px)
        rms = per_sample_rms_px(best.X, best.Y, obs, project)
        limit = max(options.outlier_min_px, options.outlier_factor * float(np.median(rms)))
        outliers = [i for i, e in enumerate(rms) if e > limit]
        if not outliers or len(obs) - len(outliers) < MIN_SAMPLES:
            break
        for i in outliers:
            msg = (f"inconsistent with the other samples ({rms[i]:.1f} px after the solve, limit {limit:.1f} px):"
                   " image and pose may not belong together")
            log.warning("sample %s rejected: %s", names[i], msg)
            rejected.append((names[i], msg))
        keep = [i for i in range(len(obs)) if i not in outliers]
        names, obs = [names[i] for i in keep], [obs[i] for i in keep]
    if options.leave_one_out:
        add_leave_one_out(dataset.setup, results, obs, project, options, started[0] if started else None)
    method = pick_best(results)
    best = results[method]
    if best.reprojection_rms_px > options.max_rms_px:
        raise CalibrationError(
            f"{dataset.root}: solve failed: the best solution ({method}) reprojects at "
            f"{best.reprojection_rms_px:.1f} px RMS (limit {options.max_rms_px} px); check that images and "
            "poses belong together, the setup and the tcp_offset"
        )
    for w in warns:
        log.warning("%s", w)
    rms = per_sample_rms_px(best.X, best.Y, obs, project)
    stated = NoiseModel(pixel_sigma_from_pnp(obs, project), options.robot_sigma_mm / 1000.0, options.robot_sigma_deg)
    expected = expected_rms_px(obs, best.X, best.Y, project, stated, dataset.setup)
    reasons = trust_reasons(obs, names, geo, best, expected, options)
    for r in reasons:
        log.warning("untrusted: %s", r)
    return SolveReport(dataset.setup, method, best.X, best.Y, results, names, rejected, warns,
                       dict(zip(names, map(float, rms), strict=True)), geo, not reasons, reasons, expected)


def tool_version() -> str:
    try:
        return version("deftrack")
    except PackageNotFoundError:
        return "unknown"


def report_to_calibration(report: SolveReport, dataset: Dataset) -> HandEyeCalibration:
    """The calibration file content: setup, the transform, and metadata describing how it was obtained."""
    b = report.best
    date = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    meta = {
        "trusted": report.trusted,
        "reasons": list(report.reasons),
        "quality": {
            "held_out_px": _num(b.loo_rms_px), "residual_mm": _num(b.translation_mm),
            "residual_deg": _num(b.rotation_deg), "sample_count": len(report.samples_used), "date": date,
        },
        "method": report.method,
        "residuals": {
            "rotation_deg": _num(b.rotation_deg), "translation_mm": _num(b.translation_mm),
            "scatter_mm": _num(b.scatter_mm), "reprojection_rms_px": _num(b.reprojection_rms_px),
            "loo_rms_px": _num(b.loo_rms_px),
        },
        "noise": _noise_dict(report.methods.get(REFINED)),
        "sample_count": len(report.samples_used),
        "samples_rejected": len(report.samples_rejected),
        "date": date,
        "intrinsics": dataset.intrinsics.to_dict(),
        "board": dataset.board.to_dict(),
        CONSTANT_NAME[report.setup]: [[float(v) for v in row] for row in report.Y],
        "tool": f"deftrack-calibrate {tool_version()}",
        "warnings": list(report.warnings),
    }
    return HandEyeCalibration(report.setup, report.X, meta)
