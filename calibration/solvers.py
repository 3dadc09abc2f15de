"""Hand-eye solvers: OpenCV's closed forms (``calibrateHandEye``, ``calibrateRobotWorldHandEye``) and a joint
refinement of X and Y by reprojection error over every image (see :mod:`calibration.model`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from calibration.closed_forms import PAIRWISE_METHODS, PairTerms
from calibration.detect import Projector
from calibration.model import constant_per_sample, invert_many, mean_transform
from deftrack.core.errors import CalibrationError
from deftrack.core.transforms import invert, make_transform, rotvec_to_matrix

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


def predict_px(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector,
               G: np.ndarray | None = None) -> np.ndarray:
    """(M, 2) every corner where the model inv(X) G_i Y puts it (``G`` (n, 4, 4) defaults to the views')."""
    return project.many(invert(X) @ (views.G if G is None else G) @ Y, views.points_board_m, views.index)


def _checked(X: np.ndarray, Y: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    for T in (X, Y):
        if not np.all(np.isfinite(T)):
            raise CalibrationError(f"{name}: the solver returned NaN")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
            raise CalibrationError(f"{name}: the solver returned an invalid rotation")
    return X, Y


def solve_opencv(method: str, obs: list[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) from one OpenCV method. ``calibrateHandEye`` gives X, Y is then averaged over samples;
    ``calibrateRobotWorldHandEye`` gives both. The pairwise methods of :mod:`calibration.closed_forms` are
    computed there (the same equations and results, for many subsets at once)."""
    if method in PAIRWISE_METHODS:
        solution = solve_hand_eye_subsets(method, obs, np.arange(len(obs))[None])[0]
        if isinstance(solution, CalibrationError):
            raise solution
        return solution
    Gs = [o.G for o in obs]
    Cs = [o.C for o in obs]
    if method in HAND_EYE_METHODS:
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
    if method in ROBOT_WORLD_METHODS:
        # OpenCV solves A X' = Z B with A = T_camera_board ("world2cam"), B = G ("base2gripper"):
        # C_i inv(Y) = inv(X) G_i, so X' = inv(Y) and Z = inv(X).
        R_wb, t_wb, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
            [C[:3, :3] for C in Cs], [C[:3, 3].reshape(3, 1) for C in Cs],
            [G[:3, :3] for G in Gs], [G[:3, 3].reshape(3, 1) for G in Gs],
            method=ROBOT_WORLD_METHODS[method],
        )
        Z = make_transform(np.asarray(R_gc), np.asarray(t_gc).reshape(3))
        Xp = make_transform(np.asarray(R_wb), np.asarray(t_wb).reshape(3))
        if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(Xp))):
            raise CalibrationError(f"{method}: the solver returned NaN")
        return _checked(invert(Z), invert(Xp), method)
    raise CalibrationError(f"unknown method {method!r}")


def solve_hand_eye_subsets(method: str, obs: list[Observation], subsets: np.ndarray
                           ) -> list[tuple[np.ndarray, np.ndarray] | CalibrationError]:
    """Per subset ((m, s) sample indices, ascending) the (X, Y) of one pairwise method of
    :mod:`calibration.closed_forms` solved on those samples alone, or the error that method gave; Y is
    averaged over the subset's samples as in :func:`solve_opencv`. All subsets in one batched pass."""
    G_inv = np.array([o.G_inv for o in obs])
    C = np.array([o.C for o in obs])
    try:
        Xs, ok = PairTerms(G_inv, C).solve(method, subsets)
    except np.linalg.LinAlgError:  # the motions leave the equations singular (e.g. one rotation axis only)
        return [CalibrationError(f"{method}: the motions leave the solver's equations singular")] * len(subsets)
    out: list[tuple[np.ndarray, np.ndarray] | CalibrationError] = []
    for X, good, subset in zip(Xs, ok, subsets, strict=True):
        if not good:
            out.append(CalibrationError(f"{method}: the solver returned NaN or no rotation"))
            continue
        Y = mean_transform(constant_per_sample(X, [obs[i].G for i in subset], [obs[i].C for i in subset],
                                               [obs[i].G_inv for i in subset]))
        try:
            out.append(_checked(X, Y, method))
        except CalibrationError as exc:
            out.append(exc)
    return out


def _compose(T0: np.ndarray, delta: np.ndarray) -> np.ndarray:
    return T0 @ make_transform(rotvec_to_matrix(delta[:3]), delta[3:])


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
    there. Each image's are its own, so a fold's are these less one image's (:meth:`fold`), computed once
    for all folds instead of once in each."""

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

    def fold(self, i: int, views: Views) -> tuple[Whitening, tuple[np.ndarray, np.ndarray]]:
        """The whitening of ``views`` (these less image ``i``) and their (2 M', ) residuals and (2 M', 12)
        derivative at (X, Y), as :func:`_refine_once` starts from them."""
        keep = self.views.index != i
        return self.whitening.without(i, views), (self.r[keep].ravel(), self.J[keep].reshape(-1, 12))


def held_out_start(obs: list[Observation], X: np.ndarray, Y: np.ndarray, project: Projector,
                   noise: NoiseModel, setup: str) -> FoldStart:
    """The start :func:`refine_held_out` takes its folds' from, at the joint refinement's full solution."""
    return FoldStart.at(obs, X, Y, project, max(noise.pixel_sigma_px, 1e-3), _robot_var(noise), setup)


def refine_held_out(obs: list[Observation], i: int, noise: NoiseModel, setup: str, project: Projector,
                    start: FoldStart) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of ``refine_with_noise(obs without image i, start.X, start.Y, project, noise, setup,
    adapt_robot_noise=False)``: one weighted solve with the noise model kept, as a leave-one-out fold
    started from the full solution runs it; ``start`` is :func:`held_out_start`. Raises
    :class:`CalibrationError` as that does."""
    views = Views.of(obs[:i] + obs[i + 1:])
    try:
        whiten, first = start.fold(i, views)
        X, Y, _ = _refine_once(views, start.X, start.Y, project, max(noise.pixel_sigma_px, 1e-3), _robot_var(noise),
                               setup, "huber", 3.0, whiten, first)
    except np.linalg.LinAlgError:
        raise CalibrationError(f"{REFINED}: the noise model became singular (degenerate views)") from None
    return X, Y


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


def refine_pixels_held_out(obs: list[Observation], i: int, project: Projector, start: FoldStart,
                           f_scale: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of ``refine_pixels(obs without image i, start.X, start.Y, project, f_scale, sigma_px)`` (a
    leave-one-out fold started from the full solution and its fitted corner noise); ``start`` is
    :func:`pixels_start`."""
    views = Views.of(obs[:i] + obs[i + 1:])
    whiten, first = start.fold(i, views)
    X, Y, _ = _refine_pixels(views, start.X, start.Y, project, f_scale, whiten.sig_px, first)
    return X, Y


def _refine_pixels(views: Views, X0: np.ndarray, Y0: np.ndarray, project: Projector, f_scale: float, sig: float,
                   first: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`refine_pixels` from corner noise ``sig``; ``first`` as :func:`_refine_once` takes it."""
    X, Y = X0, Y0
    for _ in range(4):
        X, Y, _ = _refine_once(views, X, Y, project, sig, _EXACT_VAR, "eye_to_hand", "huber", f_scale, first=first)
        first = None  # only the first round starts at (X0, Y0)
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

    def nll(log_scale: np.ndarray) -> float:
        var = floor_var * np.repeat(np.exp(2.0 * log_scale), 3)
        M = s2 * np.diag(1.0 / var) + JtJ
        quad = (rtr - np.einsum("ni,ni->n", Jtr, np.linalg.solve(M, Jtr[..., None])[..., 0])) / s2
        logdet = count * np.log(s2) + np.linalg.slogdet(np.eye(6) + (var[:, None] * JtJ) / s2)[1]
        return float(0.5 * np.sum(quad + logdet))

    upper = 0.5 * np.log(np.maximum(_CAP_VAR[[0, 3]] / floor_var[[0, 3]], 1.0))
    return floor_var * np.repeat(np.exp(2.0 * _minimize_in_box(nll, np.zeros(2), upper)), 3)


def _minimize_in_box(f: Callable[[np.ndarray], float], lo: np.ndarray, hi: np.ndarray,
                     step_tol: float = 1e-9, max_iterations: int = 100) -> np.ndarray:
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
    for _ in range(max_iterations):
        f_plus = np.array([f(x + e) for e in E])
        f_minus = np.array([f(x - e) for e in E])
        g = (f_plus - f_minus) / (2.0 * h)
        H = np.diag((f_plus - 2.0 * fx + f_minus) / (h * h))
        for a in range(k):
            for b in range(a + 1, k):
                H[a, b] = H[b, a] = (f(x + E[a] + E[b]) - f(x + E[a] - E[b]) - f(x - E[a] + E[b])
                                     + f(x - E[a] - E[b])) / (4.0 * h * h)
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
    X exp(p[:6]), Y exp(p[6:]) at p = 0 (rotation vector then translation, each in its own frame)."""
    T = invert(X) @ views.G @ Y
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

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """(M, 2) or (M, 2, k) whitened residuals (or residual derivatives) of pixel ones of that shape."""
        if self.U is None:
            return r / self.sig_px
        R = self.views.padded(r)
        correction = self.U @ (self.M @ (np.swapaxes(self.U, 1, 2) @ R))
        return r / self.sig_px - self.views.unpadded(correction, r.shape)

    def without(self, i: int, views: Views) -> Whitening:
        """The whitening of ``views``, which are these views less image ``i`` (a leave-one-out fold): each
        image's block is its own, so the fold's are these, computed once for every fold. Raises
        ``LinAlgError`` as :func:`_whitener` on the fold's views would (an image whose corners projected to NaN)."""
        if self.U is None:
            return Whitening(views, None, None, self.sig_px)
        keep = np.arange(len(self.views.G)) != i
        if not np.all(self.finite[keep]):
            raise np.linalg.LinAlgError("corners projected to NaN")
        # Rows past an image's own corners are zeros in the padded layout: the fold's may be fewer.
        return Whitening(views, self.U[keep, :2 * views.n_max], self.M[keep], self.sig_px,
                         self.finite[keep])


def _whitener(views: Views, X: np.ndarray, Y: np.ndarray, project: Projector, sig_px: float,
              robot_var: np.ndarray, setup: str, all_images: bool = False) -> Whitening:
    """The whitening of every image's corners under ``sig_px^2 I + J S J^T`` at (X, Y). Raises
    ``LinAlgError`` when an image's corners project to NaN, unless ``all_images`` (for
    :meth:`Whitening.without`, whose folds raise it when they keep such an image)."""
    if np.all(robot_var <= _EXACT_VAR):
        return Whitening(views, None, None, sig_px)
    J, base = _corner_jacobian(views, invert(X), Y, project, setup)
    finite = views.per_image(np.all(np.isfinite(base), axis=1) & np.all(np.isfinite(J), axis=(1, 2))) == views.counts
    if not (all_images or np.all(finite)):
        raise np.linalg.LinAlgError("corners projected to NaN")
    U = views.padded(J * np.sqrt(robot_var))
    U[~finite] = 0.0  # only with all_images: such an image's block is never used (see Whitening.without)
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
    views = Views.of(obs)
    try:
        whiten = _whitener(views, X, Y, project, max(noise.pixel_sigma_px, 1e-3), _robot_var(noise), setup)
    except np.linalg.LinAlgError:
        # Corners projected to NaN (the board behind the camera): a solution that cannot predict them.
        return np.full(len(obs), np.inf)
    w = whiten(predict_px(views, X, Y, project) - views.points_px)
    return np.sqrt(views.per_image(np.sum(w * w, axis=1)) / (2.0 * views.counts))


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


def _refine_once(views: Views, X0: np.ndarray, Y0: np.ndarray, project: Projector, sig_px: float,
                 robot_var: np.ndarray, setup: str, loss: str, f_scale: float, whiten: Whitening | None = None,
                 first: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """One weighted solve; returns X, Y and the RMS of the whitened residuals (1 when the noise model fits).

    Levenberg-Marquardt on the 12 parameters with the analytic Jacobian, re-linearised on the manifold after
    every accepted step; the robust ``loss`` ("huber" or "linear") by iteratively reweighted least squares,
    which has the same minimum. The whitening is that of the starting point (fixed during the solve;
    ``whiten``, when given, is it, computed by the caller, and ``first`` the whitened residuals (2 M,) and
    their derivative (2 M, 12) there, see :class:`FoldStart`)."""
    if loss not in ("huber", "linear"):
        raise ValueError(f"loss: expected 'huber' or 'linear', got {loss!r}")
    if whiten is None:
        whiten = _whitener(views, X0, Y0, project, sig_px, robot_var, setup)
    scale = f_scale if loss == "huber" else np.inf

    def residuals(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return whiten(predict_px(views, X, Y, project) - views.points_px).ravel()

    X, Y = X0, Y0
    r = residuals(X, Y) if first is None else first[0]
    cost = _huber_cost(r, scale)
    lam = 1e-3
    for iteration in range(_MAX_ITERATIONS):
        if iteration == 0 and first is not None:
            J = first[1]
        else:
            J = whiten(_residual_jacobian(views, X, Y, project)[1]).reshape(-1, 12)
        w = _huber_weights(r, scale)
        H = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        moved = False
        while lam < 1e12:
            step = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-30), -g)
            X1, Y1 = _compose(X, step[:6]), _compose(Y, step[6:])
            r1 = residuals(X1, Y1)
            cost1 = _huber_cost(r1, scale)
            if np.isfinite(cost1) and cost1 <= cost:
                lam = max(lam / 10.0, 1e-12)
                moved = True
                break
            lam *= 10.0
        if not moved:
            break
        gain = cost - cost1
        X, Y, r, cost = X1, Y1, r1, cost1
        if np.max(np.abs(step)) < _STEP_TOL or gain <= _COST_TOL * cost:
            break
    if not np.isfinite(cost):
        raise CalibrationError(f"{REFINED}: the joint refinement did not converge (residuals not finite)")
    X, Y = _checked(X, Y, REFINED)
    return X, Y, float(np.sqrt(np.mean(r * r)))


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
