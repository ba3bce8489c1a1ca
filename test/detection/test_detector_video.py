"""Megamind.avi (720x528, 270 frames, a CG hand holding a glass in about half of them)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dsposer_ros.detection.handedness import HandednessTracker

# MediaPipe's own HandLandmarker (VIDEO mode, 2 cores) found a hand in 142 of the 270 frames
# (shared/notes/field.md); this re-implementation must land near that.
MEDIAPIPE_FRAMES_WITH_HAND = 142


@pytest.fixture(scope="module")
def frames(hand_images_dir) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(hand_images_dir / "Megamind.avi"))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    if len(out) != 270:
        pytest.skip(f"Megamind.avi decoded to {len(out)} frames, not 270 (codec missing?)")
    return out


@pytest.fixture(scope="module")
def tracked(frames, detector_factory):
    det = detector_factory(max_hands=2, redetect_interval=10)
    return [det.track(f, "bgr8") for f in frames]


def test_frames_with_a_hand_match_mediapipe(tracked):
    n = sum(1 for hands in tracked if hands)
    assert abs(n - MEDIAPIPE_FRAMES_WITH_HAND) <= 0.15 * MEDIAPIPE_FRAMES_WITH_HAND, n
    assert max(len(h) for h in tracked) <= 2


def test_tracking_agrees_with_per_frame_detection(frames, tracked, detector_factory):
    det = detector_factory()
    agree = both = 0
    errs = []
    for i in range(0, len(frames), 3):  # every third frame keeps this file fast
        d = det.detect(frames[i], "bgr8")
        t = tracked[i]
        agree += bool(d) == bool(t)
        if d and t:
            both += 1
            errs.append(np.median(np.linalg.norm(d[0].keypoints_2d - t[0].keypoints_2d, axis=1)))
    assert agree >= 0.8 * len(range(0, len(frames), 3))
    assert both >= 20
    # same hand, same place: median keypoint distance of a few pixels (hand ~150 px)
    assert np.median(errs) < 6.0, np.median(errs)


def test_tracks_are_continuous_and_labels_stable(tracked):
    hs = HandednessTracker()
    flips = 0
    last: dict[int, str] = {}
    jumps = []
    prev = None
    for hands in tracked:
        for a in hs.update_detections(hands):
            if a.track_id in last and last[a.track_id] != a.side:
                flips += 1
            last[a.track_id] = a.side
        if hands and prev:
            jumps.append(np.linalg.norm(hands[0].keypoints_2d[0] - prev[0].keypoints_2d[0]))
        prev = hands
    assert flips <= 1, flips
    # the wrist moves smoothly between consecutive tracked frames
    assert np.median(jumps) < 10.0, np.median(jumps)
