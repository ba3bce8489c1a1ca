"""One egocentric camera frame -> both hands' world poses (what the video mode of the node runs).

detect/track 2D + metric local 3D keypoints -> stable left/right -> lift to the camera by the
translation that minimises the reprojection error -> world frame through the camera's pose.
No rclpy: the node passes numpy images, intrinsics and the camera pose.

Guided search (optional, DSPoser Sec. 3.1: the imputed trajectory tells where to look):
GuidedSearch keeps the newest imputed hand trajectory; for an image stamp it predicts each wrist
(the nearest imputed frame, its variance inflated by ``hand_speed`` x the prediction's age) and
projects it into the image (visibility.project_hand_roi). EgocentricHandPipeline.process then
(a) skips the palm detector on a frame where no hand was found in the previous frame and every
hand is confidently predicted outside the image (but searches the whole frame at least every
``full_search_interval`` frames), and (b) if ``search_regions`` is on, adds the predicted
box of a hand that is predicted in view but not found in the previous frame as a search region
(the palm detector then runs on that frame, on the whole image and at a higher resolution in the
box).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dsposer_ros.detection.hand_detector import HandDetection, HandKeypointDetector
from dsposer_ros.detection.handedness import HandednessTracker
from dsposer_ros.detection.lift import CameraIntrinsics, LiftedHand, lift_hand
from dsposer_ros.detection.visibility import ImageRoi, project_hand_roi
from dsposer_ros.errors import DetectionError


@dataclass(frozen=True)
class ObservedHand:
    side: int  # 0 left, 1 right
    confidence: float  # hand presence x side confidence, in [0, 1]
    lifted: LiftedHand
    detection: HandDetection


@dataclass(frozen=True)
class SearchPlan:
    """What a guide says about one frame: predicted boxes per side (None: predicted outside the
    image, or no usable prediction) and whether both hands are confidently outside the image."""

    regions: tuple[ImageRoi | None, ImageRoi | None] = (None, None)
    all_out_of_view: bool = False
    predicted: tuple[bool, bool] = (False, False)  # a fresh prediction exists for that side


@dataclass
class GuidedSearch:
    """Predicted hand positions (from /hands/imputed) -> a SearchPlan per image."""

    n_sigma: float = 3.0
    max_age_s: float = 0.5
    hand_speed: float = 1.0  # m/s: variance added per second of prediction age, squared
    hand_radius: float = 0.1  # metres around the wrist that the box must cover
    search_regions: bool = False  # True: also search predicted boxes (costs palm searches)
    _stamps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    _mean: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    _var: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))

    def __post_init__(self) -> None:
        if not (self.n_sigma > 0 and self.max_age_s >= 0 and self.hand_speed >= 0
                and self.hand_radius >= 0):
            raise DetectionError("guided search: n_sigma > 0, max_age_s, hand_speed, "
                                 "hand_radius >= 0")

    def update(self, stamps_ns: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> None:
        """A new imputed trajectory: (T,) stamps, (T, 2, D) mean and total variance; the first
        three of the D dimensions are the wrist position (metres, world frame)."""
        stamps = np.asarray(stamps_ns, np.int64).reshape(-1)
        mu, var = np.asarray(mean, float), np.asarray(variance, float)
        if mu.ndim != 3 or mu.shape[:2] != (len(stamps), 2) or mu.shape[2] < 3 or \
                var.shape != mu.shape:
            raise DetectionError(f"imputed trajectory: stamps {stamps.shape}, mean {mu.shape}, "
                                 f"variance {var.shape} do not match (T, 2, D >= 3)")
        if not (np.isfinite(mu[..., :3]).all() and np.isfinite(var[..., :3]).all()) or \
                (var[..., :3] < 0).any():
            raise DetectionError("imputed trajectory: non-finite mean or negative variance")
        self._stamps, self._mean, self._var = stamps, mu[..., :3].copy(), var[..., :3].copy()

    def reset(self) -> None:
        self._stamps = np.zeros(0, np.int64)

    def predict(self, stamp_ns: int) -> list[tuple[np.ndarray, np.ndarray] | None]:
        """Per side: (mean (3,), covariance (3, 3)) at ``stamp_ns``, or None (no fresh data)."""
        if not len(self._stamps):
            return [None, None]
        i = int(np.argmin(np.abs(self._stamps - stamp_ns)))
        age = abs(int(stamp_ns) - int(self._stamps[i])) * 1e-9
        if age > self.max_age_s:
            return [None, None]
        grow = (self.hand_speed * age) ** 2
        return [(self._mean[i, h], np.diag(self._var[i, h] + grow)) for h in (0, 1)]

    def plan(self, stamp_ns: int, intrinsics: CameraIntrinsics, t_world_optical: np.ndarray,
             image_size: tuple[int, int]) -> SearchPlan:
        """image_size: (width, height)."""
        rois: list[ImageRoi | None] = []
        fresh: list[bool] = []
        for pred in self.predict(stamp_ns):
            fresh.append(pred is not None)
            rois.append(None if pred is None else project_hand_roi(
                pred[0], pred[1], intrinsics.k, t_world_optical, image_size, self.n_sigma,
                self.hand_radius))  # fmt: skip
        out_of_view = all(fresh) and all(r is None for r in rois)
        if not self.search_regions:
            return SearchPlan((None, None), out_of_view, (fresh[0], fresh[1]))
        return SearchPlan((rois[0], rois[1]), out_of_view, (fresh[0], fresh[1]))


class EgocentricHandPipeline:
    def __init__(
        self,
        detector: HandKeypointDetector,
        min_confidence: float = 0.5,
        max_reprojection_px: float = 25.0,
        tracking: bool = True,
        full_search_interval: int = 10,
    ) -> None:
        if full_search_interval < 1:
            raise DetectionError(f"full_search_interval must be >= 1, got {full_search_interval}")
        self.detector = detector
        self.tracker = HandednessTracker()
        self.min_confidence = min_confidence
        self.max_reprojection_px = max_reprojection_px
        self.tracking = tracking
        self.full_search_interval = full_search_interval
        self.skipped = False  # process(): whether the last frame skipped the detector (guided)
        self._last_sides: set[int] = set()
        self._since_search = 0

    def reset(self) -> None:
        self.detector.reset()
        self.tracker.reset()
        self._last_sides = set()
        self._since_search = 0

    def process(
        self,
        image: np.ndarray,
        encoding: str,
        intrinsics: CameraIntrinsics,
        t_world_optical: np.ndarray,
        guide: SearchPlan | None = None,
    ) -> tuple[list[ObservedHand], list[str]]:
        """-> at most one hand per side, and the reasons any detection was rejected.

        guide: optional SearchPlan of this frame (GuidedSearch.plan), see the module docstring.
        """
        self.skipped = False
        regions: list[ImageRoi] = []
        if guide is not None:
            self._since_search += 1
            if guide.all_out_of_view and not self._last_sides and \
                    self._since_search < self.full_search_interval:
                self.skipped = True
                self.tracker.update_detections([])
                return [], []
            regions = [r for side, r in enumerate(guide.regions)
                       if r is not None and side not in self._last_sides]
        find = self.detector.track if self.tracking else self.detector.detect
        detections = find(image, encoding, search_regions=regions or None)
        if not self.tracking or self.detector.last_redetected:
            self._since_search = 0
        assignments = self.tracker.update_detections(detections)
        best: dict[int, ObservedHand] = {}
        rejected: list[str] = []
        for a in assignments:
            det = detections[a.index]
            confidence = float(det.confidence)
            if confidence < self.min_confidence:
                rejected.append("hand below min_confidence")
                continue
            try:
                lifted = lift_hand(det.keypoints_2d, det.keypoints_3d, intrinsics,
                                   t_world_optical, a.side)  # fmt: skip
            except DetectionError as err:
                rejected.append(f"3D lift failed: {err}")
                continue
            if not np.isfinite(lifted.wrist_position).all() or (
                lifted.reprojection_rms_px > self.max_reprojection_px
            ):
                rejected.append("3D lift does not reproject onto the keypoints")
                continue
            if lifted.translation[2] <= 0:
                rejected.append("3D lift puts the hand behind the camera")
                continue
            hand = ObservedHand(a.side_index, confidence, lifted, det)
            if a.side_index not in best or best[a.side_index].confidence < confidence:
                best[a.side_index] = hand
        self._last_sides = set(best)
        return [best[s] for s in sorted(best)], rejected
