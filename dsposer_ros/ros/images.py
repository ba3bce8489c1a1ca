"""sensor_msgs/Image and CompressedImage -> numpy, with checks instead of crashes."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from dsposer_ros.errors import DetectionError

# encoding -> (channels, bytes per channel)
_LAYOUT = {
    "rgb8": (3, 1), "bgr8": (3, 1), "rgba8": (4, 1), "bgra8": (4, 1), "mono8": (1, 1),
    "8uc1": (1, 1), "8uc3": (3, 1), "8uc4": (4, 1), "rgb16": (3, 2), "bgr16": (3, 2),
    "rgba16": (4, 2), "bgra16": (4, 2), "mono16": (1, 2), "16uc1": (1, 2), "16uc3": (3, 2),
    "yuv422": (2, 1), "uyvy": (2, 1), "yuv422_yuy2": (2, 1), "yuyv": (2, 1),
}  # fmt: skip
# A sanity cap well above any headset camera; the detector downscales what it gets.
MAX_PIXELS = 64_000_000


def image_to_numpy(msg: Any) -> tuple[np.ndarray, str]:
    """sensor_msgs/Image -> (H, W[, C]) array and its encoding; DetectionError if malformed."""
    enc = msg.encoding.lower().strip()
    if enc not in _LAYOUT:
        raise DetectionError(f"unsupported image encoding {msg.encoding!r}")
    channels, size = _LAYOUT[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise DetectionError(f"empty image ({w}x{h})")
    if h * w > MAX_PIXELS:
        raise DetectionError(f"image of {w}x{h} pixels is larger than {MAX_PIXELS} pixels")
    if step < w * channels * size or len(msg.data) < step * h:
        raise DetectionError(
            f"image data ({len(msg.data)} bytes, step {step}) does not hold {w}x{h} {enc}"
        )
    dtype = np.dtype(np.uint8) if size == 1 else np.dtype(">u2" if msg.is_bigendian else "<u2")
    rows = np.frombuffer(bytes(msg.data[: step * h]), np.uint8).reshape(h, step)
    pixels = rows[:, : w * channels * size].copy().view(dtype).astype(dtype.newbyteorder("="))
    shape = (h, w) if channels == 1 else (h, w, channels)
    return pixels.reshape(shape), enc


def compressed_to_numpy(msg: Any) -> tuple[np.ndarray, str]:
    """sensor_msgs/CompressedImage (jpeg/png) -> BGR or mono array."""
    data = np.frombuffer(bytes(msg.data), np.uint8)
    if data.size == 0:
        raise DetectionError("empty compressed image")
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DetectionError(f"cannot decode compressed image (format {msg.format!r})")
    if image.ndim == 2:
        return image, "mono8" if image.dtype == np.uint8 else "mono16"
    if image.shape[2] == 4:
        return image, "bgra8"
    return image, "bgr8"
