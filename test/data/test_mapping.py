"""Mapping files and the conversion to the canonical skeleton in REP 103."""

import numpy as np
import pytest

from dsposer_ros import skeleton as sk
from dsposer_ros.data.bvh import parse_bvh
from dsposer_ros.data.mapping import canonical_from_bvh, load_mapping
from dsposer_ros.data.synthetic import bvh_text, synthetic_motion
from dsposer_ros.errors import DataError


def test_bandai_mapping_loads() -> None:
    m = load_mapping("bandai")
    assert m.unit_scale == pytest.approx(0.01)
    assert m.source_for("head") == "Head" == m.head
    assert m.source_for("upper_chest") is None and "upper_chest" in m.derived
    np.testing.assert_allclose(m.to_rep103 @ [0, 0, 1], [1, 0, 0])
    assert len(m.digest) == 64


def test_synthetic_take_in_rep103() -> None:
    motion = parse_bvh(bvh_text(synthetic_motion(frames=30, speed_cm=4.0)), "synthetic.bvh")
    pos, rot = canonical_from_bvh(motion, load_mapping())
    assert pos.shape == (30, 22, 3) and rot.shape == (30, 22, 3, 3)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    # metres, z up: pelvis at 0.95 m, head above pelvis; walking along +z in BVH is +x here
    assert pos[0, sk.PELVIS, 2] == pytest.approx(0.95, abs=0.02)
    assert np.all(pos[:, sk.HEAD, 2] > pos[:, sk.PELVIS, 2] + 0.4)
    np.testing.assert_allclose(pos[-1, sk.PELVIS, 0] - pos[0, sk.PELVIS, 0], 29 * 0.04, atol=1e-6)
    # the actor's left (BVH +x) is +y
    assert np.all(pos[:, sk.LEFT_SHOULDER, 1] > pos[:, sk.RIGHT_SHOULDER, 1])
    # derived upper_chest: a fifth of the way from chest to neck
    expect = 0.8 * pos[:, sk.JOINT_INDEX["chest"]] + 0.2 * pos[:, sk.JOINT_INDEX["neck"]]
    np.testing.assert_allclose(pos[:, sk.JOINT_INDEX["upper_chest"]], expect, atol=1e-12)


def test_bone_length_normalisation(tmp_path) -> None:
    text = open(load_mapping().path).read()
    path = tmp_path / "rig.yaml"
    path.write_text(text.replace("bone_lengths_m: {}", "bone_lengths_m: {LowerArm_L: 0.5}"))
    motion = parse_bvh(bvh_text(synthetic_motion(frames=5)), "synthetic.bvh")
    pos, _ = canonical_from_bvh(motion, load_mapping(path))
    elbow = sk.JOINT_INDEX["left_elbow"]
    upper_arm = np.linalg.norm(pos[:, elbow] - pos[:, sk.LEFT_SHOULDER], axis=-1)
    np.testing.assert_allclose(upper_arm, 0.5, atol=1e-9)
    pos0, _ = canonical_from_bvh(motion, load_mapping())
    np.testing.assert_allclose(
        np.linalg.norm(pos0[:, elbow] - pos0[:, sk.LEFT_SHOULDER], axis=-1), 0.28
    )


def test_unknown_joint_in_mapping_names_file_and_joint(tmp_path) -> None:
    text = open(load_mapping().path).read().replace("Hand_L: left_wrist", "Hand_Left: left_wrist")
    text = text.replace("left_wrist: Hand_L", "left_wrist: Hand_Left")
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    motion = parse_bvh(bvh_text(synthetic_motion(frames=3)), "my_take.bvh")
    with pytest.raises(DataError, match=r"my_take\.bvh: joints \['Hand_Left'\]"):
        canonical_from_bvh(motion, load_mapping(path))


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("Hips: pelvis", "Hips: hips", "unknown canonical joints"),
        ("Neck: neck", "Neck: head", "mapped twice"),
        ("  Toes_R: right_foot\n", "", "not mapped or derived"),
        ("head: Head", "head: Neck", "head: 'Neck' is not mapped to 'head'"),
        ('up_axis: "+y"', 'up_axis: "+z"', "malformed"),
    ],
)
def test_invalid_mapping_files(tmp_path, old: str, new: str, match: str) -> None:
    text = open(load_mapping().path).read()
    assert old in text
    path = tmp_path / "rig.yaml"
    path.write_text(text.replace(old, new))
    with pytest.raises(DataError, match=match):
        load_mapping(path)
