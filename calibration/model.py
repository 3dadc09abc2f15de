"""The hand-eye measurement model shared by every solver, in one form for both set-ups.

For each sample i: ``T_camera_board_i = inv(X) @ G_i @ Y`` with

=============  =====================  =====================  ===========================
setup          X (sought)             Y (constant, unknown)  G_i (from the robot)
=============  =====================  =====================  ===========================
eye_to_hand    T_base_camera          T_flange_board         T_base_flange_i
eye_in_hand    T_flange_camera        T_base_board           T_flange_base_i = inv(T_base_flange_i)
=============  =====================  =====================  ===========================

Eye-in-hand: T_camera_board = T_camera_flange @ T_flange_base @ T_base_board. Eye-to-hand:
T_camera_board = T_camera_base @ T_base_flange @ T_flange_board. The two differ only in which robot pose
enters, so one solver serves both.
"""

from __future__ import annotations

import numpy as np

from deftrack.core.transforms import invert


def setup_error(setup: object, error: type[Exception] = ValueError, origin: str = "") -> Exception:
    """The error for an unknown set-up name (``origin``, a file, prefixes the message); raise it."""
    return error(f"{origin + ': ' if origin else ''}setup: expected 'eye_to_hand' or 'eye_in_hand', got {setup!r}")


#: The name of the constant transform Y per set-up (what "scatter" is measured on).
CONSTANT_NAME = {"eye_to_hand": "T_flange_board", "eye_in_hand": "T_base_board"}


def robot_motion(setup: str, T_base_flange: np.ndarray) -> np.ndarray:
    """G_i of the model for one flange pose (4, 4)."""
    if setup == "eye_to_hand":
        return np.asarray(T_base_flange, dtype=float)
    if setup == "eye_in_hand":
        return invert(np.asarray(T_base_flange, dtype=float))
    raise setup_error(setup)


def robot_flange_pose(setup: str, G: np.ndarray) -> np.ndarray:
    """(4, 4) T_base_flange of the model's robot motion ``G`` (the inverse of :func:`robot_motion`)."""
    return robot_motion(setup, G)


def predict_camera_board(X: np.ndarray, G: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(4, 4) T_camera_board the model predicts for robot motion ``G``."""
    return invert(X) @ G @ Y


def constant_per_sample(X: np.ndarray, Gs: list[np.ndarray], Cs: list[np.ndarray],
                        Gs_inv: list[np.ndarray] | None = None) -> np.ndarray:
    """(n, 4, 4) Y_i = inv(G_i) @ X @ C_i: the constant transform as each sample alone implies it (``Gs_inv``:
    the inverses, when the caller has them already)."""
    G_inv = np.array([invert(G) for G in Gs] if Gs_inv is None else Gs_inv, dtype=float)
    return G_inv @ np.asarray(X, dtype=float)[None] @ np.asarray(Cs, dtype=float)


def mean_constants(X: np.ndarray, G_inv: np.ndarray, C: np.ndarray, subsets: np.ndarray) -> np.ndarray:
    """(m, 4, 4) per subset k (``subsets`` (m, s) sample indices) the chordal mean of its samples' Y_i =
    inv(G_i) @ X_k @ C_i (:func:`constant_per_sample`, :func:`mean_transforms`), X (m, 4, 4), G_inv and C
    (n, 4, 4): every subset in one batched pass (each product, sum and decomposition the one of a subset alone)."""
    return mean_transforms(G_inv[subsets] @ X[:, None] @ C[subsets])


def mean_transform(Ts: list[np.ndarray]) -> np.ndarray:
    """(4, 4) chordal mean of rigid transforms: rotations projected back onto SO(3), translations averaged."""
    return mean_transforms(np.asarray(Ts, dtype=float)[None])[0]


def mean_transforms(Ts: np.ndarray) -> np.ndarray:
    """(m, 4, 4) :func:`mean_transform` of each of m sets of s transforms (m, s, 4, 4), all in one pass."""
    U, _, Vt = np.linalg.svd(Ts[:, :, :3, :3].sum(axis=1))
    D = np.zeros((len(Ts), 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.sign(np.linalg.det(U @ Vt))
    out = np.zeros((len(Ts), 4, 4))
    out[:, :3, :3] = U @ D @ Vt
    out[:, :3, 3] = Ts[:, :, :3, 3].mean(axis=1)
    out[:, 3, 3] = 1.0
    return out


def invert_many(T: np.ndarray) -> np.ndarray:
    """(n, 4, 4) inverses of rigid transforms (n, 4, 4)."""
    R_t = np.swapaxes(T[:, :3, :3], 1, 2)
    out = np.zeros_like(T)
    out[:, :3, :3] = R_t
    out[:, :3, 3] = -np.einsum("nij,nj->ni", R_t, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out
