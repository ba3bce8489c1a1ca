"""Field-of-view visibility."""

import numpy as np
import pytest

from dsposer_ros.geometry import axis_rotation
from dsposer_ros.signals import visibility as vis

HEAD = np.array([0.0, 0.0, 1.6])


def hands(*offsets: tuple[float, float, float]) -> np.ndarray:
    return HEAD + np.asarray(offsets, dtype=np.float64)


def test_cone_default_is_45_deg_half_angle() -> None:
    v = vis.hands_visible(HEAD, np.eye(3), hands((1, 0.9, 0), (1, 1.1, 0)))
    assert v.tolist() == [True, False]  # 42.0 deg in, 47.7 deg out
    v = vis.hands_visible(HEAD, np.eye(3), hands((-1, 0, 0), (1, 0, -0.95)))
    assert v.tolist() == [False, True]
    wide = vis.FovConfig(cone_deg=120.0)
    assert vis.hands_visible(HEAD, np.eye(3), hands((1, 1.1, 0), (1, 1.8, 0)), wide).tolist() == [
        True,
        False,
    ]


def test_cone_follows_the_headset_rotation() -> None:
    yaw90 = axis_rotation("z", np.pi / 2)  # looking along +y
    v = vis.hands_visible(HEAD, yaw90, hands((1, 0, 0), (0, 1, 0)))
    assert v.tolist() == [False, True]
    # batched: (T, ...) leading shape
    t = 7
    v = vis.hands_visible(np.tile(HEAD, (t, 1)), np.tile(np.eye(3), (t, 1, 1)), np.tile(
        hands((1, 0, 0), (0, 1, 0)), (t, 1, 1)))  # fmt: skip
    assert v.shape == (t, 2) and v[:, 0].all() and not v[:, 1].any()


def test_rectangular_angles_and_pitch() -> None:
    rect = vis.FovConfig(cone_deg=None, rect=vis.RectFov(horizontal_deg=90, vertical_deg=60))
    v = vis.hands_visible(HEAD, np.eye(3), hands((1, 0.9, 0), (1, 0, 0.6)), rect)
    assert v.tolist() == [True, False]  # 31 deg up is outside +-30
    low = hands((1, 0, -0.5), (1, 0, 0.1))  # 26.6 deg down, 5.7 deg up
    narrow = vis.RectFov(horizontal_deg=90, vertical_deg=40)
    assert narrow.contains(low - HEAD).tolist() == [False, True]
    pitched = vis.RectFov(horizontal_deg=90, vertical_deg=40, pitch_down_deg=30)
    assert pitched.contains(low - HEAD).tolist() == [True, False]


def test_pinhole_intrinsics() -> None:
    k = np.array([[100.0, 0, 100], [0, 100, 50], [0, 0, 1]])
    cam = vis.RectFov.from_intrinsics(k, width=200, height=100)
    pts = np.array(
        [(1, 0.9, 0), (1, -0.99, 0), (1, 0, 0.6), (1, 0, -0.45), (-1, 0, 0), (1, 1.1, 0)]
    )
    # u = 100 * -y/x + 100, v = 100 * -z/x + 50
    assert cam.contains(pts).tolist() == [True, True, False, True, False, False]
    with pytest.raises(ValueError):
        vis.RectFov(fx=100.0).contains(pts)


def test_counts() -> None:
    v = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=bool)
    np.testing.assert_allclose(vis.visibility_counts(v), [0.25, 0.5, 0.25])
