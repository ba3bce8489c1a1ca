"""Rotations, vectorised over leading axes: quaternions (x, y, z, w as ROS), rotation matrices,
6D (first two columns of R, ordered r11 r21 r31 r12 r22 r32), axis-angle and Euler angles in any
BVH channel order.

Every function takes arrays of shape (..., k) or (..., 3, 3) and keeps the leading shape. Angles
are radians unless a name says ``deg``. Rotation matrices act on column vectors (v' = R v).
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-9


def normalize(v: np.ndarray, axis: int = -1, eps: float = _EPS) -> np.ndarray:
    """Unit vectors along ``axis``; zero vectors stay zero instead of becoming NaN."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.maximum(n, eps)


# --- quaternions (x, y, z, w) -------------------------------------------------------------------

# A quaternion whose norm is further than this from 1 is not a rotation (a zeroed field, garbage);
# closer ones are renormalised (float32 drivers, values rounded to 2-3 decimals in a file).
QUAT_NORM_TOLERANCE = 0.01


def checked_unit_quaternion(
    q: np.ndarray, tolerance: float = QUAT_NORM_TOLERANCE
) -> tuple[np.ndarray | None, str]:
    """One xyzw quaternion -> (the unit quaternion, "") or (None, why it is not a rotation)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        return None, f"quaternion of shape {q.shape}"
    if not np.all(np.isfinite(q)):
        return None, "quaternion not finite"
    if np.max(np.abs(q)) > 1.0 + tolerance:  # also keeps the norm below from overflowing
        return None, "quaternion not unit"
    norm = float(np.sqrt(np.sum(q * q)))
    if norm == 0.0:
        return None, "zero quaternion"
    if abs(norm - 1.0) > tolerance:
        return None, "quaternion not unit"
    return q / norm, ""



def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions xyzw (normalised here) -> (..., 3, 3) rotation matrices."""
    q = normalize(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )  # fmt: skip
    return m.reshape((*q.shape[:-1], 3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions xyzw with w >= 0.

    Uses the largest of the four squared components for numerical stability (Shepperd's method).
    """
    m = np.asarray(m, dtype=np.float64)
    lead = m.shape[:-2]
    r = m.reshape(-1, 3, 3)
    t = np.stack(
        [
            1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2],  # 4x^2
            1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2],  # 4y^2
            1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2],  # 4z^2
            1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2],  # 4w^2
        ],
        axis=-1,
    )
    k = np.argmax(t, axis=-1)
    q = np.empty((r.shape[0], 4))
    s = np.sqrt(np.maximum(t[np.arange(r.shape[0]), k], _EPS))  # = 4 * |largest| / 2 ... * 2
    # Each branch: the largest component is s/2, the others from off-diagonal sums/differences.
    a = r[:, 2, 1] - r[:, 1, 2]
    b = r[:, 0, 2] - r[:, 2, 0]
    c = r[:, 1, 0] - r[:, 0, 1]
    d = r[:, 0, 1] + r[:, 1, 0]
    e = r[:, 0, 2] + r[:, 2, 0]
    f = r[:, 1, 2] + r[:, 2, 1]
    branches = [
        np.stack([s / 2, d / (2 * s), e / (2 * s), a / (2 * s)], -1),
        np.stack([d / (2 * s), s / 2, f / (2 * s), b / (2 * s)], -1),
        np.stack([e / (2 * s), f / (2 * s), s / 2, c / (2 * s)], -1),
        np.stack([a / (2 * s), b / (2 * s), c / (2 * s), s / 2], -1),
    ]
    for i, branch in enumerate(branches):
        sel = k == i
        q[sel] = branch[sel]
    q = normalize(q)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape((*lead, 4))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of xyzw quaternions (rotation b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse for unit quaternions) of xyzw quaternions."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


# --- 6D ------------------------------------------------------------------------------------------


def matrix_to_rot6d(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): first two columns, column-wise (r11 r21 r31 r12 r22 r32)."""
    m = np.asarray(m)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two columns (Zhou et al. 2019)."""
    d6 = np.asarray(d6, dtype=np.float64)
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = normalize(a1)
    b2 = normalize(a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


# --- axis-angle ----------------------------------------------------------------------------------


def axis_angle_to_matrix(aa: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors (axis * angle, radians) -> (..., 3, 3) by Rodrigues' formula."""
    aa = np.asarray(aa, dtype=np.float64)
    theta = np.linalg.norm(aa, axis=-1)[..., None, None]
    k = normalize(aa)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    kmat = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1)
    kmat = kmat.reshape((*aa.shape[:-1], 3, 3))
    eye = np.broadcast_to(np.eye(3), kmat.shape)
    return eye + np.sin(theta) * kmat + (1 - np.cos(theta)) * (kmat @ kmat)


def matrix_to_axis_angle(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) rotation vectors with angle in [0, pi] (via the quaternion)."""
    q = matrix_to_quat(m)  # w >= 0, so the angle is in [0, pi]
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2 * np.arctan2(s, q[..., 3])
    scale = np.where(s > _EPS, angle / np.maximum(s, _EPS), 2.0)  # small-angle limit: 2 * v
    return q[..., :3] * scale[..., None]


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw -> (..., 3) rotation vectors."""
    return matrix_to_axis_angle(quat_to_matrix(q))


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) xyzw quaternions."""
    aa = np.asarray(aa, dtype=np.float64)
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    axis = normalize(aa)
    return np.concatenate([axis * np.sin(theta / 2), np.cos(theta / 2)], axis=-1)


def rotation_angle(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (...,) rotation angle in radians, in [0, pi]."""
    m = np.asarray(m, dtype=np.float64)
    c = (np.trace(m, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))


# --- Euler angles (BVH) --------------------------------------------------------------------------


def axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation about 'x', 'y' or 'z' by ``angle`` radians; (...,) -> (..., 3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    ax = axis.lower()
    if ax == "x":
        rows = [o, z, z, z, c, -s, z, s, c]
    elif ax == "y":
        rows = [c, z, s, z, o, z, -s, z, c]
    elif ax == "z":
        rows = [c, -s, z, s, c, z, z, z, o]
    else:
        raise ValueError(f"rotation axis must be x, y or z, got {axis!r}")
    return np.stack(rows, axis=-1).reshape((*angle.shape, 3, 3))


def euler_to_matrix(angles: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Euler angles in BVH channel order -> rotation matrices.

    ``order`` lists the axes as the CHANNELS line does, e.g. "ZXY" for
    ``Zrotation Xrotation Yrotation``; ``angles[..., i]`` belongs to ``order[i]``. As in BVH, the
    result is R = R_order[0] @ R_order[1] @ R_order[2] (intrinsic rotations, applied to column
    vectors of the child frame).
    """
    angles = np.asarray(angles, dtype=np.float64)
    if len(order) != angles.shape[-1]:
        raise ValueError(f"order {order!r} does not match {angles.shape[-1]} angles")
    if degrees:
        angles = np.deg2rad(angles)
    out = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3)).copy()
    for i, ax in enumerate(order):
        out = out @ axis_rotation(ax, angles[..., i])
    return out


def matrix_to_euler(m: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` for a three-axis Tait-Bryan order (e.g. "ZXY").

    Returns (..., 3) angles; the middle angle is in [-pi/2, pi/2].
    """
    order_l = order.lower()
    if len(order_l) != 3 or set(order_l) != {"x", "y", "z"}:
        raise ValueError(f"order must be a permutation of xyz, got {order!r}")
    m = np.asarray(m, dtype=np.float64)
    i, j, k = ("xyz".index(a) for a in order_l)
    # Sign of the permutation decides the signs of the off-diagonal terms.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # R = Ri(a) Rj(b) Rk(c): R[i,k] = sign * sin(b), R[j,k] = -sign*sin(a)cos(b),
    # R[k,k] = cos(a)cos(b), R[i,j] = -sign*cos(b)sin(c), R[i,i] = cos(b)cos(c).
    b = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    out = np.stack([a, b, c], axis=-1)
    return np.rad2deg(out) if degrees else out


# --- frames --------------------------------------------------------------------------------------


def axis_vector(spec: str) -> np.ndarray:
    """'+x', '-y', 'z', ... -> unit vector (3,)."""
    s = spec.strip().lower()
    sign = -1.0 if s.startswith("-") else 1.0
    letter = s.lstrip("+-")
    if letter not in ("x", "y", "z") or len(letter) != 1:
        raise ValueError(f"axis must look like '+x', '-y' or 'z', got {spec!r}")
    v = np.zeros(3)
    v["xyz".index(letter)] = sign
    return v


def frame_change(up: str, forward: str) -> np.ndarray:
    """Rotation C taking source-world coordinates to REP 103 (x forward, y left, z up).

    ``up`` and ``forward`` name the source's axes, e.g. up='+y', forward='+z' for a y-up BVH whose
    actors face +z. The source must be right-handed; C is a proper rotation (det +1).
    """
    u, f = axis_vector(up), axis_vector(forward)
    if abs(float(u @ f)) > 0.5:
        raise ValueError(f"up {up!r} and forward {forward!r} must be different axes")
    left = np.cross(u, f)  # REP 103: y = z x x
    return np.stack([f, left, u], axis=0)  # rows: new x, y, z in source coordinates


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotation about +z (REP 103 up) by ``yaw`` radians."""
    return axis_rotation("z", yaw)
