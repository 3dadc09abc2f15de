"""Hand-eye solvers: OpenCV's closed forms (``calibrateHandEye``, ``calibrateRobotWorldHandEye``) and a joint
refinement of X and Y by reprojection error over every image (see :mod:`calibration.model`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration.model import constant_per_sample, mean_transform
from deftrack.errors import CalibrationError
from deftrack.transforms import invert, make_transform, rotvec_to_matrix

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
REFINED = "refined"


@dataclass
class Observation:
    """What one sample contributes: robot motion ``G`` (4, 4), PnP ``C`` = T_camera_board (4, 4), and the
    detected corners (``points_board_m`` (N, 3), ``points_px`` (N, 2))."""

    G: np.ndarray
    C: np.ndarray
    points_board_m: np.ndarray
    points_px: np.ndarray


#: project(T_camera_board, points_board_m (N, 3)) -> (N, 2) pixels.
Projector = Callable[[np.ndarray, np.ndarray], np.ndarray]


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
    ``calibrateRobotWorldHandEye`` gives both."""
    Gs = [o.G for o in obs]
    Cs = [o.C for o in obs]
    if method in HAND_EYE_METHODS:
        # OpenCV's "gripper2base" is inv(G) in both set-ups; "cam2gripper" is then X.
        Hs = [invert(G) for G in Gs]
        R, t = cv2.calibrateHandEye(
            [H[:3, :3] for H in Hs], [H[:3, 3].reshape(3, 1) for H in Hs],
            [C[:3, :3] for C in Cs], [C[:3, 3].reshape(3, 1) for C in Cs],
            method=HAND_EYE_METHODS[method],
        )
        X = make_transform(np.asarray(R), np.asarray(t).reshape(3))
        if not np.all(np.isfinite(X)):
            raise CalibrationError(f"{method}: the solver returned NaN")
        Y = mean_transform(constant_per_sample(X, Gs, Cs))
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


def _compose(T0: np.ndarray, delta: np.ndarray) -> np.ndarray:
    return T0 @ make_transform(rotvec_to_matrix(delta[:3]), delta[3:])


@dataclass
class NoiseModel:
    """The measurement noise the refinement weighs residuals by.

    pixel_sigma_px : corner detection noise per image coordinate (px); estimated from the PnP fits.
    robot_sigma_m, robot_sigma_deg : the robot's reported-pose noise per axis (m, deg), at the flange.
    """

    pixel_sigma_px: float = 0.2
    robot_sigma_m: float = 0.05e-3
    robot_sigma_deg: float = 0.01


def pixel_sigma_from_pnp(obs: list[Observation], project: Projector) -> float:
    """Corner noise per coordinate (px) estimated from every image's own PnP residuals (6 dof per image)."""
    sq, dof = 0.0, 0
    for o in obs:
        d = project(o.C, o.points_board_m) - o.points_px
        sq += float(np.sum(d * d))
        dof += 2 * len(d) - 6
    return float(np.sqrt(sq / max(dof, 1)))


def refine(obs: list[Observation], X0: np.ndarray, Y0: np.ndarray, project: Projector,
           noise: NoiseModel | None = None, setup: str = "eye_to_hand", loss: str = "huber",
           f_scale: float = 3.0, adapt_robot_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Jointly refine X and Y by maximum likelihood over every detected corner of every image.

    The reported robot poses are not taken as exact: a flange-pose error (``noise.robot_sigma_*``) moves all
    corners of an image together, so each image's residuals get the covariance
    ``pixel_sigma^2 I + J S J^T`` (J: corner motion per flange-pose error at the current solution, S: the
    robot's pose covariance), which is the robot error marginalised out. Residuals are whitened with it
    and pass a robust ``loss`` with scale ``f_scale`` sigmas, so a few bad corners cannot pull the solution.

    With ``adapt_robot_noise`` the stated robot noise is a floor: when the whitened residuals show the
    robot is noisier than stated (RMS well above 1), its covariance is scaled up and the solve repeated.
    """
    noise = noise or NoiseModel()
    sig_px = max(noise.pixel_sigma_px, 1e-3)
    robot_var = np.r_[np.full(3, np.radians(max(noise.robot_sigma_deg, 1e-6))),
                      np.full(3, max(noise.robot_sigma_m, 1e-9))] ** 2
    # Beyond this the robot poses are not noisy but wrong; the outlier check deals with that.
    cap_var = np.r_[np.full(3, np.radians(2.0)), np.full(3, 0.01)] ** 2
    X, Y = X0, Y0
    for _ in range(6 if adapt_robot_noise else 1):
        try:
            X, Y, rms = _refine_once(obs, X, Y, project, sig_px, robot_var, setup, loss, f_scale)
        except np.linalg.LinAlgError:
            raise CalibrationError(f"{REFINED}: the noise model became singular (degenerate views)") from None
        if rms < 1.2 or np.all(robot_var >= cap_var):
            break
        robot_var = np.minimum(robot_var * rms ** 2, cap_var)
    return X, Y


def _refine_once(obs: list[Observation], X0: np.ndarray, Y0: np.ndarray, project: Projector, sig_px: float,
                 robot_var: np.ndarray, setup: str, loss: str, f_scale: float
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """One weighted solve; returns X, Y and the RMS of the whitened residuals (1 when the noise model fits)."""
    X0_inv = invert(X0)
    whiten = []
    for o in obs:
        def corners(delta: np.ndarray, o: Observation = o) -> np.ndarray:
            E = _compose(np.eye(4), delta)
            G = o.G @ E if setup == "eye_to_hand" else invert(E) @ o.G
            return project(X0_inv @ G @ Y0, o.points_board_m).ravel()

        base = corners(np.zeros(6))
        h = 1e-6
        J = np.stack([(corners(np.eye(6)[k] * h) - base) / h for k in range(6)], axis=1)
        cov = sig_px ** 2 * np.eye(len(base)) + (J * robot_var) @ J.T
        whiten.append(np.linalg.inv(np.linalg.cholesky(cov)))

    def residuals(p: np.ndarray) -> np.ndarray:
        X_inv = invert(_compose(X0, p[:6]))
        Y = _compose(Y0, p[6:])
        return np.concatenate([
            W @ (project(X_inv @ o.G @ Y, o.points_board_m) - o.points_px).ravel()
            for W, o in zip(whiten, obs, strict=True)
        ])

    sol = least_squares(residuals, np.zeros(12), loss=loss, f_scale=f_scale, x_scale="jac", method="trf")
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise CalibrationError(f"{REFINED}: the joint refinement did not converge ({sol.message})")
    X, Y = _checked(_compose(X0, sol.x[:6]), _compose(Y0, sol.x[6:]), REFINED)
    r = residuals(sol.x)
    return X, Y, float(np.sqrt(np.mean(r * r)))
