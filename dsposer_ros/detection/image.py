"""Image input for the hand detector: sensor_msgs/Image encodings -> contiguous RGB uint8."""

from __future__ import annotations

import cv2
import numpy as np

from dsposer_ros.errors import DetectionError

# encoding -> (channels, dtype)
_ENCODINGS: dict[str, tuple[int, type]] = {
    "rgb8": (3, np.uint8), "bgr8": (3, np.uint8), "rgba8": (4, np.uint8), "bgra8": (4, np.uint8),
    "mono8": (1, np.uint8), "8uc1": (1, np.uint8), "8uc3": (3, np.uint8), "8uc4": (4, np.uint8),
    "rgb16": (3, np.uint16), "bgr16": (3, np.uint16), "rgba16": (4, np.uint16),
    "bgra16": (4, np.uint16), "mono16": (1, np.uint16), "16uc1": (1, np.uint16),
    "16uc3": (3, np.uint16),
    # ROS 'yuv422' is UYVY; 'yuv422_yuy2' (and 'yuyv') is YUYV. Two bytes per pixel.
    "yuv422": (2, np.uint8), "uyvy": (2, np.uint8), "yuv422_yuy2": (2, np.uint8),
    "yuyv": (2, np.uint8),
}
SUPPORTED_ENCODINGS = tuple(sorted(_ENCODINGS))


def to_rgb8(image: np.ndarray, encoding: str = "rgb8") -> np.ndarray:
    """Return an (H, W, 3) uint8 RGB copy of ``image`` given its sensor_msgs/Image encoding.

    16-bit data is scaled by its full range (value >> 8). Raises DetectionError for an unknown
    encoding, a shape or dtype that does not match it, an empty image or non-finite data.
    """
    enc = encoding.lower().strip()
    if enc not in _ENCODINGS:
        raise DetectionError(
            f"unsupported image encoding {encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}")
    if not isinstance(image, np.ndarray):
        raise DetectionError(f"image must be a numpy array, got {type(image).__name__}")
    channels, dtype = _ENCODINGS[enc]
    img = image
    if img.ndim == 3 and img.shape[2] == 1 and channels == 1:
        img = img[:, :, 0]
    want_ndim = 2 if channels == 1 else 3
    if img.ndim != want_ndim or (channels > 1 and img.shape[2] != channels):
        raise DetectionError(
            f"image of shape {image.shape} does not match encoding {encoding!r} "
            f"({channels} channel(s))")
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise DetectionError(f"empty image (shape {image.shape})")
    if img.dtype != dtype:
        raise DetectionError(f"encoding {encoding!r} needs dtype {np.dtype(dtype).name}, "
                             f"got {img.dtype}")
    if dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    img = np.ascontiguousarray(img)
    try:
        if enc in ("rgb8", "rgb16", "8uc3", "16uc3"):
            return img.copy() if img is image else img
        if enc in ("bgr8", "bgr16"):
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        if enc in ("rgba8", "rgba16", "8uc4"):
            return cv2.cvtColor(img, cv2.COLOR_RGBA2RGB)
        if enc in ("bgra8", "bgra16"):
            return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        if enc in ("mono8", "mono16", "8uc1", "16uc1"):
            return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        if img.shape[1] % 2:
            raise DetectionError(f"{encoding!r} needs an even width, got {img.shape[1]}")
        if enc in ("yuv422", "uyvy"):
            return cv2.cvtColor(img, cv2.COLOR_YUV2RGB_UYVY)
        return cv2.cvtColor(img, cv2.COLOR_YUV2RGB_YUYV)
    except cv2.error as exc:
        raise DetectionError(f"cannot convert a {image.shape} {encoding!r} image: {exc}") from exc
