"""MarkerArrays that RViz and Foxglove draw natively."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

HAND_NAMES = ("left", "right")
OBSERVED = ColorRGBA(r=0.1, g=0.8, b=0.2, a=0.9)
IMPUTED = ColorRGBA(r=1.0, g=0.55, b=0.0, a=0.6)
TRAIL = ColorRGBA(r=0.3, g=0.6, b=1.0, a=0.8)
MIN_DIAMETER_M = 0.02


def imputed_hand_markers(
    header: Header, mean: np.ndarray, total_variance: np.ndarray, observed: np.ndarray
) -> MarkerArray:
    """Newest frame of each hand as a sphere 2 sigma across (green seen, orange imputed), plus
    the window's mean trajectory as a line strip."""
    markers = MarkerArray()
    for h, name in enumerate(HAND_NAMES):
        sphere = Marker(header=header, ns=f"imputed_{name}_hand", id=0, type=Marker.SPHERE)
        sphere.action = Marker.ADD
        sphere.pose.position = Point(**dict(zip("xyz", map(float, mean[-1, h, :3]), strict=True)))
        sphere.pose.orientation.w = 1.0
        sigma = np.sqrt(np.maximum(total_variance[-1, h, :3], 0.0))
        for axis, s in zip("xyz", sigma, strict=True):
            setattr(sphere.scale, axis, max(float(2 * s), MIN_DIAMETER_M))
        sphere.color = OBSERVED if observed[-1, h] else IMPUTED
        trail = Marker(header=header, ns=f"imputed_{name}_hand_trail", id=0, type=Marker.LINE_STRIP)
        trail.action = Marker.ADD
        trail.pose.orientation.w = 1.0
        trail.scale.x = 0.005
        trail.color = TRAIL
        trail.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in mean[:, h, :3]]
        markers.markers += [sphere, trail]
    return markers
