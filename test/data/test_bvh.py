"""BVH parsing, forward kinematics and bad-input handling."""

import re

import numpy as np
import pytest

from dsposer_ros.data.bvh import bvh_global_transforms, parse_bvh, read_bvh
from dsposer_ros.data.synthetic import bvh_text, synthetic_motion
from dsposer_ros.errors import DataError

TWO_JOINTS = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT child
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 90 0 0 0 0 0
0 0 0 0 0 0 0 0 90
"""


def test_two_joint_known_answer() -> None:
    m = parse_bvh(TWO_JOINTS, source="two.bvh")
    assert m.names == ("root", "child")
    assert list(m.parents) == [-1, 0]
    assert m.channels[1] == ("Xrotation", "Yrotation", "Zrotation")
    assert m.fps == pytest.approx(25.0)
    pos, rot = bvh_global_transforms(m)
    # frame 0: root at (1, 2, 3) turned 90 deg about z; the child offset (1, 0, 0) -> (0, 1, 0)
    np.testing.assert_allclose(pos[0, 0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(pos[0, 1], [1, 3, 3], atol=1e-12)
    np.testing.assert_allclose(rot[0, 1] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # frame 1: only the child rotates; its own position stays at the offset
    np.testing.assert_allclose(pos[1, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot[1, 1] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("frame_time", "fps"),
    [("0.0333333", 30.0), ("0.008333", 120.0), (".0083333", 120.0), ("0.0166667", 60.0),
     ("0.04", 25.0), ("0.0416667", 24.0), ("0.0337", 1 / 0.0337)],
)  # fmt: skip
def test_frame_rate_from_printed_frame_times(frame_time: str, fps: float) -> None:
    m = parse_bvh(TWO_JOINTS.replace("Frame Time: 0.04", f"Frame Time: {frame_time}"))
    assert m.fps == fps


def test_position_channels_replace_or_add() -> None:
    text = TWO_JOINTS.replace("OFFSET 0 0 0\n  CHANNELS 6", "OFFSET 10 0 0\n  CHANNELS 6", 1)
    m = parse_bvh(text)
    replaced, _ = bvh_global_transforms(m, "replace")
    added, _ = bvh_global_transforms(m, "add")
    np.testing.assert_allclose(replaced[0, 0], [1, 2, 3])
    np.testing.assert_allclose(added[0, 0], [11, 2, 3])


def test_synthetic_rig_round_trip(tmp_path) -> None:
    values = synthetic_motion(frames=12)
    path = tmp_path / "take.bvh"
    path.write_text(bvh_text(values))
    m = read_bvh(path)
    assert m.num_frames == 12 and len(m.names) == 22
    np.testing.assert_allclose(m.motion, values, atol=1e-5)
    pos, _ = bvh_global_transforms(m)
    assert pos.shape == (12, 22, 3)
    head, hips = m.joint("Head"), m.joint("Hips")
    assert np.all(pos[:, head, 1] > pos[:, hips, 1])  # y up in the source


def _bad(text: str, match: str) -> None:
    with pytest.raises(DataError, match=match) as info:
        parse_bvh(text, source="bad_take.bvh")
    assert "bad_take.bvh" in str(info.value)


def test_more_frames_announced_than_rows() -> None:
    _bad(TWO_JOINTS.replace("Frames: 2", "Frames: 5"), "Frames: 5 but the file has 2 rows")


def test_nan_is_reported_with_frame_and_channel() -> None:
    text = TWO_JOINTS.replace("0 0 0 0 0 0 0 0 90", "0 0 0 0 0 0 0 nan 90")
    _bad(text, re.escape("frame 1, channel child.Yrotation"))


def test_truncated_files() -> None:
    _bad(TWO_JOINTS[: TWO_JOINTS.index("MOTION")], "no MOTION section")
    _bad(TWO_JOINTS[:120] + "\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3\n", "not closed")
    short_row = TWO_JOINTS.rstrip("\n")[:-4] + "\n"  # last row loses its last two values
    _bad(short_row, "frame 1 has 7 values, expected 9")
    _bad(TWO_JOINTS.split("Frame Time")[0], "lacks 'Frames:' or 'Frame Time:'")


def test_other_malformed_input() -> None:
    _bad(TWO_JOINTS.replace("Zrotation Xrotation", "Zrotation Wrotation"), "unknown channel")
    _bad(TWO_JOINTS.replace("1 2 3 90", "1 2 x 90"), "non-numeric")
    _bad("hello", "no MOTION")
    _bad("MOTION\nFrames: 0\n", "does not start with HIERARCHY")
    with pytest.raises(DataError, match="no joint named 'Hand_L'"):
        parse_bvh(TWO_JOINTS, source="x.bvh").joint("Hand_L")
    with pytest.raises(DataError, match="cannot read"):
        read_bvh("/nonexistent/take.bvh")
