"""Other rigs (CMU-style 31 joints at 120 fps, LAFAN-style 22 joints at 30 fps), resampling to
30 fps in canonical_from_bvh, and the unit check that names unit_scale."""

from pathlib import Path

import numpy as np
import pytest
from helpers.bvh_rigs import CMU_RIG, LAFAN_RIG, SPEED_M_S, walk_bvh

from dsposer_ros import skeleton as sk
from dsposer_ros.data.bvh import parse_bvh
from dsposer_ros.data.mapping import (
    canonical_from_bvh,
    load_mapping,
    standing_head_height,
    suggest_unit_scale,
)
from dsposer_ros.errors import DataError

CMU_UNIT_M = 0.0254 / 0.45


def cmu(fps: float, seconds: float = 2.0, unit_m: float = CMU_UNIT_M):
    return parse_bvh(walk_bvh(CMU_RIG, fps, seconds, unit_m), f"cmu_{fps:g}.bvh")


def rig_yaml(tmp_path: Path, name: str, unit_scale: float, up: str = '"+y"') -> Path:
    text = Path(load_mapping(name).path).read_text()
    old = next(ln for ln in text.splitlines() if ln.startswith("unit_scale:"))
    text = text.replace(old, f"unit_scale: {unit_scale}").replace('up_axis: "+y"', f"up_axis: {up}")
    path = tmp_path / f"{name}-{unit_scale}.yaml"
    path.write_text(text)
    return path


def test_cmu_rig_at_120_fps_resampled_to_30() -> None:
    motion = cmu(120.0)
    assert len(motion.names) == 31 and motion.fps == 120.0 and motion.num_frames == 240
    m = load_mapping("cmu")
    full, full_r = canonical_from_bvh(motion, m)
    pos, rot = canonical_from_bvh(motion, m, fps=30)
    assert pos.shape == (60, 22, 3) and rot.shape == (60, 22, 3, 3)
    np.testing.assert_array_equal(pos, full[::4])  # 120 -> 30: every 4th frame exactly
    np.testing.assert_array_equal(rot, full_r[::4])
    # the same walk recorded at 30 fps (up to the file's 6 decimals)
    at30, _ = canonical_from_bvh(cmu(30.0), m)
    np.testing.assert_allclose(pos, at30, atol=1e-5)
    # metres, z up, walking +x, the actor's left is +y
    assert standing_head_height(pos) == pytest.approx(1.49, abs=0.02)
    assert pos[-1, sk.PELVIS, 0] == pytest.approx(SPEED_M_S * 59 / 30, abs=1e-4)
    assert np.all(pos[:, sk.LEFT_SHOULDER, 1] > pos[:, sk.RIGHT_SHOULDER, 1])
    assert np.all(pos[:, sk.LEFT_WRIST, 2] < pos[:, sk.LEFT_SHOULDER, 2])  # arms hang down


def test_non_integer_rate_interpolates_and_keeps_bone_lengths() -> None:
    m = load_mapping("cmu")
    pos, _ = canonical_from_bvh(cmu(25.0), m, fps=30)
    assert len(pos) == 59  # 50 frames span 1.96 s: grid frames 0 .. 58
    truth, _ = canonical_from_bvh(cmu(30.0), m)
    err = np.linalg.norm(pos - truth[:59], axis=-1)
    assert err.max() < 0.01 and err.max() > 1e-4  # interpolation error of 40 ms samples
    elbow = sk.JOINT_INDEX["left_elbow"]
    upper_arm = np.linalg.norm(pos[:, elbow] - pos[:, sk.LEFT_SHOULDER], axis=-1)
    np.testing.assert_allclose(upper_arm, 0.28, atol=1e-5)  # local pose resampled before FK


def test_lafan_rig_at_30_fps() -> None:
    motion = parse_bvh(walk_bvh(LAFAN_RIG, 30.0, 1.0, unit_m=0.01), "lafan.bvh")
    assert len(motion.names) == 22 and motion.fps == 30.0
    pos, _ = canonical_from_bvh(motion, load_mapping("lafan"), fps=30)
    assert pos.shape == (30, 22, 3)
    assert pos[0, sk.PELVIS, 2] == pytest.approx(0.95, abs=1e-4)
    np.testing.assert_allclose(pos[:, sk.HEAD, 2] - pos[:, sk.PELVIS, 2], 0.53, atol=0.02)
    assert np.all(pos[:, sk.LEFT_SHOULDER, 1] > pos[:, sk.RIGHT_SHOULDER, 1])


@pytest.mark.parametrize(
    ("unit_m", "unit_scale", "fix"),
    [
        (0.01, 1.0, "0.01 (centimetres)"),  # a cm file with metres assumed
        (0.0254, 0.01, "0.0254 (inches)"),  # inches read as cm
        (1.0, CMU_UNIT_M, "1 (metres)"),
        (0.001, 0.01, "0.001 (millimetres)"),
        (CMU_UNIT_M, 0.01, "0.0564444 (CMU units"),
    ],
)
def test_wrong_unit_scale_is_refused_with_the_fix(
    tmp_path: Path, unit_m: float, unit_scale: float, fix: str
) -> None:
    yaml = rig_yaml(tmp_path, "cmu", unit_scale)
    motion = parse_bvh(walk_bvh(CMU_RIG, 30.0, 1.0, unit_m), "walk.bvh")
    with pytest.raises(DataError, match="unit_scale") as info:
        canonical_from_bvh(motion, load_mapping(yaml))
    msg = str(info.value)
    pos, _ = canonical_from_bvh(motion, load_mapping(yaml), check_units=False)  # can be skipped
    height = standing_head_height(pos)
    assert height == pytest.approx(1.49 * unit_scale / unit_m, rel=0.02)
    assert f"the standing head is {height:.3g} m above the feet" in msg
    assert f"set unit_scale to {fix}" in msg and str(yaml) in msg and "walk.bvh" in msg


@pytest.mark.parametrize(("unit_m", "unit_scale"), [(0.0254, 0.0254), (1.0, 1.0), (0.01, 0.01)])
def test_right_unit_scale_passes(tmp_path: Path, unit_m: float, unit_scale: float) -> None:
    motion = parse_bvh(walk_bvh(CMU_RIG, 30.0, 1.0, unit_m), "walk.bvh")
    pos, _ = canonical_from_bvh(motion, load_mapping(rig_yaml(tmp_path, "cmu", unit_scale)))
    assert standing_head_height(pos) == pytest.approx(1.49, abs=0.02)


def test_upside_down_rig_names_up_axis(tmp_path: Path) -> None:
    yaml = rig_yaml(tmp_path, "cmu", CMU_UNIT_M, up='"-y"')
    with pytest.raises(DataError, match=r"head is below the pelvis.*up_axis '-y'"):
        canonical_from_bvh(cmu(30.0, 1.0), load_mapping(yaml))


def test_suggested_scale_without_a_common_unit() -> None:
    assert suggest_unit_scale(8.0, 1.0) == (0.188, "no common unit fits")  # 1.5 m at 0.1875
    assert suggest_unit_scale(149.0, 1.0) == (0.01, "centimetres")
