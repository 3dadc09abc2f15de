import numpy as np
import pytest

from deftrack.core import transforms as tf


def random_transform(rng):
    R = tf.rotvec_to_matrix(rng.normal(size=3))
    return tf.make_transform(R, rng.normal(size=3))


def test_rotvec_round_trip_against_opencv():
    import cv2

    rng = np.random.default_rng(0)
    for _ in range(50):
        r = rng.normal(size=3)
        r *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(r)
        R_cv, _ = cv2.Rodrigues(r)
        np.testing.assert_allclose(tf.rotvec_to_matrix(r), R_cv, atol=1e-12)
        np.testing.assert_allclose(tf.matrix_to_rotvec(R_cv), r, atol=1e-9)


def test_rotvec_near_pi_keeps_the_rotation():
    for axis in (np.array([1.0, 0, 0]), np.array([0.0, 1, 1]) / np.sqrt(2), np.array([0.3, -0.4, 0.866])):
        axis = axis / np.linalg.norm(axis)
        R = tf.rotvec_to_matrix(axis * np.pi)
        np.testing.assert_allclose(tf.rotvec_to_matrix(tf.matrix_to_rotvec(R)), R, atol=1e-9)


def test_pose_vector_round_trip_and_composition():
    rng = np.random.default_rng(1)
    T_base_flange, T_flange_camera = random_transform(rng), random_transform(rng)
    T_base_camera = T_base_flange @ T_flange_camera
    p_camera = rng.normal(size=(5, 3))
    np.testing.assert_allclose(
        tf.apply(T_base_camera, p_camera), tf.apply(T_base_flange, tf.apply(T_flange_camera, p_camera)), atol=1e-12
    )
    np.testing.assert_allclose(tf.invert(T_base_camera) @ T_base_camera, np.eye(4), atol=1e-12)
    v = tf.matrix_to_pose_vector(T_base_camera)
    np.testing.assert_allclose(tf.pose_vector_to_matrix(v), T_base_camera, atol=1e-9)


def test_quaternion_xyzw():
    # 90 deg about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    R = tf.quat_xyzw_to_matrix([0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(tf.matrix_to_quat_xyzw(R), [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(tf.matrix_to_quat_xyzw(np.eye(3)), [0, 0, 0, 1])
    rng = np.random.default_rng(3)
    for _ in range(50):
        R = tf.rotvec_to_matrix(rng.normal(size=3))
        q = tf.matrix_to_quat_xyzw(R)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(tf.quat_xyzw_to_matrix(q), R, atol=1e-9)


@pytest.mark.parametrize(
    ("T", "message"),
    [
        (np.eye(3), "expected shape 4x4, got 3x3"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row must be"),
        (np.diag([1.0, 2.0, 1.0, 1.0]), "not orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "reflection"),
        ([[1, 0, 0, float("nan")], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "NaN"),
        ("abc", "expected"),
    ],
)
def test_check_transform_says_what_is_wrong(T, message):
    with pytest.raises(ValueError, match=message):
        tf.check_transform(T, "T_base_camera")


def test_transform_error():
    T = tf.make_transform(tf.rotvec_to_matrix([0, 0, np.radians(2.0)]), [0.001, 0, 0])
    dt, dr = tf.transform_error(np.eye(4), T)
    assert dt == pytest.approx(0.001) and dr == pytest.approx(2.0)


def test_look_at_points_the_optical_axis_at_the_target_and_rolls_to_image_down():
    rng = np.random.default_rng(5)
    for _ in range(50):
        eye, target, down = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        T_world_camera = tf.look_at(eye, target, down)
        tf.check_transform(T_world_camera, "look_at", tol=1e-9)
        R = T_world_camera[:3, :3]
        np.testing.assert_allclose(T_world_camera[:3, 3], eye, atol=1e-12)
        # The target lies on the camera's +z axis, at its distance.
        p_camera = tf.apply(tf.invert(T_world_camera), target[None])[0]
        np.testing.assert_allclose(p_camera, [0.0, 0.0, np.linalg.norm(target - eye)], atol=1e-9)
        # Image y is image_down with its optical-axis part removed: same direction, so y . down > 0, x . down = 0.
        assert R[:, 1] @ down > 0 and abs(R[:, 0] @ down) < 1e-9
    with pytest.raises(ValueError, match="parallel to the optical axis"):
        tf.look_at([0, 0, 1], [0, 0, 0], [0, 0, 5])


def test_batched_rotations_equal_the_one_at_a_time_forms():
    """rotvecs_to_matrices / matrices_to_rotvecs against rotvec_to_matrix / matrix_to_rotvec per item, with
    zero, tiny and half-turn rotations among random ones."""
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = rng.uniform(0.0, np.pi, 400)
    angles[:20], angles[20:40], angles[40:60] = 0.0, 1e-13, np.pi - rng.uniform(0.0, 1e-7, 20)
    rotvecs = axes * angles[:, None]
    R = tf.rotvecs_to_matrices(rotvecs)
    R_one = np.array([tf.rotvec_to_matrix(r) for r in rotvecs])
    assert np.abs(R - R_one).max() <= 1e-15
    assert np.abs(tf.axis_angle_to_matrices(axes, angles) - R_one).max() <= 1e-15
    assert np.array_equal(R[:40], np.broadcast_to(np.eye(3), (40, 3, 3)))  # below 1e-12 rad: the identity
    back = tf.matrices_to_rotvecs(R_one)
    back_one = np.array([tf.matrix_to_rotvec(m) for m in R_one])
    assert np.abs(back - back_one).max() <= 1e-15
    assert np.array_equal(back[40:60], back_one[40:60])  # near a half turn: the one-at-a-time form itself
    # and both round trips agree with the input (angles in [0, pi], so no sign ambiguity below pi)
    assert np.abs(back[60:] - rotvecs[60:]).max() <= 1e-9
