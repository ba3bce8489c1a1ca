"""Where the hand keypoint model lives (written at install time by scripts/fetch_hand_model.py)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

PALM_ONNX = "palm_detection_full.onnx"
LANDMARK_ONNX = "hand_landmark_full.onnx"
MANIFEST = "manifest.json"
ENV_DIR = "DSPOSER_HAND_MODEL_DIR"


def default_model_dir() -> Path:
    """$DSPOSER_HAND_MODEL_DIR if set, else <sys.prefix>/share/dsposer_ros/models/hand_landmarks."""
    env = os.environ.get(ENV_DIR)
    if env:
        return Path(env)
    return Path(sys.prefix) / "share" / "dsposer_ros" / "models" / "hand_landmarks"
