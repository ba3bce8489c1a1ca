"""Known-answer and round-trip tests of dsposer_ros.geometry."""

import numpy as np
import pytest

from dsposer_ros import geometry as g

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
S = np.sqrt(0.5)


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return g.quat_to_matrix(rng.normal(size=(n, 4)))


def test_quaternion_known_answers() -> None:
    np.testing.assert_allclose(g.quat_to_matrix(np.array([0, 0, S, S])), RZ90, atol=1e-12)
    np.testing.assert_allclose(g.quat_to_matrix(np.array([0, 0, 0, 1.0])), np.eye(3))
    # 180 deg about x: w = 0 branch of the matrix -> quaternion conversion
    np.testing.assert_allclose(g.matrix_to_quat(np.diag([1.0, -1, -1])), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g.matrix_to_quat(RZ90), [0, 0, S, S], atol=1e-12)


def test_quaternion_round_trip_and_sign() -> None:
    r = random_rotations(500)
    q = g.matrix_to_quat(r)
    assert np.all(q[..., 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(g.quat_to_matrix(q), r, atol=1e-10)
    # leading shape is kept
    assert g.matrix_to_quat(r.reshape(5, 100, 3, 3)).shape == (5, 100, 4)


def test_quat_multiply_matches_matrix_product() -> None:
    rng = np.random.default_rng(1)
    a, b = g.normalize(rng.normal(size=(50, 4))), g.normalize(rng.normal(size=(50, 4)))
    lhs = g.quat_to_matrix(g.quat_multiply(a, b))
    np.testing.assert_allclose(lhs, g.quat_to_matrix(a) @ g.quat_to_matrix(b), atol=1e-10)
    ident = g.quat_multiply(a, g.quat_conjugate(a))
    np.testing.assert_allclose(ident, np.tile([0, 0, 0, 1.0], (50, 1)), atol=1e-12)


def test_rot6d_layout_and_gram_schmidt() -> None:
    m = np.arange(9.0).reshape(3, 3)
    # r11 r21 r31 r12 r22 r32 = first column then second column
    np.testing.assert_array_equal(g.matrix_to_rot6d(m), [0, 3, 6, 1, 4, 7])
    np.testing.assert_allclose(g.matrix_to_rot6d(RZ90), [0, 1, 0, -1, 0, 0])
    # a scaled, skewed pair still gives the nearest frame: x kept, y orthogonalised
    r = g.rot6d_to_matrix(np.array([2.0, 0, 0, 1.0, 3.0, 0]))
    np.testing.assert_allclose(r, np.eye(3), atol=1e-12)
    rots = random_rotations(200)
    np.testing.assert_allclose(g.rot6d_to_matrix(g.matrix_to_rot6d(rots)), rots, atol=1e-12)


def test_axis_angle() -> None:
    np.testing.assert_allclose(
        g.axis_angle_to_matrix(np.array([0, 0, np.pi / 2])), RZ90, atol=1e-12
    )
    np.testing.assert_allclose(g.axis_angle_to_matrix(np.zeros(3)), np.eye(3))
    np.testing.assert_allclose(g.matrix_to_axis_angle(RZ90), [0, 0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(g.matrix_to_axis_angle(np.eye(3)), [0, 0, 0], atol=1e-12)
    rots = random_rotations(300, seed=2)
    np.testing.assert_allclose(
        g.axis_angle_to_matrix(g.matrix_to_axis_angle(rots)), rots, atol=1e-9
    )
    aa = np.array([[0.3, -0.2, 0.1]])
    np.testing.assert_allclose(g.quat_to_axis_angle(g.axis_angle_to_quat(aa)), aa, atol=1e-12)
    np.testing.assert_allclose(g.rotation_angle(RZ90), np.pi / 2)


def test_euler_bvh_order() -> None:
    # CHANNELS Zrotation Xrotation Yrotation: R = Rz @ Rx @ Ry
    a = np.array([30.0, -20.0, 45.0])
    expect = g.axis_rotation("z", np.deg2rad(30)) @ g.axis_rotation("x", np.deg2rad(-20))
    expect = expect @ g.axis_rotation("y", np.deg2rad(45))
    np.testing.assert_allclose(g.euler_to_matrix(a, "ZXY", degrees=True), expect, atol=1e-12)
    np.testing.assert_allclose(
        g.euler_to_matrix(np.array([90.0, 0, 0]), "ZXY", True), RZ90, atol=1e-12
    )
    # 90 deg about x takes +y to +z
    rx = g.euler_to_matrix(np.array([np.pi / 2]), "X")
    np.testing.assert_allclose(rx @ [0, 1.0, 0], [0, 0, 1.0], atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "ZYX", "YXZ", "XZY", "YZX"])
def test_euler_round_trip(order: str) -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.5, 1.5, size=(100, 3))
    np.testing.assert_allclose(g.matrix_to_euler(g.euler_to_matrix(a, order), order), a, atol=1e-9)


def test_frame_change_bvh_y_up_z_forward() -> None:
    c = g.frame_change("+y", "+z")
    assert np.isclose(np.linalg.det(c), 1.0)
    np.testing.assert_allclose(c @ [0, 0, 1.0], [1, 0, 0])  # forward -> +x
    np.testing.assert_allclose(c @ [0, 1.0, 0], [0, 0, 1])  # up -> +z
    np.testing.assert_allclose(c @ [1.0, 0, 0], [0, 1, 0])  # BVH +x is the actor's left -> +y
    with pytest.raises(ValueError):
        g.frame_change("+y", "-y")
    with pytest.raises(ValueError):
        g.axis_vector("+w")


def test_checked_unit_quaternion() -> None:
    unit, problem = g.checked_unit_quaternion(np.array([0.0, 0.0, 0.0, 1.004]))
    np.testing.assert_allclose(unit, [0, 0, 0, 1.0])  # a small deviation is renormalised
    assert problem == ""
    for q, why in (
        ([0.0, 0.0, 0.0, 0.0], "zero quaternion"),
        ([0.0, 0.0, 1.0, 1.0], "quaternion not unit"),
        ([0.0, 0.0, 0.0, 0.98], "quaternion not unit"),
        ([np.nan, 0.0, 0.0, 1.0], "quaternion not finite"),
        ([1e300, 1e300, 0.0, 1.0], "quaternion not unit"),
    ):
        assert g.checked_unit_quaternion(np.array(q)) == (None, why)
