"""Left/right assignment that stays stable across frames.

The landmark model's handedness score is noisy frame to frame (and wrong for some poses). Each
hand is followed as a track (nearest predicted wrist, constant-velocity prediction, gating); a
track accumulates the log-odds of "right" with exponential forgetting, and changes side only when
that evidence crosses the opposite hysteresis threshold. At most one track per side: if two live
tracks claim the same side, the one with weaker evidence takes the other.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dsposer_ros.errors import DetectionError

SIDES = ("left", "right")  # index 0 = left, 1 = right (project convention)


@dataclass(frozen=True)
class SideAssignment:
    index: int  # index of the detection in this frame's input
    side: str  # 'left' or 'right'
    confidence: float  # sigmoid of the track's accumulated evidence for its side, in [0.5, 1)
    track_id: int

    @property
    def side_index(self) -> int:
        return SIDES.index(self.side)


@dataclass
class _Track:
    track_id: int
    position: np.ndarray
    velocity: np.ndarray
    evidence: float  # log-odds of right
    side: str
    missed: int = 0

    def predicted(self) -> np.ndarray:
        return self.position + self.velocity * (1 + self.missed)


def _logit(p: float, clip: float) -> float:
    p = min(max(p, clip), 1.0 - clip)
    return math.log(p / (1.0 - p))


class HandednessTracker:
    """Stable left/right labels for the hands detected in consecutive frames.

    gate: largest wrist displacement (units of the positions passed: pixels or metres) for a
    detection to continue a track; hysteresis: accumulated log-odds needed to switch a track's
    side; decay: forgetting factor of the evidence per frame; max_missed: frames a track survives
    without a detection; prob_clip: model probabilities are clipped to [clip, 1 - clip].
    """

    def __init__(self, gate: float = 80.0, hysteresis: float = 3.0, decay: float = 0.9,
                 max_missed: int = 5, prob_clip: float = 0.05) -> None:
        if gate <= 0 or hysteresis < 0 or not 0.0 < decay <= 1.0 or max_missed < 0 or \
                not 0.0 < prob_clip < 0.5:
            raise DetectionError("invalid HandednessTracker parameters")
        self.gate = gate
        self.hysteresis = hysteresis
        self.decay = decay
        self.max_missed = max_missed
        self.prob_clip = prob_clip
        self._tracks: list[_Track] = []
        self._next_id = 0

    def reset(self) -> None:
        self._tracks = []

    def update(self, wrists: np.ndarray, right_probabilities: Sequence[float]
               ) -> list[SideAssignment]:
        """One frame: wrists (N, 2 or 3) and the model's P(right) per hand -> assignments."""
        pos = np.asarray(wrists, dtype=np.float64)
        probs = np.asarray(right_probabilities, dtype=np.float64).reshape(-1)
        if pos.size == 0:
            pos = pos.reshape(0, 2)
        if pos.ndim != 2 or len(pos) != len(probs):
            raise DetectionError(f"wrists {pos.shape} and probabilities {probs.shape} disagree")
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(probs))):
            raise DetectionError("wrists / probabilities contain NaN or inf")
        if self._tracks and self._tracks[0].position.shape != pos.shape[1:] and len(pos):
            raise DetectionError("wrist dimension changed between frames; call reset()")

        matches = self._associate(pos)
        matched_tracks = set(matches.values())
        out_tracks: dict[int, _Track] = {}
        for det, ti in matches.items():
            tr = self._tracks[ti]
            new_pos = pos[det]
            tr.velocity = (new_pos - tr.position) / (1 + tr.missed)
            tr.position = new_pos
            tr.missed = 0
            tr.evidence = self.decay * tr.evidence + _logit(probs[det], self.prob_clip)
            if tr.side == "right" and tr.evidence < -self.hysteresis:
                tr.side = "left"
            elif tr.side == "left" and tr.evidence > self.hysteresis:
                tr.side = "right"
            out_tracks[det] = tr
        for ti, tr in enumerate(self._tracks):
            if ti not in matched_tracks:
                tr.missed += 1
        self._tracks = [t for t in self._tracks if t.missed <= self.max_missed]
        for det in range(len(pos)):
            if det in out_tracks:
                continue
            ev = _logit(probs[det], self.prob_clip)
            tr = _Track(self._new_id(), pos[det].copy(), np.zeros(pos.shape[1]), ev,
                        "right" if ev >= 0 else "left")
            self._tracks.append(tr)
            out_tracks[det] = tr
        self._resolve_conflicts(list(out_tracks.values()))
        return [SideAssignment(index=d, side=t.side,
                               confidence=1.0 / (1.0 + math.exp(-abs(t.evidence))),
                               track_id=t.track_id)
                for d, t in sorted(out_tracks.items())]

    def update_detections(self, hands: Sequence[object], use_3d: bool = False
                          ) -> list[SideAssignment]:
        """Convenience for HandDetection objects (wrist = keypoint 0, 2D pixels by default)."""
        key = "keypoints_3d" if use_3d else "keypoints_2d"
        dim = 3 if use_3d else 2
        wr = np.array([getattr(h, key)[0] for h in hands], float).reshape(-1, dim)
        pr = [float(getattr(h, "right_probability")) for h in hands]  # noqa: B009
        return self.update(wr, pr)

    # -------------------------------------------------------------- internals
    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def _associate(self, pos: np.ndarray) -> dict[int, int]:
        """Detection index -> track index, minimising total distance within the gate."""
        if not self._tracks or not len(pos):
            return {}
        pred = np.array([t.predicted() for t in self._tracks])
        dist = np.linalg.norm(pos[:, None, :] - pred[None, :, :], axis=2)
        n_det, n_tr = dist.shape
        best: dict[int, int] = {}
        best_cost = (0, 0.0)
        # tiny problems (<= a few hands): exhaustive search over injective matchings
        for k in range(min(n_det, n_tr), 0, -1):
            for dets in itertools.combinations(range(n_det), k):
                for trs in itertools.permutations(range(n_tr), k):
                    if any(dist[d, t] > self.gate for d, t in zip(dets, trs, strict=True)):
                        continue
                    cost = sum(dist[d, t] for d, t in zip(dets, trs, strict=True))
                    if len(best) < k or cost < best_cost[1]:
                        best = dict(zip(dets, trs, strict=True))
                        best_cost = (k, cost)
            if best:
                break
        return best

    @staticmethod
    def _resolve_conflicts(active: list[_Track]) -> None:
        for side in SIDES:
            same = [t for t in active if t.side == side]
            if len(same) < 2:
                continue
            # strongest evidence for this side keeps it; the others take the other side
            sign = 1.0 if side == "right" else -1.0
            same.sort(key=lambda t: -sign * t.evidence)
            for t in same[1:]:
                t.side = "left" if side == "right" else "right"
