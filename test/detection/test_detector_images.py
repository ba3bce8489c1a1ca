"""HandKeypointDetector on real photos (shared/data/hand-images) and on images without hands."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dsposer_ros.detection.hand_detector import HandKeypointDetector
from dsposer_ros.errors import DetectionError

# Boxes (x0, y0, x1, y1, pixels) drawn by eye around the visible hand in each photo (looked at
# with a 50 px grid overlay), before running the detector:
EXPECTED = {
    # open hand, fingers to the right, thumb at the top; the wrist leaves the frame on the left
    "handSrc.jpg": [(0, 0, 550, 455)],
    # hand on the right holding the clock: fingers over its top edge, thumb below it
    "Threshold_inRange_Tutorial_Result_input.jpeg": [(360, 120, 610, 415)],
    # greyscale: hand holding the chessboard's right edge, watch at the wrist
    "right04.jpg": [(405, 185, 525, 385)],
    # footballer: his left hand (image right, ~45 px) and his right hand (image left, ~35 px)
    "messi5.jpg": [(335, 145, 382, 180), (62, 82, 108, 108)],
}
MIN_IOU = 0.35


def read_bgr(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"cannot read {path}"
    return img


def iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = lambda r: (r[2] - r[0]) * (r[3] - r[1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


@pytest.fixture(scope="module")
def det(detector_factory) -> HandKeypointDetector:
    return detector_factory()


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_hand_found_where_it_is(det, hand_images_dir, name):
    img = read_bgr(hand_images_dir / name)
    hands = det.detect(img, "bgr8")
    assert hands, f"no hand found in {name}"
    for h in hands:
        best = max(iou(h.bbox(), e) for e in EXPECTED[name])
        assert best >= MIN_IOU, f"{name}: keypoint box {h.bbox()} matches no expected hand"
        assert h.keypoints_2d.shape == (21, 2) and h.keypoints_3d.shape == (21, 3)
        assert 0.5 <= h.confidence <= 1.0 and h.detection_score >= 0.5
        assert h.handedness in ("left", "right") and 0.5 <= h.handedness_score <= 1.0
        # metric shape: wrist -> middle MCP of an adult hand is ~7-11 cm; span well under 30 cm
        palm = np.linalg.norm(h.keypoints_3d[9] - h.keypoints_3d[0])
        assert 0.04 < palm < 0.15, palm
        assert np.ptp(h.keypoints_3d, axis=0).max() < 0.3


def test_handedness_of_known_hand_and_mirror(det, hand_images_dir):
    # The clock is held with the person's left hand (he faces the camera, the hand is on the image
    # right, knuckles towards the camera); the mirrored image must read as a right hand.
    img = read_bgr(hand_images_dir / "Threshold_inRange_Tutorial_Result_input.jpeg")
    (h,) = det.detect(img, "bgr8")
    assert h.handedness == "left"
    (m,) = det.detect(np.ascontiguousarray(img[:, ::-1]), "bgr8")
    assert m.handedness == "right"
    # mirrored keypoints land on the mirrored positions
    w = img.shape[1]
    mirrored = m.keypoints_2d.copy()
    mirrored[:, 0] = w - 1 - mirrored[:, 0]
    assert np.median(np.linalg.norm(mirrored - h.keypoints_2d, axis=1)) < 8.0


def _no_hand_images(hand_images_dir) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    messi = read_bgr(hand_images_dir / "messi5.jpg")
    right04 = read_bgr(hand_images_dir / "right04.jpg")
    clock = read_bgr(hand_images_dir / "Threshold_inRange_Tutorial_Result_input.jpeg")
    return {
        "messi5 legs, ball and grass (below the hands)": messi[195:, :],
        "right04 chessboard without the hand": right04[40:420, 0:390],
        "clock photo: window and wall left of the person": clock[:, :175],
        "uniform noise": rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
        "smooth noise": cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
                                         (0, 0), 8),
        "flat grey": np.full((480, 640, 3), 128, np.uint8),
        "black": np.zeros((480, 640, 3), np.uint8),
        "white": np.full((480, 640, 3), 255, np.uint8),
        "tiny": rng.integers(0, 256, (9, 13, 3), dtype=np.uint8),
    }


def test_no_hand_invented(det, hand_images_dir):
    found = {name: len(det.detect(np.ascontiguousarray(img), "bgr8"))
             for name, img in _no_hand_images(hand_images_dir).items()}
    assert all(n == 0 for n in found.values()), found


def test_tracking_invents_nothing_either(detector_factory, hand_images_dir):
    det = detector_factory()
    for img in _no_hand_images(hand_images_dir).values():
        for _ in range(3):
            assert det.track(np.ascontiguousarray(img), "bgr8") == []


def _convert(bgr: np.ndarray, encoding: str) -> np.ndarray:
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if encoding == "rgb8":
        return rgb
    if encoding == "rgba8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA)
    if encoding == "bgra8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    if encoding == "mono8":
        return grey
    if encoding == "mono16":
        return grey.astype(np.uint16) * 257
    if encoding == "rgb16":
        return rgb.astype(np.uint16) * 257
    if encoding == "yuv422_yuy2":
        yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV)
        out = np.empty((bgr.shape[0], bgr.shape[1], 2), np.uint8)
        out[:, :, 0] = yuv[:, :, 0]
        out[:, 0::2, 1] = yuv[:, 0::2, 1]
        out[:, 1::2, 1] = yuv[:, 0::2, 2]
        return out
    raise AssertionError(encoding)


@pytest.mark.parametrize("encoding", ["rgb8", "rgba8", "bgra8", "mono8", "mono16", "rgb16",
                                      "yuv422_yuy2"])
def test_encodings_give_the_same_hand(det, hand_images_dir, encoding):
    # right04 is greyscale, so every encoding (mono included) carries the same pixels; a colour
    # photo turned grey loses the skin cue (handSrc.jpg in grey is not found: see the status doc)
    bgr = read_bgr(hand_images_dir / "right04.jpg")
    (ref,) = det.detect(bgr, "bgr8")
    hands = det.detect(_convert(bgr, encoding), encoding)
    assert len(hands) == 1
    assert same_hand(hands[0], ref)


def same_hand(h, ref, offset=(0.0, 0.0), scale=1.0) -> bool:
    """Median keypoint distance below 8% of the reference hand's box diagonal."""
    x0, y0, x1, y1 = ref.bbox()
    pts = h.keypoints_2d / scale - np.asarray(offset)
    err = np.median(np.linalg.norm(pts - ref.keypoints_2d, axis=1))
    return bool(err < 0.08 * np.hypot(x1 - x0, y1 - y0))


