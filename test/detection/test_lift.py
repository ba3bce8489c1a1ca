"""3D lift: translation solve on synthetic projections, undistortion, frames, wrist orientation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dsposer_ros.detection.lift import (
    OPTICAL_IN_BODY,
    CameraIntrinsics,
    lift_hand,
    optical_pose_from_body,
    project,
    rotation_to_quaternion_xyzw,
    solve_translation,
    undistort_points,
    validate_k,
    wrist_rotation,
)
from dsposer_ros.errors import DetectionError

K = np.array([[600.0, 0.0, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])


def right_hand_local() -> np.ndarray:
    """A plausible right hand (metres, optical axes: x right, y down, z away), palm towards the
    camera, fingers up, origin near the hand centre (like the landmark model's output)."""
    wrist = np.array([0.0, 0.08, 0.0])
    # MCPs: thumb side on the image right for a right palm facing the camera
    pts = [wrist]
    for finger, (x, spread) in enumerate([(0.035, 0.5), (0.025, 0.1), (0.0, 0.0), (-0.02, -0.1),
                                          (-0.038, -0.2)]):
        base = np.array([x, 0.0 if finger else 0.05, 0.005 * finger])
        direction = np.array([np.sin(spread), -np.cos(spread), 0.01])
        seg = 0.025 if finger else 0.022
        pts += [base + direction * seg * j for j in range(4)]
    return np.array(pts)


def test_recovers_known_translation_to_sub_millimetre():
    local = right_hand_local()
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.25, 1.2)])
        uv = project(local + d, K)
        fit = solve_translation(uv, local, K)
        assert np.linalg.norm(fit.translation - d) < 1e-4
        assert fit.rms_px < 1e-6


def test_error_grows_gracefully_with_pixel_noise():
    """Mean 3D error vs 2D noise sigma at 0.5 m (200 trials each, measured when written):
    0.5 px -> 0.6 mm, 1 -> 1.4, 2 -> 3.0, 4 -> 5.7, 8 -> 11.5 mm (mostly depth); at 1.0 m about
    4x that. Bounds here are ~3x the measured means (20 trials)."""
    local = right_hand_local()
    d = np.array([0.1, 0.05, 0.5])
    uv = project(local + d, K)
    rng = np.random.default_rng(1)
    errors = {}
    for sigma in (0.5, 1.0, 2.0, 4.0, 8.0):
        e = [np.linalg.norm(solve_translation(uv + rng.normal(0, sigma, uv.shape), local, K)
                            .translation - d) for _ in range(20)]
        errors[sigma] = float(np.mean(e))
    # monotone-ish and bounded: depth error of a ~8 cm hand at 0.5 m grows ~linearly with noise
    assert errors[0.5] < 0.002
    assert errors[2.0] < 0.010
    assert errors[8.0] < 0.040
    assert errors[8.0] > errors[0.5]


def test_gauss_newton_improves_on_linear_with_wrong_shape():
    """With a mis-scaled local shape the linear initialisation is biased; GN lowers the true
    reprojection error."""
    local = right_hand_local()
    d = np.array([-0.05, 0.02, 0.6])
    uv = project(local + d, K) + np.random.default_rng(2).normal(0, 1.0, (21, 2))
    lin = solve_translation(uv, local * 1.1, K, iterations=0)
    gn = solve_translation(uv, local * 1.1, K, iterations=5)
    assert gn.rms_px <= lin.rms_px + 1e-12


@pytest.mark.parametrize("bad", [
    np.zeros((3, 3)),
    np.array([[np.nan, 0, 320], [0, 600, 240], [0, 0, 1]]),
    np.array([[-600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
    np.array([[600.0, 0, 320], [0, 0.0, 240], [0, 0, 1]]),
    np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 0]]),
    np.eye(4),
])
def test_bad_intrinsics_raise(bad):
    with pytest.raises(DetectionError):
        validate_k(bad)
    with pytest.raises(DetectionError):
        solve_translation(np.zeros((21, 2)), right_hand_local(), bad)


def test_bad_keypoints_raise():
    local = right_hand_local()
    with pytest.raises(DetectionError):
        solve_translation(np.full((21, 2), np.nan), local, K)
    with pytest.raises(DetectionError):
        solve_translation(np.zeros((20, 2)), local, K)


