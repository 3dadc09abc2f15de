"""Rigid transforms: checks, inverses and conversions at the edges (UR pose vectors, OpenCV rvec/tvec).

Convention: ``T_a_b`` is a (4, 4) homogeneous transform mapping points from frame b into frame a,
``p_a = T_a_b @ p_b``. UR pose vectors ``[x, y, z, rx, ry, rz]`` (metres, rotation vector in radians)
appear only where we talk to a controller or read a file that uses them.
"""

from __future__ import annotations

import numpy as np

_EYE3 = np.eye(3)


def check_transform(T: object, name: str = "transform", tol: float = 1e-4) -> np.ndarray:
    """Return ``T`` as a (4, 4) float array, or raise ValueError naming ``name`` and what is wrong."""
    try:
        A = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a 4x4 list of numbers ({exc})") from None
    if A.shape != (4, 4):
        raise ValueError(f"{name}: expected shape 4x4, got {'x'.join(map(str, A.shape)) or 'a scalar'}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {A[3].tolist()}")
    R = A[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol:
        raise ValueError(f"{name}: rotation part is not orthonormal (max |R^T R - I| = {err:.2g})")
    if np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation part has determinant -1 (a reflection, not a rotation)")
    return A


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def look_at(eye_m: np.ndarray, target_m: np.ndarray, image_down: np.ndarray) -> np.ndarray:
    """(4, 4) ``T_world_camera`` of a camera at ``eye_m`` whose optical axis (z) passes through ``target_m``,
    rolled so that the image's downward axis (y) points along ``image_down`` projected perpendicular to
    the optical axis; all three in the world frame (metres; ``image_down`` any length).

    Raises ValueError when ``image_down`` is parallel to the optical axis or the eye is at the target.
    """
    eye = np.asarray(eye_m, dtype=float).reshape(3)
    z = np.asarray(target_m, dtype=float).reshape(3) - eye
    if np.linalg.norm(z) < 1e-12:
        raise ValueError("look_at: the eye is at the target")
    z /= np.linalg.norm(z)
    down = np.asarray(image_down, dtype=float).reshape(3)
    y = down - (down @ z) * z
    if np.linalg.norm(y) < 1e-9 * max(np.linalg.norm(down), 1.0):
        raise ValueError("look_at: image_down is parallel to the optical axis")
    y /= np.linalg.norm(y)
    return make_transform(np.column_stack([np.cross(y, z), y, z]), eye)


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: ``invert(T_a_b) == T_b_a``."""
    R, t = T[:3, :3], T[:3, 3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ t
    return Ti


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (N, 3) points with ``T``: ``apply(T_a_b, p_b) -> p_a``."""
    P = np.asarray(points, dtype=float)
    return P @ T[:3, :3].T + T[:3, 3]


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (axis * angle, radians) -> (3, 3) rotation matrix (Rodrigues)."""
    r = np.asarray(rotvec, dtype=float).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * (Kx @ Kx)


def axis_angle_to_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(n, 3) unit rotation axes and (n,) angles, radians -> (n, 3, 3) rotation matrices by Rodrigues'
    formula, as :func:`rotvec_to_matrix` computes one (the identity below 1e-12 rad, whatever the axis)."""
    K = np.zeros((len(angle), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = axis[:, 2], -axis[:, 1], axis[:, 0]
    R = _EYE3 + np.sin(angle)[:, None, None] * K + (1.0 - np.cos(angle))[:, None, None] * (K @ K)
    R[angle < 1e-12] = _EYE3
    return R


def rotvecs_to_matrices(rotvecs: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors (axis * angle, radians) -> (n, 3, 3) rotation matrices (Rodrigues)."""
    theta = np.linalg.norm(rotvecs, axis=1)
    return axis_angle_to_matrices(rotvecs / np.where(theta < 1e-12, 1.0, theta)[:, None], theta)


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) rotation vector, angle in [0, pi]."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos))
    if theta < 1e-9:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if np.pi - theta < 1e-6:
        # Near pi the antisymmetric part vanishes; take the axis from the symmetric part.
        M = (R + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(M)))
        axis = M[:, i] / np.sqrt(max(M[i, i], 1e-12))
        return axis / np.linalg.norm(axis) * theta
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w / (2.0 * np.sin(theta)) * theta


def matrices_to_rotvecs(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices -> (n, 3) rotation vectors, angles in [0, pi], all at once; near a half
    turn each by :func:`matrix_to_rotvec` (its axis from the symmetric part)."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    small = theta < 1e-9
    W = vee * np.where(small, 0.5, theta / (2.0 * np.sin(np.where(small, 1.0, theta))))[:, None]
    for m in np.flatnonzero(np.pi - theta < 1e-6):
        W[m] = matrix_to_rotvec(R[m])
    return W


def pose_vector_to_matrix(pose: np.ndarray) -> np.ndarray:
    """UR pose vector ``[x, y, z, rx, ry, rz]`` (m, rad) -> (4, 4) transform."""
    p = np.asarray(pose, dtype=float).reshape(6)
    return make_transform(rotvec_to_matrix(p[3:]), p[:3])


def matrix_to_pose_vector(T: np.ndarray) -> np.ndarray:
    """(4, 4) transform -> UR pose vector ``[x, y, z, rx, ry, rz]`` (m, rad)."""
    return np.concatenate([np.asarray(T, dtype=float)[:3, 3], matrix_to_rotvec(np.asarray(T)[:3, :3])])


def rvec_tvec_to_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """OpenCV ``rvec, tvec`` (object -> camera) -> (4, 4) ``T_camera_object``."""
    return make_transform(rotvec_to_matrix(np.asarray(rvec).reshape(3)), np.asarray(tvec).reshape(3))


def quat_xyzw_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion in (x, y, z, w) order -> (3, 3) rotation matrix."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> unit quaternion (x, y, z, w) with w >= 0 (the inverse of
    :func:`quat_xyzw_to_matrix`)."""
    rotvec = matrix_to_rotvec(R)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.concatenate([rotvec / angle * np.sin(angle / 2.0), [np.cos(angle / 2.0)]])


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a (3, 3) rotation in degrees (e.g. of ``R_a.T @ R_b`` to compare two rotations)."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def transform_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation difference in m, rotation difference in deg) between two transforms."""
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    return dt, rotation_angle_deg(T_a[:3, :3].T @ T_b[:3, :3])
