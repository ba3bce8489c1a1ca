"""Lift detected hand keypoints to 3D (DSPoser Sec. 3.1) and place them in the world.

The landmark model gives metric keypoints H3D_local (shape only, origin near the hand centre, axes
of the camera optical frame) and 2D keypoints H2D. The hand's position is the translation d that
minimises the reprojection error sum_i || H2D_i - pi(K (H3D_local_i + d)) ||^2 with undistorted
pinhole intrinsics K. Solved by linear least squares (the cross-multiplied projection equations)
and refined by Gauss-Newton on the true reprojection error.

Frames (REP 103): the camera optical frame (suffix _optical) has z forward, x right, y down; a
camera body frame has x forward, y left, z up. ``OPTICAL_IN_BODY`` is the rotation of the optical
frame in the body frame, so T_world_optical = T_world_body @ [[OPTICAL_IN_BODY, 0], [0, 1]].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from dsposer_ros.errors import DetectionError

WRIST, INDEX_MCP, MIDDLE_MCP, LITTLE_MCP = 0, 5, 9, 17

# columns: optical x (right) = body -y, optical y (down) = body -z, optical z (fwd) = body x
OPTICAL_IN_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

_DISTORTION_SIZES = {"plumb_bob": (5,), "rational_polynomial": (8,), "equidistant": (4,)}


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics and distortion as sensor_msgs/CameraInfo carries them (k, d, model)."""

    k: np.ndarray  # (3, 3)
    distortion_model: str = ""
    d: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        k = np.asarray(self.k, dtype=np.float64)
        if k.shape == (9,):
            k = k.reshape(3, 3)
        object.__setattr__(self, "k", validate_k(k))
        d = np.asarray(self.d, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(d)):
            raise DetectionError(f"distortion coefficients are not finite: {d}")
        model = self.distortion_model.strip().lower()
        if d.size and np.any(d != 0.0):
            if model not in _DISTORTION_SIZES:
                raise DetectionError(
                    f"unsupported distortion model {self.distortion_model!r} with non-zero "
                    f"coefficients; supported: {', '.join(_DISTORTION_SIZES)}")
            if d.size not in _DISTORTION_SIZES[model] and not (
                    model == "plumb_bob" and d.size in (4, 8, 12, 14)):
                raise DetectionError(f"{model} needs {_DISTORTION_SIZES[model][0]} "
                                     f"coefficients, got {d.size}")
        object.__setattr__(self, "d", d)
        object.__setattr__(self, "distortion_model", model)

    @classmethod
    def from_camera_info(cls, k: Sequence[float], d: Sequence[float], distortion_model: str
                         ) -> CameraIntrinsics:
        """From CameraInfo's k (9, row-major), d and distortion_model fields."""
        return cls(np.asarray(k, float).reshape(3, 3), distortion_model, np.asarray(d, float))

    @property
    def is_distorted(self) -> bool:
        return bool(self.d.size and np.any(self.d != 0.0))


def validate_k(k: np.ndarray) -> np.ndarray:
    """Check a 3x3 pinhole matrix: finite, fx, fy > 0, last row (0, 0, 1). Returns float64 K."""
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3):
        raise DetectionError(f"intrinsics K must be 3x3, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise DetectionError(f"intrinsics K has non-finite entries: {k.tolist()}")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise DetectionError(f"intrinsics K needs positive focal lengths, got fx={k[0, 0]}, "
                             f"fy={k[1, 1]} (an uncalibrated CameraInfo has K = 0)")
    if not np.allclose(k[2], [0.0, 0.0, 1.0]) or k[1, 0] != 0.0:
        raise DetectionError(
            f"intrinsics K is not an upper-triangular pinhole matrix: {k.tolist()}")
    return k