def test_odd_sizes_and_huge_images(det, hand_images_dir):
    bgr = read_bgr(hand_images_dir / "right04.jpg")
    (ref,) = det.detect(bgr, "bgr8")
    # odd size: 1 px cropped, padded to 641 x 479
    odd = np.zeros((479, 641, 3), np.uint8)
    odd[:, 2:641] = bgr[1:, :639]
    (h,) = det.detect(odd, "bgr8")
    assert same_hand(h, ref, offset=(2, -1))
    # very wide (2.7:1) canvas: the palm detector runs on overlapping square tiles
    wide = np.zeros((479, 1279, 3), np.uint8)
    wide[:, 603:1242] = bgr[1:, :639]
    (h,) = det.detect(wide, "bgr8")
    assert same_hand(h, ref, offset=(603, -1))
    # and tall (1:2.5)
    tall = np.zeros((1600, 640, 3), np.uint8)
    tall[900:1380] = bgr
    (h,) = det.detect(tall, "bgr8")
    assert same_hand(h, ref, offset=(0, 900))
    # huge: 8x upscale (5120 x 3840) is downscaled internally, keypoints come back in full pixels
    big = cv2.resize(bgr, None, fx=8, fy=8, interpolation=cv2.INTER_LINEAR)
    (hb,) = det.detect(big, "bgr8")
    assert same_hand(hb, ref, scale=8.0)


@pytest.mark.parametrize(("image", "encoding"), [
    (np.zeros((0, 0, 3), np.uint8), "bgr8"),
    (np.zeros((480, 0, 3), np.uint8), "bgr8"),
    (np.zeros((1, 1, 3), np.uint8), "bgr8"),
    (np.zeros((48, 64, 3), np.float32), "bgr8"),
    (np.zeros((48, 64), np.uint8), "bgr8"),
    (np.zeros((48, 64, 3), np.uint8), "mono8"),
    (np.zeros((48, 64, 3), np.uint8), "jpeg"),
    (np.zeros((48, 63, 2), np.uint8), "yuv422"),
    ([[1, 2], [3, 4]], "mono8"),
])
def test_bad_images_raise_clear_errors(det, image, encoding):
    with pytest.raises(DetectionError):
        det.detect(image, encoding)