@pytest.mark.parametrize(("model", "d"), [
    ("plumb_bob", [-0.28, 0.09, 0.001, -0.0005, -0.02]),
    ("rational_polynomial", [-0.2, 0.05, 0.0005, 0.0002, 0.0, 0.01, 0.0, 0.0]),
    ("equidistant", [0.05, -0.01, 0.002, -0.0005]),
])
def test_undistortion_inverts_camera_distortion(model, d):
    intr = CameraIntrinsics.from_camera_info(K.reshape(-1), d, model)
    local = right_hand_local()
    t = np.array([0.12, -0.08, 0.55])
    pts = (local + t).reshape(-1, 1, 3)
    if model == "equidistant":
        distorted, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.array(d))
    else:
        distorted, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.array(d))
    distorted = distorted.reshape(-1, 2)
    und = undistort_points(distorted, intr)
    assert np.abs(und - project(local + t, K)).max() < 0.05
    assert np.abs(distorted - project(local + t, K)).max() > 1.0  # distortion mattered
    assert np.linalg.norm(solve_translation(und, local, K).translation - t) < 1e-3


def test_camera_info_validation():
    with pytest.raises(DetectionError):
        CameraIntrinsics.from_camera_info([0.0] * 9, [], "")
    with pytest.raises(DetectionError):
        CameraIntrinsics.from_camera_info(K.reshape(-1), [0.1, 0.0, 0.0, 0.0, 0.0], "fisheye62")
    with pytest.raises(DetectionError):
        CameraIntrinsics.from_camera_info(K.reshape(-1), [0.1, 0.0], "equidistant")
    zero = CameraIntrinsics.from_camera_info(K.reshape(-1), [0.0] * 5, "plumb_bob")
    assert not zero.is_distorted


def test_optical_frame_convention():
    # body frame x forward, y left, z up: a point 1 m ahead is optical (0, 0, 1)
    assert np.allclose(OPTICAL_IN_BODY @ [0, 0, 1], [1, 0, 0])  # optical z = body x
    assert np.allclose(OPTICAL_IN_BODY @ [1, 0, 0], [0, -1, 0])  # optical x (right) = -y (left)
    assert np.allclose(OPTICAL_IN_BODY @ [0, 1, 0], [0, 0, -1])  # optical y (down) = -z (up)
    assert np.isclose(np.linalg.det(OPTICAL_IN_BODY), 1.0)


def test_lift_to_world_with_camera_pose():
    local = right_hand_local()
    d = np.array([0.05, 0.1, 0.45])  # right of, below and ahead of the camera (optical frame)
    uv = project(local + d, K)
    # headset body at (1, 2, 1.6) in world, yawed 90 deg (looking along world +y)
    yaw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t_body = np.eye(4)
    t_body[:3, :3] = yaw
    t_body[:3, 3] = [1.0, 2.0, 1.6]
    lifted = lift_hand(uv, local, CameraIntrinsics(K), optical_pose_from_body(t_body), "right")
    wrist_cam = local[0] + d
    # optical -> body: forward = z, left = -x, up = -y; then yaw: body forward = world +y
    expect = np.array([1.0, 2.0, 1.6]) + yaw @ np.array([wrist_cam[2], -wrist_cam[0],
                                                         -wrist_cam[1]])
    assert np.linalg.norm(lifted.wrist_position - expect) < 1e-4
    assert lifted.keypoints_world.shape == (21, 3)
    r = lifted.wrist_rotation
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(r), 1.0)
    # the hand points up (fingers up in the image -> world +z), back of hand away from camera
    assert r[:, 0] @ [0, 0, 1] > 0.9
    assert r[:, 2] @ (yaw @ [1, 0, 0]) > 0.9
    q = lifted.wrist_quaternion
    assert np.isclose(np.linalg.norm(q), 1.0) and q[3] >= 0


def test_wrist_rotation_left_is_mirror_of_right():
    right = right_hand_local()
    left = right * [-1, 1, 1]
    rr = wrist_rotation(right, "right")
    rl = wrist_rotation(left, "left")
    # both z axes point to the back of the hand (away from the camera here: +z optical)
    assert rr[2, 2] > 0.9 and rl[2, 2] > 0.9
    with pytest.raises(DetectionError):
        wrist_rotation(right, "both")
    with pytest.raises(DetectionError):
        wrist_rotation(np.zeros((21, 3)), "right")


def test_quaternion_matches_rotation():
    rng = np.random.default_rng(3)
    for _ in range(50):
        r, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        r *= np.sign(np.linalg.det(r))
        x, y, z, w = rotation_to_quaternion_xyzw(r)
        back = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(back, r, atol=1e-9)


def test_bad_pose_raises():
    local = right_hand_local()
    uv = project(local + np.array([0, 0, 0.5]), K)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(DetectionError):
        lift_hand(uv, local, CameraIntrinsics(K), bad, "right")
