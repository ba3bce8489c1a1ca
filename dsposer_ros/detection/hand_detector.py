"""Hand keypoints from images: palm detection + hand landmarks (MediaPipe models, onnxruntime).

Pipeline (re-implemented from MediaPipe's published graph parameters):
1. palm detector (192x192, letterboxed, RGB in [0, 1]) -> 2016 SSD anchors -> boxes + 7 palm
   keypoints, sigmoid scores, weighted NMS;
2. each palm -> a rotated square ROI (wrist -> middle-finger MCP points "up" in the crop, centre
   shifted 0.5 box towards the fingers, side 2.6x the box);
3. landmark model on the 224x224 crop -> 21 image keypoints, hand presence, handedness and 21
   metric keypoints (metres, origin near the hand's centre, axes of the crop rotated back to the
   image's: x right, y down, z away from the camera, like the camera optical frame);
4. tracking: the next frame's ROI comes from this frame's keypoints, and the palm detector runs
   only when no hand is tracked or every ``redetect_interval`` frames.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from dsposer_ros.detection.image import to_rgb8
from dsposer_ros.detection.model_files import LANDMARK_ONNX, PALM_ONNX, default_model_dir
from dsposer_ros.detection.palm import PALM_SIZE as _PALM_SIZE
from dsposer_ros.detection.palm import box_iou, palm_anchors, weighted_nms
from dsposer_ros.errors import DetectionError

NUM_KEYPOINTS = 21
WRIST, INDEX_MCP, MIDDLE_MCP, RING_MCP, LITTLE_MCP = 0, 5, 9, 13, 17

_LM_SIZE = 224


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds and behaviour of HandKeypointDetector (defaults = MediaPipe's)."""

    max_hands: int = 2
    min_detection_score: float = 0.5  # palm detector score to start a hand
    min_presence: float = 0.5  # landmark model's hand-presence score to keep/track a hand
    nms_iou: float = 0.3
    redetect_interval: int = 10  # tracking: run the palm detector at least every N frames
    idle_detect_interval: int = 1  # tracking, no hand tracked: palm detector every N-th frame
    max_image_side: int = 2560  # larger images are downscaled once before anything else
    duplicate_iou: float = 0.5  # tracked hands whose keypoint boxes overlap more are merged
    max_tile_aspect: float = 1.8  # longer images: palm detection on overlapping square tiles
    num_threads: int = 2
    # onnxruntime worker threads busy-wait between ops when True: a little faster on idle
    # dedicated cores, slower (and costly to other processes) on shared ones
    allow_spinning: bool = False

    def __post_init__(self) -> None:
        if self.max_hands < 1:
            raise DetectionError(f"max_hands must be >= 1, got {self.max_hands}")
        for name in ("min_detection_score", "min_presence", "nms_iou", "duplicate_iou"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise DetectionError(f"{name} must be in [0, 1], got {v}")
        if self.redetect_interval < 1 or self.idle_detect_interval < 1 or \
                self.max_image_side < 64 or self.num_threads < 1 \
                or self.max_tile_aspect < 1.0:
            raise DetectionError("redetect_interval and num_threads must be >= 1, "
                                 "max_image_side >= 64, max_tile_aspect >= 1")


@dataclass(frozen=True)
class HandRoi:
    """Rotated square in image pixels: centre (x, y), side, rotation (rad; 0 = fingers up)."""

    cx: float
    cy: float
    size: float
    angle: float

    def crop_to_image(self, out_size: int) -> np.ndarray:
        """2x3 affine map from crop pixels (0..out_size) to image pixels."""
        s = self.size / out_size
        c, sn = math.cos(self.angle), math.sin(self.angle)
        a = np.array([[c * s, -sn * s], [sn * s, c * s]])
        t = np.array([self.cx, self.cy]) - a @ np.array([out_size / 2.0, out_size / 2.0])
        return np.hstack([a, t[:, None]])

    def corners(self) -> np.ndarray:
        m = self.crop_to_image(1)
        pts = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
        return pts @ m.T


@dataclass(frozen=True)
class HandDetection:
    """One hand in one image.

    keypoints_2d: (21, 2) pixels in the caller's image (x right, y down), MediaPipe order.
    keypoints_3d: (21, 3) metres, model origin (approx. hand centre), camera-aligned axes
        (x right, y down, z away from the camera). Relative shape only: the translation to the
        camera comes from dsposer_ros.detection.lift.
    right_probability: the model's probability that this is a right hand (unmirrored image).
    handedness / handedness_score: 'left' or 'right' and the probability of that label (>= 0.5).
    confidence: hand-presence score of the landmark model, in [0, 1].
    detection_score: palm-detector score when this hand was (re)detected this frame, else None.
    """

    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    right_probability: float
    confidence: float
    detection_score: float | None
    roi: HandRoi
    tracked: bool = False
    track_id: int = -1

    @property
    def handedness(self) -> str:
        return "right" if self.right_probability >= 0.5 else "left"

    @property
    def handedness_score(self) -> float:
        return max(self.right_probability, 1.0 - self.right_probability)

    def bbox(self) -> tuple[float, float, float, float]:
        """Axis-aligned box (x0, y0, x1, y1) of the 2D keypoints."""
        lo = self.keypoints_2d.min(axis=0)
        hi = self.keypoints_2d.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class HandKeypointDetector:
    """Palm detection + 21-keypoint hand landmarks with metric 3D, onnxruntime, CPU."""

    def __init__(self, palm_model: Path, landmark_model: Path,
                 config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        palm_model, landmark_model = Path(palm_model), Path(landmark_model)
        for p in (palm_model, landmark_model):
            if not p.is_file():
                raise DetectionError(
                    f"hand model file {p} is missing; run scripts/fetch_hand_model.py "
                    f"(or set $DSPOSER_HAND_MODEL_DIR)")
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = self.config.num_threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.add_session_config_entry("session.intra_op.allow_spinning",
                                    "1" if self.config.allow_spinning else "0")
        try:
            self._palm = ort.InferenceSession(str(palm_model), so,
                                              providers=["CPUExecutionProvider"])
            self._lm = ort.InferenceSession(str(landmark_model), so,
                                            providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise DetectionError(f"cannot load hand models {palm_model}, {landmark_model}: "
                                 f"{exc}") from exc
        self._palm_in = self._palm.get_inputs()[0].name
        self._lm_in = self._lm.get_inputs()[0].name
        self._lm_out = ["Identity", "Identity_1", "Identity_2", "Identity_3"]
        if sorted(o.name for o in self._lm.get_outputs()) != self._lm_out or \
                self._palm.get_inputs()[0].shape != [1, _PALM_SIZE, _PALM_SIZE, 3]:
            raise DetectionError("hand model files do not have the expected inputs/outputs")
        self._anchors = palm_anchors()
        self._tracks: list[HandDetection] = []
        self._frames_since_detection = 0
        self._next_id = 0
        self.last_redetected = False  # track(): whether the palm detector ran on the last frame
        self._idle_frames = 0

    @classmethod
    def from_path(cls, model_dir: Path | str, config: DetectorConfig | None = None
                  ) -> HandKeypointDetector:
        d = Path(model_dir)
        return cls(d / PALM_ONNX, d / LANDMARK_ONNX, config)

    @classmethod
    def from_default(cls, config: DetectorConfig | None = None) -> HandKeypointDetector:
        """Models from $DSPOSER_HAND_MODEL_DIR or <venv>/share/dsposer_ros/models/hand_landmarks."""
        return cls.from_path(default_model_dir(), config)

    # ------------------------------------------------------------------ public API
    def detect(self, image: np.ndarray, encoding: str = "rgb8",
               search_regions: Sequence[object] | None = None) -> list[HandDetection]:
        """Stateless: palm detection + landmarks on one image. Hands sorted by confidence.

        search_regions: optional boxes (x0, y0, x1, y1 tuples or objects with those attributes,
        e.g. visibility.ImageRoi from a predicted hand) where the palm detector also runs at a
        higher resolution than the whole-image pass (guided search for small / far hands).
        """
        rgb, scale = self._prepare(image, encoding)
        regions = self._regions(search_regions, scale, rgb.shape[:2])
        hands = self._detect_rgb(rgb, regions)
        return [self._rescale(h, scale) for h in hands]

    def track(self, image: np.ndarray, encoding: str = "rgb8",
              search_regions: Sequence[object] | None = None) -> list[HandDetection]:
        """Video mode: reuse last frame's ROIs; run the palm detector when no hand is tracked
        (every ``idle_detect_interval``-th such frame), every ``redetect_interval`` frames while
        fewer than max_hands are tracked, and on any frame given ``search_regions`` (searched as
        in detect) while fewer than max_hands are tracked."""
        rgb, scale = self._prepare(image, encoding)
        regions = self._regions(search_regions, scale, rgb.shape[:2])
        cfg = self.config
        tracked: list[HandDetection] = []
        for prev in self._tracks:
            h = self._landmarks(rgb, prev.roi, None)
            if h is not None:
                tracked.append(replace(h, tracked=True, track_id=prev.track_id))
        tracked = self._dedupe(tracked)
        self._frames_since_detection += 1
        due = self._frames_since_detection >= cfg.redetect_interval
        if tracked:
            self._idle_frames = 0
        else:
            self._idle_frames += 1
        idle_due = (self._idle_frames - 1) % cfg.idle_detect_interval == 0
        room = len(tracked) < cfg.max_hands
        self.last_redetected = (not tracked and idle_due) or (bool(tracked) and due and room) \
            or (bool(regions) and room)
        if self.last_redetected:
            self._frames_since_detection = 0
            for h in self._detect_rgb(rgb, regions):
                if len(tracked) >= cfg.max_hands:
                    break
                if any(self._overlap(h, t) > cfg.duplicate_iou for t in tracked):
                    continue
                tracked.append(replace(h, track_id=self._new_id()))
        tracked.sort(key=lambda h: -h.confidence)
        self._tracks = tracked
        return [self._rescale(h, scale) for h in tracked]

    def reset(self) -> None:
        """Forget the tracked hands (e.g. after a seek in a bag)."""
        self._tracks = []
        self._frames_since_detection = 0
        self._idle_frames = 0

    # ------------------------------------------------------------------ internals
    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def _prepare(self, image: np.ndarray, encoding: str) -> tuple[np.ndarray, float]:
        rgb = to_rgb8(image, encoding)
        h, w = rgb.shape[:2]
        if h < 2 or w < 2:
            raise DetectionError(f"image too small for hand detection: {w}x{h}")
        scale = 1.0
        long_side = max(h, w)
        if long_side > self.config.max_image_side:
            scale = self.config.max_image_side / long_side
            rgb = cv2.resize(rgb, (max(1, round(w * scale)), max(1, round(h * scale))),
                             interpolation=cv2.INTER_AREA)
        return rgb, scale

    @staticmethod
    def _rescale(h: HandDetection, scale: float) -> HandDetection:
        if scale == 1.0:
            return h
        r = h.roi
        return replace(h, keypoints_2d=h.keypoints_2d / scale,
                       roi=HandRoi(r.cx / scale, r.cy / scale, r.size / scale, r.angle))

    @staticmethod
    def _regions(regions: Sequence[object] | None, scale: float, shape: tuple[int, ...]
                 ) -> list[tuple[int, int, int, int]]:
        """Caller's boxes -> square pixel regions of the (possibly downscaled) working image."""
        out: list[tuple[int, int, int, int]] = []
        h, w = shape[:2]
        for r in regions or []:
            try:
                box = (np.array([r.x0, r.y0, r.x1, r.y1], float) if hasattr(r, "x0")
                       else np.asarray(r, dtype=float).reshape(4))
            except (TypeError, ValueError) as exc:
                raise DetectionError(f"search region {r!r} is not (x0, y0, x1, y1)") from exc
            if not np.all(np.isfinite(box)) or box[2] <= box[0] or box[3] <= box[1]:
                raise DetectionError(f"search region {r!r} is empty or not finite")
            box = box * scale
            side = int(min(max(box[2] - box[0], box[3] - box[1], 64.0), w, h))
            cx, cy = 0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])
            x0 = int(min(max(cx - side / 2, 0), w - side))
            y0 = int(min(max(cy - side / 2, 0), h - side))
            out.append((x0, y0, x0 + side, y0 + side))
        return out

    def _detect_rgb(self, rgb: np.ndarray,
                    regions: list[tuple[int, int, int, int]] | None = None
                    ) -> list[HandDetection]:
        hands = []
        for roi, score in self._palms(rgb, regions or []):
            h = self._landmarks(rgb, roi, score)
            if h is not None:
                hands.append(h)
        hands = self._dedupe(sorted(hands, key=lambda h: -h.confidence))
        return hands[: self.config.max_hands]

    def _palm_tiles(self, h: int, w: int) -> list[tuple[int, int, int, int]]:
        """Regions (x0, y0, x1, y1) for the palm detector: the whole image, or for an image
        more elongated than ``max_tile_aspect`` overlapping squares along its long side."""
        long_side, short_side = max(h, w), min(h, w)
        if long_side <= self.config.max_tile_aspect * short_side:
            return [(0, 0, w, h)]
        n = math.ceil((long_side - short_side) / (0.75 * short_side)) + 1
        starts = np.linspace(0, long_side - short_side, n).round().astype(int)
        if w >= h:
            return [(int(x), 0, int(x) + short_side, h) for x in starts]
        return [(0, int(y), w, int(y) + short_side) for y in starts]

    def _palms(self, rgb: np.ndarray, regions: list[tuple[int, int, int, int]]
               ) -> list[tuple[HandRoi, float]]:
        boxes, kps, scores = [], [], []
        for x0, y0, x1, y1 in [*self._palm_tiles(*rgb.shape[:2]), *regions]:
            b, k, sc = self._palm_candidates(rgb[y0:y1, x0:x1])
            boxes.append(b + np.array([x0, y0, x0, y0]))
            kps.append(k + np.array([x0, y0]))
            scores.append(sc)
        all_scores = np.concatenate(scores)
        if not len(all_scores):
            return []
        out = []
        for box, kp, score in weighted_nms(np.concatenate(boxes), np.concatenate(kps),
                                            all_scores, self.config.nms_iou,
                                            4 * self.config.max_hands):
            side = float(max(box[2] - box[0], box[3] - box[1]))
            if not np.isfinite(side) or side <= 1.0:
                continue
            up = kp[MIDDLE_PALM] - kp[WRIST_PALM]
            angle = math.atan2(up[0], -up[1])
            centre = 0.5 * (box[:2] + box[2:])
            # shift 0.5 box side towards the fingers, then enlarge 2.6x (MediaPipe hand ROI)
            centre = centre + 0.5 * side * np.array([math.sin(angle), -math.cos(angle)])
            out.append((HandRoi(float(centre[0]), float(centre[1]), 2.6 * side, angle), score))
        return out

    def _palm_candidates(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Palm boxes (N, 4) and keypoints (N, 7, 2) in pixels of ``rgb``, with scores (N,)."""
        h, w = rgb.shape[:2]
        s = _PALM_SIZE / max(h, w)
        nw, nh = max(1, round(w * s)), max(1, round(h * s))
        resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA if s < 1
                             else cv2.INTER_LINEAR)
        pad_x, pad_y = (_PALM_SIZE - nw) // 2, (_PALM_SIZE - nh) // 2
        canvas = np.zeros((_PALM_SIZE, _PALM_SIZE, 3), np.float32)
        canvas[pad_y:pad_y + nh, pad_x:pad_x + nw] = resized.astype(np.float32) / 255.0
        raw_boxes, raw_scores = self._palm.run(["Identity", "Identity_1"],
                                               {self._palm_in: canvas[None]})
        logits = np.clip(raw_scores[0, :, 0], -100.0, 100.0)
        scores = 1.0 / (1.0 + np.exp(-logits))
        keep = scores >= self.config.min_detection_score
        raw = raw_boxes[0, keep] / _PALM_SIZE
        anc = self._anchors[keep]
        cx, cy = raw[:, 0] + anc[:, 0], raw[:, 1] + anc[:, 1]
        bw, bh = raw[:, 2], raw[:, 3]
        boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1)
        kps = raw[:, 4:18].reshape(-1, 7, 2) + anc[:, None, :]
        # letterboxed 192x192 (normalised) -> pixels of rgb
        px = _PALM_SIZE / s
        boxes = boxes * px - np.array([pad_x, pad_y, pad_x, pad_y]) / s
        kps = kps * px - np.array([pad_x, pad_y]) / s
        return boxes.astype(np.float64), kps.astype(np.float64), scores[keep].astype(np.float64)

    def _landmarks(self, rgb: np.ndarray, roi: HandRoi, det_score: float | None
                   ) -> HandDetection | None:
        m = roi.crop_to_image(_LM_SIZE)
        if not np.all(np.isfinite(m)) or roi.size < 4.0:
            return None
        inv = cv2.invertAffineTransform(m)
        crop = cv2.warpAffine(rgb, inv, (_LM_SIZE, _LM_SIZE), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        x = (crop.astype(np.float32) * (1.0 / 255.0))[None]
        lm, presence, right, world = self._lm.run(self._lm_out, {self._lm_in: x})
        presence = float(presence.reshape(-1)[0])
        if not np.isfinite(presence) or presence < self.config.min_presence:
            return None
        lm = lm.reshape(NUM_KEYPOINTS, 3).astype(np.float64)
        kp2d = lm[:, :2] @ m[:, :2].T + m[:, 2]
        world = world.reshape(NUM_KEYPOINTS, 3).astype(np.float64)
        c, sn = math.cos(roi.angle), math.sin(roi.angle)
        rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
        kp3d = world @ rot.T
        if not (np.all(np.isfinite(kp2d)) and np.all(np.isfinite(kp3d))):
            return None
        next_roi = _roi_from_keypoints(kp2d)
        return HandDetection(keypoints_2d=kp2d, keypoints_3d=kp3d,
                             right_probability=float(right.reshape(-1)[0]),
                             confidence=presence, detection_score=det_score,
                             roi=next_roi)

    @staticmethod
    def _overlap(a: HandDetection, b: HandDetection) -> float:
        return float(box_iou(np.array(a.bbox()), np.array([b.bbox()]))[0])

    def _dedupe(self, hands: list[HandDetection]) -> list[HandDetection]:
        kept: list[HandDetection] = []
        for h in hands:  # callers pass hands in priority order
            if all(self._overlap(h, k) <= self.config.duplicate_iou for k in kept):
                kept.append(h)
        return kept


WRIST_PALM, MIDDLE_PALM = 0, 2  # palm-detector keypoints used for the ROI rotation
_ROI_SUBSET = [0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18]


def _roi_from_keypoints(kp2d: np.ndarray) -> HandRoi:
    """Next frame's ROI from 21 image keypoints (MediaPipe's landmarks-to-ROI parameters)."""
    wrist = kp2d[WRIST]
    top = 0.5 * (0.5 * (kp2d[INDEX_MCP] + kp2d[RING_MCP]) + kp2d[MIDDLE_MCP])
    up = top - wrist
    angle = math.atan2(up[0], -up[1])
    c, sn = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -sn], [sn, c]])
    pts = kp2d[_ROI_SUBSET] @ rot  # coordinates in the ROI's axes
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre_local = 0.5 * (lo + hi)
    w, h = hi - lo
    centre = rot @ centre_local
    side = float(max(w, h))
    centre = centre + rot @ np.array([0.0, -0.1 * h])
    return HandRoi(float(centre[0]), float(centre[1]), 2.0 * side, angle)


def draw(image_bgr: np.ndarray, hands: list[HandDetection]) -> np.ndarray:
    """Debug overlay (BGR in, BGR out): keypoints, ROI and label of each hand."""
    out = image_bgr.copy()
    for h in hands:
        cv2.polylines(out, [h.roi.corners().astype(np.int32)], True, (255, 128, 0), 1)
        for p in h.keypoints_2d:
            cv2.circle(out, (round(p[0]), round(p[1])), 3, (0, 255, 0), -1)
        x0, y0, _, _ = h.bbox()
        cv2.putText(out, f"{h.handedness} {h.confidence:.2f}", (round(x0), max(12, round(y0))),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1)
    return out


__all__ = ["DetectorConfig", "HandDetection", "HandKeypointDetector", "HandRoi", "draw"]