def test_missing_model_is_a_detection_error(tmp_path):
    with pytest.raises(DetectionError, match="fetch_hand_model"):
        HandKeypointDetector.from_path(tmp_path)


def test_guided_search_finds_a_small_hand_the_full_pass_misses(det, hand_images_dir):
    img = np.ascontiguousarray(read_bgr(hand_images_dir / "messi5.jpg")[:, ::-1])
    w = img.shape[1]
    x0, y0, x1, y1 = EXPECTED["messi5.jpg"][0]
    mirrored_box = (w - 1 - x1, y0, w - 1 - x0, y1)
    # at whole-image scale the mirrored ~45 px hand stays under the palm detector's threshold
    assert det.detect(img, "bgr8") == []
    # a predicted ROI around it (as visibility.project_hand_roi would give) finds it
    prior = (mirrored_box[0] - 40, mirrored_box[1] - 40, mirrored_box[2] + 40, mirrored_box[3] + 40)
    hands = det.detect(img, "bgr8", search_regions=[prior])
    assert len(hands) == 1 and iou(hands[0].bbox(), mirrored_box) >= MIN_IOU


def test_guided_search_invents_nothing(det, hand_images_dir):
    img = read_bgr(hand_images_dir / "messi5.jpg")
    hands = det.detect(img, "bgr8", search_regions=[(0, 250, 120, 342), (420, 0, 548, 100),
                                                    (200, 260, 330, 342)])
    for h in hands:
        assert max(iou(h.bbox(), e) for e in EXPECTED["messi5.jpg"]) >= MIN_IOU
    with pytest.raises(DetectionError):
        det.detect(img, "bgr8", search_regions=[(10, 10, 5, 5)])
    with pytest.raises(DetectionError):
        det.detect(img, "bgr8", search_regions=[(np.nan, 0, 5, 5)])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_metric_keypoints_reproject_onto_the_2d_keypoints(det, hand_images_dir, name):
    """keypoints_3d are in camera axes: with a plausible K (f = image width) the best translation
    makes them reproject onto keypoints_2d within a few % of the hand's size. (Measured when
    written: 2.6 / 2.7 / 3.2 / 3.3 %; the unrotated model output does far worse or lands behind
    the camera.)"""
    from dsposer_ros.detection.lift import solve_translation

    img = read_bgr(hand_images_dir / name)
    h_px, w_px = img.shape[:2]
    k = np.array([[w_px, 0.0, w_px / 2], [0.0, w_px, h_px / 2], [0.0, 0.0, 1.0]])
    for h in det.detect(img, "bgr8"):
        fit = solve_translation(h.keypoints_2d, h.keypoints_3d, k)
        size = np.ptp(h.keypoints_2d, axis=0).max()
        assert fit.rms_px < 0.05 * size, (fit.rms_px, size)
        assert 0.05 < fit.translation[2] < 5.0


def test_tracking_schedule(detector_factory, hand_images_dir):
    det = detector_factory(idle_detect_interval=3, redetect_interval=4)
    blank = np.full((480, 640, 3), 90, np.uint8)
    ran = []
    for _ in range(7):
        assert det.track(blank, "bgr8") == []
        ran.append(det.last_redetected)
    assert ran == [True, False, False, True, False, False, True]
    # a search region forces a search while fewer than max_hands are tracked
    det.track(blank, "bgr8", search_regions=[(10, 10, 200, 200)])
    assert det.last_redetected
    # with a hand in view: detection on frame 1, then landmarks only until the re-detect period
    hand = read_bgr(hand_images_dir / "right04.jpg")
    det.reset()
    ran = []
    for _ in range(6):
        (h,) = det.track(hand, "bgr8")
        ran.append(det.last_redetected)
    assert ran == [True, False, False, False, True, False]
    assert h.tracked and h.track_id == det.track(hand, "bgr8")[0].track_id
