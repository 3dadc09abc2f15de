"""Hand-eye solvers: OpenCV's closed forms (``calibrateHandEye``, ``calibrateRobotWorldHandEye``) and a joint
refinement of X and Y by reprojection error over every image (see :mod:`calibration.model`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from calibration.closed_forms import SAMPLE_METHODS, SUBSET_METHODS, PairTerms, SampleTerms
from calibration.detect import Projector
from calibration.model import constant_per_sample, invert_many, mean_constants, mean_transform
from deftrack.core.errors import CalibrationError
from deftrack.core.transforms import invert, make_transform, rotvecs_to_matrices

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
REFINED = "refined"
#: The refinement that minimises plain pixel error, the robot poses taken as exact.
REFINED_PX = "refined_px"


@dataclass
class Observation:
    """What one sample contributes: robot motion ``G`` (4, 4), PnP ``C`` = T_camera_board (4, 4), and the
    detected corners (``points_board_m`` (N, 3), ``points_px`` (N, 2)). ``T_flange_tcp`` (4, 4) is the TCP
    the robot reported its pose at: the pose noise is modelled there, where the controller states it."""

    G: np.ndarray
    C: np.ndarray
    points_board_m: np.ndarray
    points_px: np.ndarray
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))

    @cached_property
    def G_inv(self) -> np.ndarray:
        """(4, 4) inv(G), computed once: every closed form of every leave-one-out fold needs it."""
        return invert(self.G)


@dataclass
class Views:
    """Every observation stacked for one vectorised pass: ``n`` images, ``M`` corners in all, image by image.

    G, T_flange_tcp : (n, 4, 4) as in :class:`Observation`.
    points_board_m (M, 3), points_px (M, 2) : every image's corners, concatenated in image order.
    index (M,) : the image each corner belongs to; starts (n,) : where each image's corners begin;
    slot (M,) : the corner's place within its image (for the padded (n, N_max, ...) layout).
    """

    G: np.ndarray
    T_flange_tcp: np.ndarray
    points_board_m: np.ndarray
    points_px: np.ndarray
    index: np.ndarray
    starts: np.ndarray
    slot: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.slot is None:
            self.slot = np.arange(len(self.index)) - self.starts[self.index]
        self.n_max = int(self.slot.max()) + 1 if len(self.slot) else 0

    def padded(self, values: np.ndarray) -> np.ndarray:
        """(n, 2 N_max, k) per image the rows of per-corner (M, 2, ...) ``values``, zeros where an image has
        fewer corners: each image's block then is one matrix for batched linear algebra."""
        rows = values.reshape(len(values), 2, -1)
        out = np.zeros((len(self.G), self.n_max, 2, rows.shape[2]))
        out[self.index, self.slot] = rows
        return out.reshape(len(self.G), 2 * self.n_max, rows.shape[2])

    def unpadded(self, padded: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """Per-corner values of ``shape`` (M, 2, ...) back from the padded layout of :meth:`padded`."""
        n = len(self.G)
        return padded.reshape(n, self.n_max, 2, -1)[self.index, self.slot].reshape(shape)

    @classmethod
    def of(cls, obs: list[Observation]) -> Views:
        counts = np.array([len(o.points_px) for o in obs], dtype=int)
        return cls(np.array([o.G for o in obs], dtype=float), np.array([o.T_flange_tcp for o in obs], dtype=float),
                   np.concatenate([o.points_board_m for o in obs]).astype(float),
                   np.concatenate([o.points_px for o in obs]).astype(float),
                   np.repeat(np.arange(len(obs)), counts), np.r_[0, np.cumsum(counts)[:-1]].astype(int))

    def per_image(self, values: np.ndarray) -> np.ndarray:
        """(n, ...) the sum over each image's corners of per-corner ``values`` (M, ...)."""
        return np.add.reduceat(values, self.starts, axis=0)

    @property
    def counts(self) -> np.ndarray:
        return np.bincount(self.index, minlength=len(self.G))


def _inverse(X: np.ndarray) -> np.ndarray:
    """inv(X) of one rigid transform (4, 4) or of one per image (n, 4, 4)."""
    return invert(X) if X.ndim == 2 else invert_many(X)


def predict_px(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector,
               G: np.ndarray | None = None) -> np.ndarray:
    """(M, 2) every corner where the model inv(X) G_i Y puts it (``G`` (n, 4, 4) defaults to the views').
    X and Y are (4, 4), or (n, 4, 4) one per image (the images of several solves stacked, see :class:`_Problems`)."""
    return project.many(_inverse(X) @ (views.G if G is None else G) @ Y, views.points_board_m, views.index)


def _checked(X: np.ndarray, Y: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    error = _check_many(X[None], Y[None], name)[0]
    if error is not None:
        raise error
    return X, Y


def _check_many(X: np.ndarray, Y: np.ndarray, name: str) -> list[CalibrationError | None]:
    """Per solution k of (K, 4, 4) X and Y, None or why it is no solution: NaN entries, or a rotation that is
    not one (X is checked first, then Y, each for NaN first), all K in one pass."""
    reasons = []
    for T in (X, Y):
        R = T[:, :3, :3]
        finite = np.all(np.isfinite(T), axis=(1, 2))
        with np.errstate(invalid="ignore"):
            rotation = ((np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) <= 1e-3)
                        & ~(np.linalg.det(np.where(finite[:, None, None], R, 0.0)) < 0))
        reasons += [~finite, ~rotation]
    messages = ("the solver returned NaN", "the solver returned an invalid rotation") * 2
    out: list[CalibrationError | None] = []
    for k in range(len(X)):
        first = next((m for bad, m in zip(reasons, messages, strict=True) if bad[k]), None)
        out.append(None if first is None else CalibrationError(f"{name}: {first}"))
    return out


def solve_opencv(method: str, obs: list[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) from one OpenCV method. ``calibrateHandEye`` gives X, Y is then averaged over samples;
    ``calibrateRobotWorldHandEye`` gives both. Every method but Tsai's is computed in
    :mod:`calibration.closed_forms` (the same equations and results, for many subsets at once)."""
    if method in SUBSET_METHODS:
        solution = solve_hand_eye_subsets(method, obs, np.arange(len(obs))[None])[0]
        if isinstance(solution, CalibrationError):
            raise solution
        return solution
    if method in HAND_EYE_METHODS:
        Gs = [o.G for o in obs]
        Cs = [o.C for o in obs]
        # OpenCV's "gripper2base" is inv(G) in both set-ups; "cam2gripper" is then X.
        Hs = [o.G_inv for o in obs]
        R, t = cv2.calibrateHandEye(
            [H[:3, :3] for H in Hs], [H[:3, 3].reshape(3, 1) for H in Hs],
            [C[:3, :3] for C in Cs], [C[:3, 3].reshape(3, 1) for C in Cs],
            method=HAND_EYE_METHODS[method],
        )
        X = make_transform(np.asarray(R), np.asarray(t).reshape(3))
        if not np.all(np.isfinite(X)):
            raise CalibrationError(f"{method}: the solver returned NaN")
        Y = mean_transform(constant_per_sample(X, Gs, Cs, Hs))
        return _checked(X, Y, method)
    raise CalibrationError(f"unknown method {method!r}")


def solve_hand_eye_subsets(method: str, obs: list[Observation], subsets: np.ndarray
                           ) -> list[tuple[np.ndarray, np.ndarray] | CalibrationError]:
    """Per subset ((m, s) sample indices, ascending) the (X, Y) of one method of :mod:`calibration.closed_forms`
    (``SUBSET_METHODS``) solved on those samples alone, or the error that method gave. A pairwise method gives
    X, and Y is averaged over the subset's samples as in :func:`solve_opencv`; a robot-world one gives both
    (OpenCV solves A X' = Z B with A = T_camera_board ("world2cam"), B = G ("base2gripper"):
    C_i inv(Y) = inv(X) G_i, so X' = inv(Y) and Z = inv(X)). All subsets in one batched pass."""
    C = np.array([o.C for o in obs])
    singular = [CalibrationError(f"{method}: the motions leave the solver's equations singular")] * len(subsets)
    if method in SAMPLE_METHODS:
        try:
            T_base_world, T_gripper_camera, ok = SampleTerms(C, np.array([o.G for o in obs])).solve(method, subsets)
        except np.linalg.LinAlgError:
            return singular
        out: list[tuple[np.ndarray, np.ndarray] | CalibrationError] = []
        for Xp, Z, good in zip(T_base_world, T_gripper_camera, ok, strict=True):
            try:
                if not good:
                    raise CalibrationError(f"{method}: the solver returned NaN")
                out.append(_checked(invert(Z), invert(Xp), method))
            except CalibrationError as exc:
                out.append(exc)
        return out
    G_inv = np.array([o.G_inv for o in obs])
    try:
        Xs, ok = PairTerms(G_inv, C).solve(method, subsets)
    except np.linalg.LinAlgError:  # the motions leave the equations singular (e.g. one rotation axis only)
        return singular
    # Y averaged over each subset's samples, every subset whose X could be read in one pass.
    good = np.flatnonzero(ok)
    Ys = mean_constants(Xs[good], G_inv, C, np.asarray(subsets)[good])
    errors = _check_many(Xs[good], Ys, method)
    out = [CalibrationError(f"{method}: the solver returned NaN or no rotation")] * len(subsets)
    for k, Y, error in zip(good, Ys, errors, strict=True):
        out[k] = error if error is not None else (Xs[k], Y)
    return out


def _compose(T0: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """(S, 4, 4) T0 exp(delta) of (S, 4, 4) transforms and (S, 6) steps (rotation vector, translation): the
    rotation by :func:`deftrack.core.transforms.rotvecs_to_matrices`."""
    E = np.zeros((len(delta), 4, 4))
    E[:, :3, :3] = rotvecs_to_matrices(delta[:, :3])
    E[:, :3, 3], E[:, 3, 3] = delta[:, 3:], 1.0
    return T0 @ E


@dataclass
class NoiseModel:
    """The measurement noise the refinement weighs residuals by.

    pixel_sigma_px : corner detection noise per image coordinate (px); estimated from the PnP fits.
    robot_sigma_m, robot_sigma_deg : the robot's reported-pose noise per axis (m, deg), at the reported TCP.
    """

    pixel_sigma_px: float = 0.2
    robot_sigma_m: float = 0.05e-3
    robot_sigma_deg: float = 0.01


def pixel_sigma_from_pnp(obs: list[Observation], project: Projector) -> float:
    """Corner noise per coordinate (px) estimated from every image's own PnP residuals (6 dof per image)."""
    views = Views.of(obs)
    d = project.many(np.array([o.C for o in obs]), views.points_board_m, views.index) - views.points_px
    dof = 2 * len(d) - 6 * len(obs)
    return float(np.sqrt(float(np.sum(d * d)) / max(dof, 1)))


def refine(obs: list[Observation], X0: np.ndarray, Y0: np.ndarray, project: Projector,
           noise: NoiseModel | None = None, setup: str = "eye_to_hand", loss: str = "huber",
           f_scale: float = 3.0, adapt_robot_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Jointly refine X and Y by maximum likelihood over every detected corner of every image.

    The reported robot poses are not taken as exact: an error of the reported TCP pose
    (``noise.robot_sigma_*``) moves all corners of an image together, so each image's residuals get the
    covariance
    ``pixel_sigma^2 I + J S J^T`` (J: corner motion per TCP-pose error at the current solution, S: the
    robot's pose covariance), which is the robot error marginalised out. To first order this is the full
    bundle adjustment that estimates a small pose correction per sample with a Gaussian prior of the
    robot's noise, with 12 unknowns instead of 12 + 6 n. Residuals are whitened with it and pass a robust
    ``loss`` with scale ``f_scale`` sigmas, so a few bad corners cannot pull the solution.

    With ``adapt_robot_noise`` the stated robot noise is a floor: the robot's rotation and translation
    noise are each raised to what makes the residuals most likely (:func:`_fit_robot_var`) and the solve
    is repeated until the noise model settles.
    """
    X, Y, _ = refine_with_noise(obs, X0, Y0, project, noise, setup, loss, f_scale, adapt_robot_noise)
    return X, Y


def refine_with_noise(obs: list[Observation], X0: np.ndarray, Y0: np.ndarray, project: Projector,
                      noise: NoiseModel | None = None, setup: str = "eye_to_hand", loss: str = "huber",
                      f_scale: float = 3.0, adapt_robot_noise: bool = True
                      ) -> tuple[np.ndarray, np.ndarray, NoiseModel]:
    """:func:`refine`, also returning the noise model it ended with (the robot noise the data called for)."""
    noise = noise or NoiseModel()
    views = Views.of(obs)
    sig_px = max(noise.pixel_sigma_px, 1e-3)
    floor_var = _robot_var(noise)
    robot_var = floor_var
    X, Y = X0, Y0
    for _ in range(5 if adapt_robot_noise else 1):
        try:
            X, Y, _ = _refine_once(views, X, Y, project, sig_px, robot_var, setup, loss, f_scale)
            if not adapt_robot_noise:
                break
            fitted = _fit_robot_var(views, X, Y, project, sig_px, floor_var, setup)
        except np.linalg.LinAlgError:
            raise CalibrationError(f"{REFINED}: the noise model became singular (degenerate views)") from None
        done = np.all(np.abs(np.sqrt(fitted / robot_var) - 1.0) < 0.1)
        robot_var = fitted
        if done:
            break
    fitted_model = NoiseModel(sig_px, float(np.sqrt(robot_var[3])), float(np.degrees(np.sqrt(robot_var[0]))))
    return X, Y, fitted_model


@dataclass
class FoldStart:
    """What the leave-one-out folds of one refinement share, all started from its full solution (X, Y): the
    whitening of every image there, and the whitened residuals (M, 2) and their derivative (M, 2, 12)
    there. Each image's are its own, so a fold's are these less one image's, computed once for all folds
    instead of once in each; the folds are then solved side by side (:meth:`problems`, :func:`_refine_many`)."""

    views: Views
    X: np.ndarray
    Y: np.ndarray
    whitening: Whitening
    r: np.ndarray
    J: np.ndarray

    @classmethod
    def at(cls, obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector, sig_px: float,
           robot_var: np.ndarray, setup: str) -> FoldStart:
        views = Views.of(obs)
        whiten = _whitener(views, X, Y, project, sig_px, robot_var, setup, all_images=True)
        r = whiten(predict_px(views, X, Y, project) - views.points_px)
        return cls(views, X, Y, whiten, r, whiten(_residual_jacobian(views, X, Y, project)[1]))

    def problems(self, folds: list[int]) -> tuple[_Problems, tuple[np.ndarray, np.ndarray]]:
        """The leave-one-out solves of ``folds`` (fold i: every image but i) and their stacked whitened
        residuals and derivative at (X, Y), fold after fold, as :func:`_refine_many` starts from them."""
        n = len(self.views.G)
        keep = [self.views.index != i for i in folds]
        first = (np.concatenate([self.r[k].ravel() for k in keep]),
                 np.concatenate([self.J[k].reshape(-1, 12) for k in keep]))
        return _Problems(self.views, self.whitening, [np.delete(np.arange(n), i) for i in folds]), first

    def usable_folds(self) -> tuple[list[int], list[int]]:
        """(folds whose images all project to finite corners at (X, Y), the others: each of those keeps an
        image whose whitening is undefined, as the fold's own whitening would raise)."""
        n = len(self.views.G)
        if self.whitening.finite is None:
            return list(range(n)), []
        bad = np.flatnonzero(~self.whitening.finite)
        ok = [i for i in range(n) if np.all(bad == i)]
        return ok, [i for i in range(n) if i not in ok]

    def solve_folds(self, project: Projector, f_scale: float
                    ) -> dict[int, tuple[np.ndarray, np.ndarray] | Exception]:
        """{fold: (X, Y) of the weighted solve without that image, from (X, Y), the whitening kept, or the
        exception it raised}, every usable fold in one stacked solve, each stopped at a step below
        :data:`FOLD_STEP_TOL` (or a cost change below ``_COST_TOL`` of it, as every solve)."""
        ok, bad = self.usable_folds()
        out: dict[int, tuple[np.ndarray, np.ndarray] | Exception] = {
            i: np.linalg.LinAlgError("corners projected to NaN") for i in bad}
        if ok:
            problems, first = self.problems(ok)
            Xs, Ys, _, errors = _refine_many(problems, np.repeat(self.X[None], len(ok), axis=0),
                                             np.repeat(self.Y[None], len(ok), axis=0), project, f_scale, first,
                                             FOLD_STEP_TOL)
            for k, i in enumerate(ok):
                out[i] = errors[k] if errors[k] is not None else (Xs[k], Ys[k])
        return out


def held_out_start(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                   noise: NoiseModel, setup: str) -> FoldStart:
    """The start :func:`refine_held_out` takes its folds' from, at the joint refinement's full solution."""
    return FoldStart.at(obs, X, Y, project, max(noise.pixel_sigma_px, 1e-3), _robot_var(noise), setup)


def refine_held_out(project: Projector, start: FoldStart) -> list[tuple[np.ndarray, np.ndarray] | CalibrationError]:
    """Per image i, the (X, Y) of ``refine_with_noise(obs without image i, start.X, start.Y, project, noise,
    setup, adapt_robot_noise=False)`` (one weighted solve with the noise model kept, as a leave-one-out fold
    started from the full solution runs it), or the :class:`CalibrationError` that raises; ``start`` is
    :func:`held_out_start`. Every fold in one stacked solve."""
    folds = start.solve_folds(project, 3.0)
    singular = CalibrationError(f"{REFINED}: the noise model became singular (degenerate views)")
    return [singular if isinstance(folds[i], np.linalg.LinAlgError) else folds[i] for i in range(len(folds))]


#: Robot pose variance that stands for "exact" (rad^2, m^2): far below anything an image can show.
_EXACT_VAR = np.full(6, 1e-20)


def robust_sigma_px(r: np.ndarray) -> float:
    """Corner noise per coordinate (px) that pixel residuals (M, 2) show, robust to a few bad ones
    (1.4826 x the median absolute residual: the standard deviation for Gaussian noise)."""
    return max(1.4826 * float(np.median(np.abs(r))), 1e-3)


def refine_pixels(obs: list[Observation], X0: np.ndarray, Y0: np.ndarray, project: Projector,
                  f_scale: float = 3.0, sigma_px: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(X, Y, corner noise px): X and Y that minimise the plain reprojection error of every corner, the robot
    poses taken as exact, so that the solution predicts where a new image's corners fall as well as it can
    (the leave-one-out figure). The loss is Huber at ``f_scale`` times the corner noise the residuals show
    (refitted until it settles, starting from ``sigma_px`` when given), so a few corners far off cannot
    pull the solution while the rest count fully, however large the robot's own error makes them."""
    views = Views.of(obs)
    sig = sigma_px or robust_sigma_px(predict_px(views, X0, Y0, project) - views.points_px)
    return _refine_pixels(views, X0, Y0, project, f_scale, sig)


def pixels_start(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                 sigma_px: float) -> FoldStart:
    """The start :func:`refine_pixels_held_out` takes its folds' from, at the pixel refinement's full
    solution and the corner noise it fitted."""
    return FoldStart.at(obs, X, Y, project, sigma_px, _EXACT_VAR, "eye_to_hand")


def refine_pixels_held_out(project: Projector, start: FoldStart, f_scale: float = 3.0
                           ) -> list[tuple[np.ndarray, np.ndarray] | Exception]:
    """Per image i, the (X, Y) of ``refine_pixels(obs without image i, start.X, start.Y, project, f_scale,
    sigma_px)`` (a leave-one-out fold started from the full solution and its fitted corner noise), or the
    exception it raises; ``start`` is :func:`pixels_start`. The first round of every fold in one stacked
    solve; a fold whose corner noise has not settled after it goes on alone, as :func:`_refine_pixels`."""
    folds = start.solve_folds(project, f_scale)
    sig = start.whitening.sig_px
    done = [i for i in range(len(folds)) if not isinstance(folds[i], Exception)]
    if done:
        problems, _ = start.problems(done)
        views, _, entry, corners = problems.select(np.arange(len(done)))
        X = np.array([folds[i][0] for i in done])
        Y = np.array([folds[i][1] for i in done])
        d = predict_px(views, X[entry], Y[entry], project) - views.points_px
        for k, i in enumerate(done):
            fitted = robust_sigma_px(d[corners[k]:corners[k + 1]])
            if abs(fitted / sig - 1.0) >= 0.05:
                fold_views, _, _, _ = problems.select(np.array([k]))
                try:
                    folds[i] = _refine_pixels(fold_views, X[k], Y[k], project, f_scale, fitted, rounds=3)[:2]
                except (CalibrationError, np.linalg.LinAlgError) as exc:
                    folds[i] = exc
    return [folds[i] for i in range(len(folds))]


def _refine_pixels(views: Views, X0: np.ndarray, Y0: np.ndarray, project: Projector, f_scale: float, sig: float,
                   rounds: int = 4) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`refine_pixels` from corner noise ``sig``, at most ``rounds`` refits of it."""
    X, Y = X0, Y0
    for _ in range(rounds):
        X, Y, _ = _refine_once(views, X, Y, project, sig, _EXACT_VAR, "eye_to_hand", "huber", f_scale)
        fitted = robust_sigma_px(predict_px(views, X, Y, project) - views.points_px)
        done = abs(fitted / sig - 1.0) < 0.05
        sig = fitted
        if done:
            break
    return X, Y, sig


#: Beyond this the robot poses are not noisy but wrong; the outlier check deals with that.
_CAP_VAR = np.r_[np.full(3, np.radians(2.0)), np.full(3, 0.01)] ** 2


def _fit_robot_var(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector, sig_px: float,
                   floor_var: np.ndarray, setup: str) -> np.ndarray:
    """(6,) the robot's pose-error variances that make the images' residuals at (X, Y) most likely.

    Rotation and translation noise are scaled separately, each no lower than stated (``floor_var``): the
    type-II maximum likelihood of the marginal model r_i ~ N(0, sig_px^2 I + J_i S J_i^T). The two
    components matter apart: a robot's real error is rarely in the stated rotation-to-translation ratio,
    and a wrong ratio weighs the images' rotation against their position wrongly.
    """
    J, base = _corner_jacobian(views, invert(X), Y, project, setup)
    r = base - views.points_px
    # Per image J^T J, J^T r, r^T r and the residual count: with them the likelihood of any S costs 6 x 6
    # algebra (Woodbury) instead of a 2N x 2N factorisation.
    JtJ = views.per_image(np.einsum("pki,pkj->pij", J, J))
    Jtr = views.per_image(np.einsum("pki,pk->pi", J, r))
    rtr = views.per_image(np.sum(r * r, axis=1))
    count = 2 * views.counts
    s2 = sig_px ** 2

    def nll_many(log_scales: np.ndarray) -> np.ndarray:
        # (P,) the likelihood at each of (P, 2) log-scales: the 6 x 6 solves and determinants of every point
        # in one call each (numpy's per-call cost is most of theirs), the rest per point as for one.
        var = floor_var * np.repeat(np.exp(2.0 * log_scales), 3, axis=1)
        D = np.zeros((len(var), 6, 6))
        D[:, np.arange(6), np.arange(6)] = s2 * (1.0 / var)
        solved = np.linalg.solve(D[:, None] + JtJ, np.broadcast_to(Jtr[..., None], (len(var), *Jtr.shape, 1)))
        logdets = np.linalg.slogdet(np.eye(6) + (var[:, None, :, None] * JtJ) / s2)[1]
        out = np.empty(len(var))
        for k in range(len(var)):
            quad = (rtr - np.einsum("ni,ni->n", Jtr, solved[k, ..., 0])) / s2
            out[k] = float(0.5 * np.sum(quad + (count * np.log(s2) + logdets[k])))
        return out

    upper = 0.5 * np.log(np.maximum(_CAP_VAR[[0, 3]] / floor_var[[0, 3]], 1.0))
    best = _minimize_in_box(lambda x: float(nll_many(x[None])[0]), np.zeros(2), upper, f_many=nll_many)
    return floor_var * np.repeat(np.exp(2.0 * best), 3)


def _minimize_in_box(f: Callable[[np.ndarray], float], lo: np.ndarray, hi: np.ndarray,
                     step_tol: float = 1e-9, max_iterations: int = 100,
                     f_many: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """The minimiser of a smooth function ``f`` of a few variables within the box [lo, hi], from ``lo``:
    projected Newton steps (gradient and Hessian by central differences; a variable held at a bound its
    gradient pushes against is left out of the step), each halved until ``f`` decreases, until a step moves
    less than ``step_tol``. For the two log-scales of the robot noise, whose likelihood is smooth and cheap
    (6 x 6 algebra per image): the minimum to far below any figure reported, without scipy.optimize, whose
    import cost more than a whole solve's leave-one-out."""
    h = 1e-4
    x = np.clip(np.asarray(lo, dtype=float), lo, hi)
    fx = f(x)
    k = len(x)
    E = np.eye(k) * h
    pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
    for _ in range(max_iterations):
        # Every point of the difference stencil evaluated in one call of f_many when given.
        stencil = ([x + e for e in E] + [x - e for e in E]
                   + [p for a, b in pairs for p in (x + E[a] + E[b], x + E[a] - E[b], x - E[a] + E[b],
                                                   x - E[a] - E[b])])
        values = f_many(np.array(stencil)) if f_many is not None else np.array([f(p) for p in stencil])
        f_plus, f_minus, f_cross = values[:k], values[k:2 * k], values[2 * k:].reshape(-1, 4)
        g = (f_plus - f_minus) / (2.0 * h)
        H = np.diag((f_plus - 2.0 * fx + f_minus) / (h * h))
        for (a, b), c in zip(pairs, f_cross, strict=True):
            H[a, b] = H[b, a] = (c[0] - c[1] - c[2] + c[3]) / (4.0 * h * h)
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        if not np.any(free):
            break
        step = np.zeros(k)
        Hf = H[np.ix_(free, free)]
        try:
            newton = np.linalg.solve(Hf, -g[free])
            ok = np.all(np.linalg.eigvalsh(Hf) > 0)
        except np.linalg.LinAlgError:
            ok = False
        # Not convex here: a gradient step, scaled by the curvature's size.
        step[free] = newton if ok else -g[free] / max(float(np.abs(np.diag(Hf)).max()), 1.0)
        t = 1.0
        while t > 1e-12:
            x1 = np.clip(x + t * step, lo, hi)
            f1 = f(x1)
            if f1 <= fx:
                break
            t *= 0.5
        else:
            break
        moved = float(np.max(np.abs(x1 - x)))
        x, fx = x1, f1
        if moved < step_tol:
            break
    return x


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``np.cross(a, b)`` over the last axis (length 3, broadcast), written out: the same products and
    differences, without ``np.cross``'s axis handling, which costs more than the arithmetic on the few
    thousand rows of a data set (it was a fifth of a refinement's time). With ``out`` (last axis 3, e.g.
    three columns of a larger array) the components are written into it, without stacking."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    if out is None:
        return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _corner_jacobian(views: Views, X_inv: np.ndarray, Y: np.ndarray, project: Projector, setup: str
                     ) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2, 6) corner motion per reported-pose error (rotation vector, translation, in the TCP frame),
    (M, 2) predicted corners), every image in one pass.

    An error E = exp(w, v) of the reported TCP pose moves the flange by T_flange_tcp E T_tcp_flange. With
    the corner q in the TCP frame and A the transform from the TCP frame to the camera, the corner moves by
    A (w x q + v) (eye-to-hand: E enters as G E) or by -A (w x q + v) (eye-in-hand: G = inv(T_base_flange))."""
    T_tcp_flange = invert_many(views.T_flange_tcp)
    if setup == "eye_to_hand":
        A = X_inv @ views.G @ views.T_flange_tcp
        B = T_tcp_flange @ Y
        sign = 1.0
    else:
        A = X_inv @ views.T_flange_tcp
        B = T_tcp_flange @ views.G @ Y
        sign = -1.0
    i = views.index
    q = np.einsum("mij,mj->mi", B[i, :3, :3], views.points_board_m) + B[i, :3, 3]
    R = A[i, :3, :3]
    px, dpx = project.from_camera(np.einsum("mij,mj->mi", R, q) + A[i, :3, 3], jacobian=True)
    dpx_R = dpx @ R
    return sign * np.concatenate([-_cross(dpx_R, q[:, None, :]), dpx_R], axis=2), px


def _residual_jacobian(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector
                       ) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2) predicted corners, (M, 2, 12) their derivative by the perturbation p of
    X exp(p[:6]), Y exp(p[6:]) at p = 0 (rotation vector then translation, each in its own frame); X and Y
    as :func:`predict_px` takes them."""
    T = _inverse(X) @ views.G @ Y
    # Gathered from contiguous copies: indexing the (n, 4, 4) stack and slicing it in one go costs more.
    R = np.ascontiguousarray(T[:, :3, :3])[views.index]
    p_camera = np.einsum("mij,mj->mi", R, views.points_board_m) + np.ascontiguousarray(T[:, :3, 3])[views.index]
    px, dpx = project.from_camera(p_camera, jacobian=True)
    # inv(X exp(dx)) = exp(-dx) inv(X): a point p moves by -(w x p + v) = skew(p) w - v.
    # Y exp(dy): the board point P moves by R (w x P + v) = -R skew(P) w + R v.
    # (A row a times skew(b) is cross(a, b); written column by column into the result, without stacking
    # and concatenating. -cross(a, b) is cross(b, a): the same products, exactly.)
    dpx_R = dpx @ R
    J = np.empty((len(px), 2, 12))
    _cross(dpx, p_camera[:, None, :], out=J[:, :, 0:3])
    np.negative(dpx, out=J[:, :, 3:6])
    _cross(views.points_board_m[:, None, :], dpx_R, out=J[:, :, 6:9])
    J[:, :, 9:12] = dpx_R
    return px, J


def _robot_var(noise: NoiseModel) -> np.ndarray:
    """(6,) variances of the reported TCP pose error: rotation (rad^2) then translation (m^2)."""
    return np.r_[np.full(3, np.radians(max(noise.robot_sigma_deg, 1e-6))),
                 np.full(3, max(noise.robot_sigma_m, 1e-9))] ** 2


@dataclass
class Whitening:
    """Per image the symmetric inverse square root of the corner covariance ``s^2 I + U U^T`` (U = J S^1/2,
    rank 6), applied without forming it: W r = r / s - U M U^T r with the 6 x 6 M from the eigen-decomposition
    of U^T U (if U^T U = V diag(d^2) V^T, M = V diag(1 / (s q (q + s))) V^T with q = sqrt(s^2 + d^2)).
    W^2 is the inverse covariance, so |W r|^2 is the Mahalanobis length, as with a Cholesky factor."""

    views: Views
    #: (n, 2 N_max, 6) U per image in the padded layout (None: the robot taken as exact, W = I / s) and
    #: (n, 6, 6) M per image.
    U: np.ndarray | None
    M: np.ndarray | None
    sig_px: float
    #: (n,) bool per image: its corners and their motion are finite (None: the robot taken as exact).
    finite: np.ndarray | None = None

    def of_images(self, images: np.ndarray, views: Views) -> Whitening:
        """The whitening of ``views``, whose image k is this one's image ``images[k]`` (each image's block
        is its own, so a subset's, or several subsets' stacked, are these, computed once)."""
        if self.U is None:
            return Whitening(views, None, None, self.sig_px)
        # Rows past an image's own corners are zeros in the padded layout: the subset's may be fewer.
        return Whitening(views, self.U[images, :2 * views.n_max], self.M[images], self.sig_px, self.finite[images])

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """(M, 2) or (M, 2, k) whitened residuals (or residual derivatives) of pixel ones of that shape."""
        if self.U is None:
            return r / self.sig_px
        R = self.views.padded(r)
        correction = self.U @ (self.M @ (np.swapaxes(self.U, 1, 2) @ R))
        return r / self.sig_px - self.views.unpadded(correction, r.shape)


def _whitener(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector, sig_px: float,
              robot_var: np.ndarray, setup: str, all_images: bool = False) -> Whitening:
    """The whitening of every image's corners under ``sig_px^2 I + J S J^T`` at (X, Y). Raises
    ``LinAlgError`` when an image's corners project to NaN, unless ``all_images`` (for the
    leave-one-out folds, which fail when they keep such an image: :meth:`FoldStart.usable_folds`)."""
    if np.all(robot_var <= _EXACT_VAR):
        return Whitening(views, None, None, sig_px)
    return _whitening_at(views, invert(X), Y, project, sig_px, robot_var, setup, all_images)


def _whitening_at(views: Views, X_inv: np.ndarray, Y: np.ndarray, project: Projector, sig_px: float,
                  robot_var: np.ndarray, setup: str, all_images: bool) -> Whitening:
    """:func:`_whitener` from inv(X) (4, 4), or (n, 4, 4) one per image, and Y as :func:`_corner_jacobian`
    takes them (the robot not taken as exact)."""
    J, base = _corner_jacobian(views, X_inv, Y, project, setup)
    finite = views.per_image(np.all(np.isfinite(base), axis=1) & np.all(np.isfinite(J), axis=(1, 2))) == views.counts
    if not (all_images or np.all(finite)):
        raise np.linalg.LinAlgError("corners projected to NaN")
    U = views.padded(J * np.sqrt(robot_var))
    U[~finite] = 0.0  # only with all_images: such an image's block is never used (see FoldStart.usable_folds)
    d2, V = np.linalg.eigh(np.swapaxes(U, 1, 2) @ U)
    q = np.sqrt(sig_px ** 2 + np.clip(d2, 0.0, None))
    M = (V * (1.0 / (sig_px * q * (q + sig_px)))[:, None, :]) @ np.swapaxes(V, 1, 2)
    return Whitening(views, U, M, sig_px, finite)


def expected_rms_px(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                    noise: NoiseModel, setup: str) -> float:
    """The reprojection RMS (px, corner distance) that the noise model predicts for images at (X, Y): the
    corner noise and the robot's pose noise together (per corner 2 sigma^2 + trace of its J S J^T)."""
    views = Views.of(obs)
    J, _ = _corner_jacobian(views, invert(X), Y, project, setup)
    robot_px2 = np.einsum("pki,i,pki->p", J, _robot_var(noise), J)
    return float(np.sqrt(np.mean(2.0 * noise.pixel_sigma_px ** 2 + robot_px2)))


def whitened_rms(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                 noise: NoiseModel, setup: str) -> np.ndarray:
    """(n,) per image: the RMS of its corner residuals whitened by the noise model (1 when the residuals
    are as large as the model predicts). The pixel RMS counts a whole-image shift that the robot's pose
    error explains as fully as corner noise; this measure discounts exactly what the robot noise explains."""
    return whitened_rms_many(obs, [X], [Y], project, noise, setup)[0]


def whitened_rms_many(obs: list[Observation], Xs: Sequence[np.ndarray], Ys: Sequence[np.ndarray],
                      project: Projector, noise: NoiseModel, setup: str) -> np.ndarray:
    """(K, n) :func:`whitened_rms` of each of K solutions (X, Y) (4, 4), all in one pass over K copies of
    the images (each copy's blocks are its own: the same arithmetic as K passes, in far fewer numpy calls)."""
    K, n = len(Xs), len(obs)
    views = Views.of(list(obs) * K)
    # inv(X) and Y per image of each copy (each inverse as the single-solution pass takes it).
    X_inv = np.repeat(np.array([invert(X) for X in Xs]), n, axis=0)
    Y_all = np.repeat(np.array(Ys, dtype=float), n, axis=0)
    sig_px, robot_var = max(noise.pixel_sigma_px, 1e-3), _robot_var(noise)
    if np.all(robot_var <= _EXACT_VAR):
        whiten = Whitening(views, None, None, sig_px)
        finite = np.ones(K * n, dtype=bool)
    else:
        whiten = _whitening_at(views, X_inv, Y_all, project, sig_px, robot_var, setup, all_images=True)
        finite = whiten.finite
    w = whiten(project.many(X_inv @ views.G @ Y_all, views.points_board_m, views.index) - views.points_px)
    out = np.sqrt(views.per_image(np.sum(w * w, axis=1)) / (2.0 * views.counts)).reshape(K, n)
    # Corners projected to NaN (the board behind the camera): a solution that cannot predict them.
    out[~np.all(finite.reshape(K, n), axis=1)] = np.inf
    return out


def _huber_weights(r: np.ndarray, f_scale: float) -> np.ndarray:
    """IRLS weights of the Huber loss with scale ``f_scale`` (1 inside, f_scale / |r| beyond)."""
    a = np.abs(r)
    return np.where(a <= f_scale, 1.0, f_scale / np.maximum(a, 1e-300))


def _huber_cost(r: np.ndarray, f_scale: float) -> float:
    a = np.abs(r)
    return float(np.sum(np.where(a <= f_scale, a * a, 2.0 * f_scale * a - f_scale * f_scale)))


#: Levenberg-Marquardt stops when a step moves X and Y by less than this (rad, m) or the cost by less than
#: this fraction.
_STEP_TOL = 1e-9
_COST_TOL = 1e-10
_MAX_ITERATIONS = 100
#: A leave-one-out fold, started from the full solution a few 1e-4 away from its own, stops at a step below
#: this instead (rad, m): such a step moves a corner 0.5 m from the camera by about 1e-3 px, and the steps
#: shrink tenfold or more each time, so what is left is a few 1e-5 px (measured on the synthetic and both real
#: sets: each image's held-out RMS at most 6.4e-5 px from that of the fold solved to 1e-9), one iteration less.
FOLD_STEP_TOL = 1e-6


def _refine_once(views: Views, X0: np.ndarray, Y0: np.ndarray, project: Projector, sig_px: float,
                 robot_var: np.ndarray, setup: str, loss: str, f_scale: float, whiten: Whitening | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """One weighted solve (:func:`_refine_many` of the one problem); returns X, Y and the RMS of the whitened
    residuals (1 when the noise model fits). The whitening is that of the starting point (fixed during the
    solve; ``whiten``, when given, is it, computed by the caller); the robust ``loss`` is "huber" or "linear"."""
    if loss not in ("huber", "linear"):
        raise ValueError(f"loss: expected 'huber' or 'linear', got {loss!r}")
    if whiten is None:
        whiten = _whitener(views, X0, Y0, project, sig_px, robot_var, setup)
    problems = _Problems(views, whiten, [np.arange(len(views.G))])
    X, Y, rms, errors = _refine_many(problems, X0[None], Y0[None], project, f_scale if loss == "huber" else np.inf)
    if errors[0] is not None:
        raise errors[0]
    return X[0], Y[0], float(rms[0])


class _Problems:
    """Several weighted least-squares problems in X and Y, each over a subset of one data set's images (the
    whole set, or a leave-one-out fold), all whitened by the set's per-image whitening; their corners are
    stacked problem after problem, each problem's images in order (:meth:`select`)."""

    def __init__(self, views: Views, whitening: Whitening, images: list[np.ndarray]) -> None:
        self.views, self.whitening, self.images = views, whitening, images
        counts = views.counts
        self._corners = [np.arange(start, start + c) for start, c in zip(views.starts, counts, strict=True)]
        self._counts = counts
        self._selected: dict[bytes, tuple[Views, Whitening, np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.images)

    def select(self, sel: np.ndarray) -> tuple[Views, Whitening, np.ndarray, np.ndarray]:
        """(views of the problems ``sel`` stacked, their whitening, (E,) the problem (place in ``sel``) of each
        of those views' images, (len(sel) + 1,) where each problem's corners begin, and the total)."""
        key = np.asarray(sel, dtype=np.int64).tobytes()
        if key not in self._selected:
            v = self.views
            images = np.concatenate([self.images[k] for k in sel])
            entry = np.repeat(np.arange(len(sel)), [len(self.images[k]) for k in sel])
            corners = np.concatenate([self._corners[j] for j in images])
            counts = self._counts[images]
            views = Views(v.G[images], v.T_flange_tcp[images], v.points_board_m[corners], v.points_px[corners],
                          np.repeat(np.arange(len(images)), counts), np.r_[0, np.cumsum(counts)[:-1]].astype(int))
            per_problem = np.bincount(entry, weights=counts, minlength=len(sel)).astype(int)
            self._selected[key] = (views, self.whitening.of_images(images, views), entry,
                                   np.r_[0, np.cumsum(per_problem)])
        return self._selected[key]


def _refine_many(problems: _Problems, X0: np.ndarray, Y0: np.ndarray, project: Projector, scale: float,
                 first: tuple[np.ndarray, np.ndarray] | None = None, step_tol: float = _STEP_TOL
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Exception | None]]:
    """Levenberg-Marquardt on each problem's 12 parameters from (K, 4, 4) X0, Y0, all problems side by side:
    ((K, 4, 4) X, Y, (K,) RMS of the whitened residuals, per problem None or the exception that ended it).

    Per problem exactly the iteration of a single solve: the analytic Jacobian, re-linearised on the manifold
    after every accepted step; the Huber loss at ``scale`` (whitened units; inf: least squares) by iteratively
    reweighted least squares, which has the same minimum; the damping raised tenfold until a step lowers the
    cost; stopped when a step moves X and Y by less than ``step_tol`` (rad, m) or lowers the cost by at most
    ``_COST_TOL`` of it. Only the problems still iterating are evaluated, their corners in one vectorised pass.
    ``first``: the whitened residuals and their derivative at the start, stacked as :meth:`_Problems.select`
    stacks all problems (computed by the caller, see :class:`FoldStart`)."""
    K = len(problems)
    X, Y = np.array(X0, dtype=float), np.array(Y0, dtype=float)
    errors: list[Exception | None] = [None] * K

    def split(flat: np.ndarray, corners: np.ndarray) -> list[np.ndarray]:
        return [flat[2 * corners[k]:2 * corners[k + 1]] for k in range(len(corners) - 1)]

    def residuals(sel: np.ndarray, Xs: np.ndarray, Ys: np.ndarray) -> list[np.ndarray]:
        views, whiten, entry, corners = problems.select(sel)
        return split(whiten(predict_px(views, Xs[entry], Ys[entry], project) - views.points_px).ravel(), corners)

    def jacobians(sel: np.ndarray) -> list[np.ndarray]:
        views, whiten, entry, corners = problems.select(sel)
        J = whiten(_residual_jacobian(views, X[sel][entry], Y[sel][entry], project)[1]).reshape(-1, 12)
        return split(J, corners)

    everything = np.arange(K)
    if first is None:
        r = residuals(everything, X, Y)
    else:
        corners = problems.select(everything)[3]
        r, J_first = split(first[0], corners), split(first[1], corners)
    cost = np.array([_huber_cost(rk, scale) for rk in r])
    lam = np.full(K, 1e-3)
    active = np.ones(K, dtype=bool)
    for iteration in range(_MAX_ITERATIONS):
        sel = np.flatnonzero(active)
        if not len(sel):
            break
        Js = [J_first[k] for k in sel] if iteration == 0 and first is not None else jacobians(sel)
        H = np.empty((len(sel), 12, 12))
        g = np.empty((len(sel), 12))
        for s, (k, J) in enumerate(zip(sel, Js, strict=True)):
            w = _huber_weights(r[k], scale)
            H[s] = J.T @ (J * w[:, None])
            g[s] = J.T @ (w * r[k])
        damping = np.diagonal(H, axis1=1, axis2=2) + 1e-30
        searching = np.ones(len(sel), dtype=bool)
        accepted: dict[int, tuple] = {}
        while True:
            todo = np.flatnonzero(searching & (lam[sel] < 1e12))
            if not len(todo):
                break
            ks = sel[todo]
            A = H[todo] + lam[ks][:, None, None] * (damping[todo][:, :, None] * np.eye(12))
            try:
                steps = np.linalg.solve(A, -g[todo][..., None])[..., 0]
            except np.linalg.LinAlgError:
                # One singular system stops the stacked solve: each alone, the singular ones end there.
                steps = np.full((len(todo), 12), np.nan)
                for t, s in enumerate(todo):
                    try:
                        steps[t] = np.linalg.solve(A[t], -g[s])
                    except np.linalg.LinAlgError as exc:
                        errors[sel[s]] = exc
                        searching[s] = False
                keep = searching[todo]
                todo, ks, steps = todo[keep], ks[keep], steps[keep]
                if not len(todo):
                    break
            X1, Y1 = _compose(X[ks], steps[:, :6]), _compose(Y[ks], steps[:, 6:])
            for t, (s, k, r1) in enumerate(zip(todo, ks, residuals(ks, X1, Y1), strict=True)):
                cost1 = _huber_cost(r1, scale)
                if np.isfinite(cost1) and cost1 <= cost[k]:
                    lam[k] = max(lam[k] / 10.0, 1e-12)
                    accepted[k] = (X1[t], Y1[t], r1, cost1, steps[t])
                    searching[s] = False
                else:
                    lam[k] *= 10.0
        for k in sel:
            if k not in accepted:
                active[k] = False
                continue
            X[k], Y[k], r[k], cost1, step = accepted[k]
            gain = cost[k] - cost1
            cost[k] = cost1
            if np.max(np.abs(step)) < step_tol or gain <= _COST_TOL * cost1:
                active[k] = False
    rms = np.array([float(np.sqrt(np.mean(rk * rk))) for rk in r])
    invalid = _check_many(X, Y, REFINED)
    for k in range(K):
        if errors[k] is not None:
            continue
        if not np.isfinite(cost[k]):
            errors[k] = CalibrationError(f"{REFINED}: the joint refinement did not converge (residuals not finite)")
            continue
        errors[k] = invalid[k]
    return X, Y, rms, errors


def uncertainty(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                noise: NoiseModel | None = None, setup: str = "eye_to_hand") -> tuple[float, float]:
    """(translation mm, rotation deg): the standard error of X under the noise model, as the RMS length of
    its translation and rotation error (sqrt of the covariance trace), Y estimated alongside.

    It is the inverse Fisher information of the joint model at (X, Y): evaluated at the true transforms it
    is the Cramer-Rao bound, the lowest error any unbiased estimator can reach on these views.
    """
    noise = noise or NoiseModel()
    views = Views.of(obs)
    whiten = _whitener(views, X, Y, project, max(noise.pixel_sigma_px, 1e-3), _robot_var(noise), setup)
    J = whiten(_residual_jacobian(views, X, Y, project)[1]).reshape(-1, 12)
    cov = np.linalg.pinv(J.T @ J)
    # Right-multiplied perturbation: rotation and translation in X's own frame, lengths unchanged.
    return float(np.sqrt(np.trace(cov[3:6, 3:6])) * 1000.0), float(np.degrees(np.sqrt(np.trace(cov[:3, :3]))))
