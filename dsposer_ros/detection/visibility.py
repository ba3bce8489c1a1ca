"""Camera visibility of hands: detection threshold, and predicted-hand ROIs for guided search."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.detection.lift import project, validate_k, validate_pose
from dsposer_ros.errors import DetectionError


def is_visible(confidence: float | None, threshold: float = 0.5) -> bool:
    """A hand is visible in a frame when it was detected with confidence >= threshold."""
    if not 0.0 <= threshold <= 1.0:
        raise DetectionError(f"visibility threshold must be in [0, 1], got {threshold}")
    return confidence is not None and bool(np.isfinite(confidence)) and confidence >= threshold


@dataclass(frozen=True)
class ImageRoi:
    """Axis-aligned pixel box (x0, y0, x1, y1), clipped to the image, plus the projected centre."""

    x0: float
    y0: float
    x1: float
    y1: float
    centre: tuple[float, float]
    depth: float  # metres along the optical axis

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0


def project_hand_roi(mean_world: np.ndarray, cov_world: np.ndarray, k: np.ndarray,
                     t_world_optical: np.ndarray, image_size: tuple[int, int],
                     n_sigma: float = 3.0, hand_radius: float = 0.1, near: float = 0.05
                     ) -> ImageRoi | None:
    """Project a predicted wrist position N(mean, cov) (world, metres) into the image as a box.

    The box covers ``n_sigma`` standard deviations of the linearised projected covariance plus the
    projected hand radius. Returns None when the mean is behind / too near the camera or the box
    misses the image (width, height). Undistorted pinhole K; distortion is not applied.
    """
    k = validate_k(k)
    t = validate_pose(t_world_optical)
    mu = np.asarray(mean_world, dtype=np.float64).reshape(3)
    cov = np.asarray(cov_world, dtype=np.float64).reshape(3, 3)
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(cov))):
        raise DetectionError("predicted hand mean / covariance not finite")
    if not np.allclose(cov, cov.T, atol=1e-9) or np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() \
            < -1e-12:
        raise DetectionError("hand covariance must be symmetric positive semi-definite")
    width, height = image_size
    r = t[:3, :3]
    p = r.T @ (mu - t[:3, 3])
    if p[2] <= near:
        return None
    c = r.T @ cov @ r
    fx, fy, s = k[0, 0], k[1, 1], k[0, 1]
    z = p[2]
    jac = np.array([[fx / z, s / z, -(fx * p[0] + s * p[1]) / z ** 2],
                    [0.0, fy / z, -fy * p[1] / z ** 2]])
    cov2 = jac @ c @ jac.T
    centre = project(p[None], k)[0]
    half = n_sigma * np.sqrt(np.clip(np.diag(cov2), 0.0, None)) + \
        np.array([fx, fy]) * hand_radius / z
    x0, y0 = centre - half
    x1, y1 = centre + half
    x0, y0 = max(x0, 0.0), max(y0, 0.0)
    x1, y1 = min(x1, float(width)), min(y1, float(height))
    if x1 <= x0 or y1 <= y0:
        return None
    return ImageRoi(float(x0), float(y0), float(x1), float(y1),
                    (float(centre[0]), float(centre[1])), float(z))
