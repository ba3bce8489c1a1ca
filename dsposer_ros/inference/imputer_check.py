"""The imputer's side of the observation check (inference.observation_check): which windows
hide which runs, the network's and interpolation's run ratios there, and the blend's variance
factors. Functions of a HandTrajectoryImputer (inference.imputer), which calls them; the network
run itself stays in impute_batch, where the check's rows ride in the same batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsposer_ros.inference.hand_prior import hand_prior
from dsposer_ros.inference.hand_window import canonical_frame, restore_outputs
from dsposer_ros.inference.interpolation_blend import gap_geometry
from dsposer_ros.inference.observation_check import (
    POS,
    check_visibility,
    run_index,
    run_ratios,
    variance_scales,
)


def check_windows(imp: Any, head: np.ndarray, hands: np.ndarray, visible: np.ndarray
                  ) -> list[tuple]:
    """The observation check's windows, per parity with a run to hide: (rows, check
    visibility, graph inputs, interpolant)."""
    out = []
    for parity in range(imp.blend.check_parities):
        vis_c, hidden = check_visibility(visible, parity)
        rows = np.flatnonzero(hidden.any(axis=(-2, -1)))
        if rows.size:
            h, g, v = head[rows], hands[rows], vis_c[rows]
            prior_c = hand_prior(h, g, v, imp.prior_offsets, imp.canon.forward_axis,
                                 imp.prior_kind)
            out.append((rows, vis_c, imp.model_feed(h, g, v, prior_c)[0],
                        imp.interpolant(h, g, v, prior_c)))
    return out


def window_run_ratios(imp: Any, head: np.ndarray, hands: np.ndarray, visible: np.ndarray,
                      check: tuple) -> tuple[np.ndarray, ...]:
    """A check's run ratios (observation_check.run_ratios), (K, B, 2): every window of the
    batch, those without a hidden run having none."""
    rows, vis_c, _, interp_c, member_mean, member_var = check
    frame = canonical_frame(head[rows], imp.canon.forward_axis, imp.canon.subtract_z)
    mean_c, ale_c, epi_c = restore_outputs(member_mean, member_var, imp.norm, frame)
    v = vis_c[rows]
    parts = run_ratios(
        hands[rows], visible[rows] & ~v, run_index(visible[rows]), gap_geometry(v)[2],
        mean_c, (ale_c + epi_c)[..., POS].mean(-1), interp_c,
        imp.blend.interpolation_variance(v, hands[rows]))
    out = []
    for a in parts:
        full = np.zeros((a.shape[0], *visible.shape[:1], a.shape[-1]), a.dtype)
        full[:, rows] = a
        out.append(full)
    return tuple(out)


def check_scales(imp: Any, head: np.ndarray, hands: np.ndarray, visible: np.ndarray,
                 checks: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """The blend's variance factors (B, 2) from the checks' runs (observation_check)."""
    each = [window_run_ratios(imp, head, hands, visible, c) for c in checks]
    ratio_m, ratio_i, has = (np.concatenate(a) for a in zip(*each, strict=True))
    scale_m, scale_i = variance_scales(ratio_m, ratio_i, has, imp.blend.check_prior_runs,
                                       imp.blend.check_expected_ratio)
    return scale_m, scale_i if imp.blend.check_interpolation else np.ones_like(scale_i)