def undistort_points(points: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Pixel coordinates in the distorted image -> pixels of the ideal pinhole camera with K."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not intr.is_distorted:
        return pts.copy()
    src = pts.reshape(-1, 1, 2)
    try:
        if intr.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(src, intr.k, intr.d[:4], P=intr.k)
        else:
            out = cv2.undistortPoints(src, intr.k, intr.d, P=intr.k)
    except cv2.error as exc:
        raise DetectionError(f"undistorting {len(pts)} points failed: {exc}") from exc
    return out.reshape(-1, 2)


def project(points_cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Pinhole projection of (N, 3) optical-frame points to (N, 2) pixels."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[:, 2]
    return np.stack([k[0, 0] * p[:, 0] / z + k[0, 1] * p[:, 1] / z + k[0, 2],
                     k[1, 1] * p[:, 1] / z + k[1, 2]], axis=1)


@dataclass(frozen=True)
class TranslationFit:
    translation: np.ndarray  # (3,) d, optical frame, metres
    keypoints_camera: np.ndarray  # (N, 3) H3D_local + d
    rms_px: float  # reprojection RMS after refinement (pixels)
    iterations: int


def solve_translation(kp2d: np.ndarray, kp3d_local: np.ndarray, k: np.ndarray,
                      weights: np.ndarray | None = None, iterations: int = 5) -> TranslationFit:
    """argmin_d sum_i w_i || kp2d_i - pi(K (kp3d_local_i + d)) ||^2.

    kp2d must already be undistorted (undistort_points). Linear least squares initialisation,
    then up to ``iterations`` Gauss-Newton steps. Raises DetectionError on bad input or when the
    solution puts keypoints behind the camera.
    """
    k = validate_k(k)
    u = np.asarray(kp2d, dtype=np.float64).reshape(-1, 2)
    x = np.asarray(kp3d_local, dtype=np.float64).reshape(-1, 3)
    if len(u) != len(x) or len(u) < 2:
        raise DetectionError(f"need >= 2 matching 2D/3D keypoints, got {len(u)} and {len(x)}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
        raise DetectionError("keypoints contain NaN or inf")
    w = np.ones(len(u)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(w) != len(u) or np.any(w < 0) or not np.all(np.isfinite(w)) or w.sum() <= 0:
        raise DetectionError("weights must be finite, >= 0, one per keypoint, not all zero")
    fx, fy, s, cx, cy = k[0, 0], k[1, 1], k[0, 1], k[0, 2], k[1, 2]
    # normalised coordinates remove K (incl. skew): a = (x + dx)/(z + dz), b = (y + dy)/(z + dz)
    b_n = (u[:, 1] - cy) / fy
    a_n = (u[:, 0] - cx - s * b_n) / fx
    sw = np.sqrt(w)
    zeros, ones = np.zeros(len(u)), np.ones(len(u))
    a_mat = np.concatenate([np.stack([ones, zeros, -a_n], 1) * (sw * fx)[:, None],
                            np.stack([zeros, ones, -b_n], 1) * (sw * fy)[:, None]])
    rhs = np.concatenate([(a_n * x[:, 2] - x[:, 0]) * sw * fx, (b_n * x[:, 2] - x[:, 1]) * sw * fy])
    d, *_ = np.linalg.lstsq(a_mat, rhs, rcond=None)
    if not np.all(x[:, 2] + d[2] > 1e-6):
        raise DetectionError(f"linear hand translation puts keypoints behind the camera: {d}")

    def residual(dv: np.ndarray) -> np.ndarray:
        return ((project(x + dv, k) - u) * sw[:, None]).reshape(-1)

    r = residual(d)
    done = 0
    for done in range(1, iterations + 1):  # noqa: B007
        p = x + d
        zinv = 1.0 / p[:, 2]
        jac = np.zeros((len(u), 2, 3))
        jac[:, 0, 0] = fx * zinv
        jac[:, 0, 1] = s * zinv
        jac[:, 0, 2] = -(fx * p[:, 0] + s * p[:, 1]) * zinv ** 2
        jac[:, 1, 1] = fy * zinv
        jac[:, 1, 2] = -fy * p[:, 1] * zinv ** 2
        jac = (jac * sw[:, None, None]).reshape(-1, 3)
        step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
        # halve the step until the cost drops and depth stays positive
        for _ in range(10):
            cand = d + step
            if np.all(x[:, 2] + cand[2] > 1e-6):
                rc = residual(cand)
                if rc @ rc <= r @ r:
                    break
            step *= 0.5
        else:
            break
        d, r = cand, rc
        if np.linalg.norm(step) < 1e-9:
            break
    rms = float(np.sqrt((r @ r) / (2.0 * w.sum())))
    return TranslationFit(translation=d, keypoints_camera=x + d, rms_px=rms, iterations=done)


def wrist_rotation(kp3d: np.ndarray, side: str) -> np.ndarray:
    """Hand frame from keypoints (any frame): x = wrist -> middle MCP, z = back of the hand
    (normal of the wrist / index MCP / little MCP plane), y = z cross x. Returns a 3x3 rotation
    whose columns are the hand axes in the keypoints' frame.
    """
    if side not in ("left", "right"):
        raise DetectionError(f"side must be 'left' or 'right', got {side!r}")
    p = np.asarray(kp3d, dtype=np.float64)
    xa = p[MIDDLE_MCP] - p[WRIST]
    n = np.cross(p[INDEX_MCP] - p[WRIST], p[LITTLE_MCP] - p[WRIST])
    # for a right hand (index x little) points out of the palm; flip to the back of the hand
    if side == "right":
        n = -n
    nx = np.linalg.norm(xa)
    if nx < 1e-9 or np.linalg.norm(n) < 1e-12:
        raise DetectionError("degenerate hand keypoints: cannot define a wrist orientation")
    xa = xa / nx
    z = n - (n @ xa) * xa
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise DetectionError("degenerate hand keypoints: palm plane contains the hand axis")
    z = z / nz
    y = np.cross(z, xa)
    return np.stack([xa, y, z], axis=1)


def rotation_to_quaternion_xyzw(r: np.ndarray) -> np.ndarray:
    """3x3 rotation -> unit quaternion (x, y, z, w), w >= 0."""
    m = np.asarray(r, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, kk = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[kk, kk])
        q = [0.0, 0.0, 0.0, (m[kk, j] - m[j, kk]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[kk] = (m[kk, i] + m[i, kk]) / s
    qa = np.asarray(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def validate_pose(t: np.ndarray, name: str = "camera pose") -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise DetectionError(f"{name} must be a finite 4x4 matrix, got shape {t.shape}")
    r = t[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-5) or np.linalg.det(r) < 0 or \
            not np.allclose(t[3], [0, 0, 0, 1]):
        raise DetectionError(f"{name} is not a rigid transform (orthonormal R, last row 0 0 0 1)")
    return t


def optical_pose_from_body(t_world_body: np.ndarray) -> np.ndarray:
    """T_world_optical from the pose of a camera body frame (x forward, y left, z up)."""
    t = validate_pose(t_world_body, "camera body pose").copy()
    t[:3, :3] = t[:3, :3] @ OPTICAL_IN_BODY
    return t


@dataclass(frozen=True)
class LiftedHand:
    wrist_position: np.ndarray  # (3,) world, metres
    wrist_rotation: np.ndarray  # (3, 3) hand axes in world
    wrist_quaternion: np.ndarray  # (4,) xyzw
    keypoints_world: np.ndarray  # (21, 3)
    keypoints_camera: np.ndarray  # (21, 3) optical frame
    translation: np.ndarray  # (3,) d in the optical frame
    reprojection_rms_px: float


def lift_hand(kp2d: np.ndarray, kp3d_local: np.ndarray, intrinsics: CameraIntrinsics,
              t_world_optical: np.ndarray, side: str, iterations: int = 5) -> LiftedHand:
    """Full lift: undistort 2D keypoints, solve d, transform to world, wrist pose.

    kp2d: (21, 2) pixels in the raw (distorted) image; kp3d_local: (21, 3) metres in optical-frame
    axes (HandDetection.keypoints_3d); t_world_optical: 4x4 pose of the camera optical frame in
    the world (use optical_pose_from_body for a body-frame pose); side: 'left' / 'right'.
    """
    t = validate_pose(t_world_optical)
    u = undistort_points(kp2d, intrinsics)
    fit = solve_translation(u, kp3d_local, intrinsics.k, iterations=iterations)
    world = fit.keypoints_camera @ t[:3, :3].T + t[:3, 3]
    rot = t[:3, :3] @ wrist_rotation(fit.keypoints_camera, side)
    return LiftedHand(wrist_position=world[WRIST].copy(), wrist_rotation=rot,
                      wrist_quaternion=rotation_to_quaternion_xyzw(rot), keypoints_world=world,
                      keypoints_camera=fit.keypoints_camera, translation=fit.translation,
                      reprojection_rms_px=fit.rms_px)
