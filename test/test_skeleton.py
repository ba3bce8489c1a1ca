"""Tests of the canonical skeleton definition."""

import numpy as np
import pytest

from dsposer_ros import skeleton as sk


def test_sizes_and_known_indices() -> None:
    assert sk.NUM_JOINTS == 22
    assert len(sk.PARENTS) == 22
    assert len(set(sk.JOINT_NAMES)) == 22
    assert sk.JOINT_NAMES[sk.HEAD] == "head"
    assert sk.JOINT_NAMES[sk.LEFT_WRIST] == "left_wrist"
    assert sk.JOINT_NAMES[sk.RIGHT_WRIST] == "right_wrist"
    assert sk.WRISTS == (20, 21)
    assert sk.HEAD == 15


def test_parents_form_a_tree_rooted_at_pelvis() -> None:
    parents = sk.parents_array()
    assert parents[0] == -1
    assert np.all(parents[1:] >= 0)
    assert np.all(parents[1:] < np.arange(1, 22)), "a parent must precede its child"


def test_chains_follow_the_body() -> None:
    def chain(name: str) -> list[str]:
        i, out = sk.joint_index(name), []
        while i >= 0:
            out.append(sk.JOINT_NAMES[i])
            i = sk.PARENTS[i]
        return out

    assert chain("left_wrist") == [
        "left_wrist", "left_elbow", "left_shoulder", "left_collar",
        "upper_chest", "chest", "spine", "pelvis",
    ]  # fmt: skip
    assert chain("head") == ["head", "neck", "upper_chest", "chest", "spine", "pelvis"]
    assert chain("right_foot") == ["right_foot", "right_ankle", "right_knee", "right_hip", "pelvis"]


def test_mirror_and_groups() -> None:
    assert sk.mirror_index(sk.LEFT_WRIST) == sk.RIGHT_WRIST
    assert sk.mirror_index(sk.HEAD) == sk.HEAD
    assert set(sk.LOWER_BODY) | set(sk.UPPER_BODY) | {sk.PELVIS} == set(range(22))
    assert sk.children(sk.JOINT_INDEX["upper_chest"]) == (12, 13, 14)


def test_unknown_name_lists_valid_ones() -> None:
    with pytest.raises(KeyError, match="left_wrist"):
        sk.joint_index("Hand_L")
