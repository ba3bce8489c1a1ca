"""Fixtures for the hand-detection tests: the installed model and the shared real images."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dsposer_ros.detection.model_files import LANDMARK_ONNX, PALM_ONNX, default_model_dir

# CI sets this after running scripts/fetch_hand_model.py, so a missing model fails instead of
# skipping there.
REQUIRE_MODEL = os.environ.get("DSPOSER_REQUIRE_HAND_MODEL", "") == "1"


@pytest.fixture(scope="session")
def hand_model_dir() -> Path:
    d = default_model_dir()
    if not ((d / PALM_ONNX).is_file() and (d / LANDMARK_ONNX).is_file()):
        msg = f"hand model not installed in {d}; run scripts/fetch_hand_model.py"
        if REQUIRE_MODEL:
            pytest.fail(msg)
        pytest.skip(msg)
    return d


@pytest.fixture(scope="session")
def detector_factory(hand_model_dir: Path):
    from dsposer_ros.detection.hand_detector import DetectorConfig, HandKeypointDetector

    def make(**kw) -> HandKeypointDetector:
        return HandKeypointDetector.from_path(hand_model_dir, DetectorConfig(**kw))

    return make


@pytest.fixture(scope="session")
def hand_images_dir(shared_dir: Path) -> Path:
    d = shared_dir / "data" / "hand-images"
    if not d.is_dir():
        pytest.skip(f"{d} (real hand photos) is not here")
    return d

