"""Stable left/right assignment over sequences of detections."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.detection.handedness import HandednessTracker
from dsposer_ros.errors import DetectionError


def two_hand_sequence(n: int, rng: np.random.Generator):
    """Left hand drifting around x=200, right hand around x=440 (pixels), with jitter."""
    t = np.arange(n)
    left = np.stack([200 + 30 * np.sin(t / 15), 300 + 20 * np.cos(t / 11)], 1)
    right = np.stack([440 + 30 * np.cos(t / 13), 280 + 25 * np.sin(t / 9)], 1)
    return left + rng.normal(0, 2, left.shape), right + rng.normal(0, 2, right.shape)


def test_noisy_scores_do_not_flip_labels():
    rng = np.random.default_rng(0)
    left, right = two_hand_sequence(200, rng)
    tr = HandednessTracker()
    sides = []
    naive_wrong = 0
    for i in range(200):
        # the model is usually right (0.8) but in 25% of frames it is confidently wrong (0.2)
        wrong = i > 0 and rng.random() < 0.25
        naive_wrong += wrong
        p_left, p_right = (0.8, 0.2) if wrong else (0.2, 0.8)
        order = [0, 1] if rng.random() < 0.5 else [1, 0]  # detection order is arbitrary
        wr = np.array([left[i], right[i]])[order]
        pr = np.array([p_left, p_right])[order]
        out = tr.update(wr, pr)
        by_idx = {a.index: a.side for a in out}
        sides.append([by_idx[order.index(0)], by_idx[order.index(1)]])
    sides = np.array(sides)
    assert (sides[:, 0] == "left").all() and (sides[:, 1] == "right").all()
    # per-frame labels from the score alone would have been wrong this often
    assert naive_wrong > 30


def test_one_hand_with_dropouts_keeps_its_track_and_label():
    rng = np.random.default_rng(1)
    _, right = two_hand_sequence(120, rng)
    tr = HandednessTracker(max_missed=5)
    ids, labels = set(), []
    for i in range(120):
        if i % 10 in (3, 4, 5):  # three missed frames out of ten
            assert tr.update(np.zeros((0, 2)), []) == []
            continue
        p = 0.35 if i % 7 == 6 else 0.7  # occasional wrong-side score (not on the first frame)
        (a,) = tr.update(right[i][None], [p])
        ids.add(a.track_id)
        labels.append(a.side)
    assert ids == {1} and set(labels) == {"right"}


def test_track_born_with_a_wrong_score_corrects_itself():
    tr = HandednessTracker()
    wrist = np.array([[300.0, 200.0]])
    assert tr.update(wrist, [0.35])[0].side == "left"
    sides = [tr.update(wrist + i, [0.7])[0].side for i in range(10)]
    assert sides[-1] == "right" and sides.count("left") <= 4
    assert sides[sides.index("right"):] == ["right"] * (10 - sides.index("right"))


def test_persistent_evidence_does_switch_with_hysteresis():
    tr = HandednessTracker(hysteresis=3.0, decay=0.9)
    wrist = np.array([[300.0, 200.0]])
    assert tr.update(wrist, [0.7])[0].side == "right"
    flipped_at = None
    for i in range(30):
        a = tr.update(wrist + i, [0.1])[0]
        if a.side == "left" and flipped_at is None:
            flipped_at = i
    # not on the first contrary frame, but within a few
    assert flipped_at is not None and 1 <= flipped_at <= 5


def test_two_tracks_never_share_a_side():
    tr = HandednessTracker()
    rng = np.random.default_rng(2)
    for i in range(50):
        # the model says "right" for both hands
        out = tr.update(np.array([[150.0 + i, 300.0], [480.0 - i, 300.0]]),
                        [0.9, float(rng.uniform(0.55, 0.95))])
        assert sorted(a.side for a in out) == ["left", "right"]


def test_far_jump_starts_a_new_track():
    tr = HandednessTracker(gate=80.0)
    a = tr.update(np.array([[100.0, 100.0]]), [0.9])[0]
    b = tr.update(np.array([[500.0, 100.0]]), [0.9])[0]
    assert a.track_id != b.track_id


def test_3d_wrists_and_validation():
    tr = HandednessTracker(gate=0.15)
    out = tr.update(np.array([[0.2, -0.1, 0.4], [-0.2, -0.1, 0.4]]), [0.9, 0.1])
    assert [a.side for a in out] == ["right", "left"]
    with pytest.raises(DetectionError):
        tr.update(np.zeros((2, 3)), [0.5])
    with pytest.raises(DetectionError):
        tr.update(np.array([[np.nan, 0, 0]]), [0.5])
    with pytest.raises(DetectionError):
        HandednessTracker(decay=0.0)
