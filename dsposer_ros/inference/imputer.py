"""Hand trajectory imputation with the exported MAE ensemble (onnxruntime + numpy, no torch).

    imputer = HandTrajectoryImputer.from_directory("models/hand_imputer")
    out = imputer.impute(head, hands, visible)  # head (T, 18), hands (T, 2, D), visible (T, 2)
    out.mean, out.aleatoric, out.epistemic      # (T, 2, D), world frame; total = ale + epi

Windows shorter than the model's T_w are padded at the front by repeating their first frame, with
the padded hands marked invisible; outputs cover only the frames given. Windows longer than T_w
are an error (pass the newest T_w frames). Values of invisible hands are ignored (they may be NaN).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.hand_prior import (
    GAP_FEATURES,
    PRIOR_KINDS,
    hand_prior,
    prior_inputs,
)
from dsposer_ros.inference.hand_window import (
    HAND_DIMENSION_NAMES,
    HEAD_DIM,
    CanonicalFrame,
    CanonicalisationConfig,
    Normalisation,
    hand_dim,
    pad_window,
    prepare_model_inputs,
    restore_outputs,
)
from dsposer_ros.inference.head_regressor_blend import HeadRegressorBlend
from dsposer_ros.inference.imputer_check import check_scales, check_windows, window_run_ratios
from dsposer_ros.inference.interpolation_blend import InterpolationBlend
from dsposer_ros.inference.providers import create_session
from dsposer_ros.inference.variance_calibration import VarianceCalibration, scale_factor

ONNX_NAME = "hand_imputer.onnx"
JSON_NAME = "hand_imputer.json"
FORMAT_MAE = 1  # the paper's MAE: head, hands, visible
FORMAT_RESIDUAL = 2  # residual around a training-free prior: + prior, gap (inference.hand_prior)
POS = slice(0, 3)
SUPPORTED_FORMATS = (FORMAT_MAE, FORMAT_RESIDUAL)


class InputError(ModelError, ValueError):
    """Inputs do not fit the model (shape, dtype, NaN)."""


@dataclass(frozen=True)
class ImputedHands:
    """Imputed hands over one window, world frame (metres for positions).

    mean, aleatoric, epistemic: (T, 2, D) (or (B, T, 2, D) from impute_batch); variances are
    diagonal per dimension (m^2 for positions); total variance = aleatoric + epistemic.
    observed: (T, 2) bool, true where the hand was an input.
    """

    mean: np.ndarray
    aleatoric: np.ndarray
    epistemic: np.ndarray
    observed: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.aleatoric + self.epistemic


def _calibration(meta: dict) -> VarianceCalibration | None:
    spec = meta.get("variance_calibration")
    return None if spec is None else VarianceCalibration.from_dict(spec)


class HandTrajectoryImputer:
    """The M-member uncertainty-aware MAE as one onnxruntime session."""

    def __init__(self, onnx_path: Path, meta: dict, threads: int = 2, provider: str = "cpu",
                 on_note: Callable[[str], None] | None = None, head_blend: bool = False) -> None:
        self.meta = meta
        try:
            self.window = int(meta["window"])
            self.hand_representation = str(meta["hand_representation"])
            self.hand_dimensions = int(meta["hand_dimensions"])
            self.ensemble_size = int(meta["ensemble_size"])
            self.norm = Normalisation.from_dict(meta["normalisation"])
            self.canon = CanonicalisationConfig(**meta["canonicalisation"])
            self.variance_scale = float(meta.get("variance_scale", 1.0))
            # where present, used instead of variance_scale (inference.variance_calibration)
            self.calibration = _calibration(meta)
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{onnx_path.parent / JSON_NAME}: bad metadata ({err})") from err
        self.format_version = meta.get("format_version")
        if self.format_version not in SUPPORTED_FORMATS:
            raise ModelError(f"{onnx_path.parent}: format_version {self.format_version!r}"
                             f", this code reads {SUPPORTED_FORMATS}")
        self.prior_offsets = None
        if self.format_version == FORMAT_RESIDUAL:
            try:
                self.prior_offsets = np.asarray(meta["prior_offsets"], np.float64)
            except (KeyError, TypeError, ValueError) as err:
                raise ModelError(f"{onnx_path.parent}: bad prior_offsets ({err})") from err
            if self.prior_offsets.shape != (2, self.hand_dimensions):
                raise ModelError(f"{onnx_path.parent}: prior_offsets must be (2, "
                                 f"{self.hand_dimensions}), got {self.prior_offsets.shape}")
        self.prior_kind = str(meta.get("prior_kind", "world"))
        if self.prior_kind not in PRIOR_KINDS:
            raise ModelError(f"{onnx_path.parent}: prior_kind must be one of {PRIOR_KINDS}, got "
                             f"{self.prior_kind!r}")
        self.blend = None  # format 2 only: see inference.interpolation_blend
        if meta.get("interpolation_blend") is not None:
            if self.prior_offsets is None:
                raise ModelError(f"{onnx_path.parent}: interpolation_blend needs format "
                                 f"{FORMAT_RESIDUAL} (a residual model with prior_offsets)")
            try:
                self.blend = InterpolationBlend.from_dict(meta["interpolation_blend"])
            except (KeyError, TypeError, ValueError) as err:
                raise ModelError(f"{onnx_path.parent}: bad interpolation_blend ({err})") from err
        # opt-in: better on the Bandai test datasets, worse on held-out styles (model card)
        self.head_blend, self.head_regressor = (None, None)
        if head_blend:
            self.head_blend, self.head_regressor = self._load_head_blend(
                onnx_path.parent, meta.get("head_regressor_blend"), threads, provider, on_note)
        if hand_dim(self.hand_representation) != self.hand_dimensions:
            raise ModelError(f"{onnx_path.parent}: {self.hand_representation} needs "
                             f"{hand_dim(self.hand_representation)} dims, metadata says "
                             f"{self.hand_dimensions}")
        self.dimension_names = HAND_DIMENSION_NAMES[self.hand_representation]
        # no busy-waiting workers: a spinning intra-op thread takes a core from the other nodes
        # between windows (measured in the live graph: see README, "Live latency")
        self.session = create_session(onnx_path, threads, provider, on_note, spinning=False)
        self._check_graph(onnx_path)

    def _load_head_blend(self, model_dir: Path, spec: dict | None, threads: int, provider: str,
                         on_note: Callable[[str], None] | None
                         ) -> tuple[HeadRegressorBlend | None, object | None]:
        """The head-regressor blend and its regressor (a directory named relative to this
        model's); with it, the variance scale fitted for it where the metadata has one."""
        if spec is None:
            raise ModelError(f"{model_dir}: no head_regressor_blend in {JSON_NAME}; fit one with "
                             "dsposer fit-imputer-head-blend --write")
        from dsposer_ros.inference.head_regressor import HeadOnlyRegressor

        try:
            blend = HeadRegressorBlend.from_dict(spec)
            where = (model_dir / str(spec["regressor"])).resolve()
            scale = float(spec.get("variance_scale", self.variance_scale))
            calibration = _calibration(spec)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"{model_dir}: bad head_regressor_blend ({err})") from err
        try:
            regressor = HeadOnlyRegressor.from_directory(where, threads, provider, on_note)
        except ModelError as err:
            raise ModelError(f"{model_dir}: its head_regressor_blend needs the regressor at "
                             f"{spec['regressor']!r} ({err})") from err
        if regressor.window != self.window:
            raise ModelError(f"{where}: regressor window {regressor.window}, imputer "
                             f"{self.window}")
        # the blend moves the means, so the plain model's calibration does not carry over
        self.variance_scale, self.calibration = scale, calibration
        return blend, regressor

    def _check_graph(self, onnx_path: Path) -> None:
        inputs = {i.name: i.shape for i in self.session.get_inputs()}
        outputs = {o.name: o.shape for o in self.session.get_outputs()}
        want_in = {"head": [self.window, HEAD_DIM], "hands": [self.window, 2, self.hand_dimensions],
                   "visible": [self.window, 2]}
        if self.prior_offsets is not None:
            want_in["prior"] = [self.window, 2, self.hand_dimensions]
            want_in["gap"] = [self.window, 2, GAP_FEATURES]
        for name, tail in want_in.items():
            if name not in inputs or list(inputs[name][1:]) != tail:
                raise ModelError(f"{onnx_path}: input {name} is {inputs.get(name)}, metadata "
                                 f"implies [batch, {', '.join(map(str, tail))}]")
        # Output shapes are symbolic in the graph: run one dummy window to check them.
        t, d = self.window, self.hand_dimensions
        feed = {"head": np.zeros((1, t, HEAD_DIM), np.float32),
                "hands": np.zeros((1, t, 2, d), np.float32), "visible": np.ones((1, t, 2), bool)}
        if self.prior_offsets is not None:
            feed.update(prior=np.zeros((1, t, 2, d), np.float32),
                        gap=np.zeros((1, t, 2, GAP_FEATURES), np.float32))
        try:
            outs = self.session.run(None, feed)
        except Exception as err:
            raise ModelError(f"{onnx_path}: dummy inference failed ({err})") from err
        want = (self.ensemble_size, 1, t, 2, d)
        if len(outs) != 2 or any(o.shape != want for o in outs):
            raise ModelError(f"{onnx_path}: outputs {[o.shape for o in outs]}, metadata implies "
                             f"2 x {want}")
        del outputs

    @classmethod
    def from_directory(cls, path: str | Path, threads: int = 2, verify_hash: bool = True,
                       provider: str = "cpu", on_note: Callable[[str], None] | None = None,
                       head_blend: bool = False) -> HandTrajectoryImputer:
        """Load DIR/hand_imputer.onnx + DIR/hand_imputer.json (written by export_imputer);
        head_blend: also the head-regressor blend the JSON names (an error where it has none)."""
        path = Path(path)
        onnx_path, json_path = path / ONNX_NAME, path / JSON_NAME
        for f in (onnx_path, json_path):
            if not f.is_file():
                raise ModelError(f"{path}: missing {f.name} (expected {ONNX_NAME} and {JSON_NAME})")
        try:
            meta = json.loads(json_path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ModelError(f"{json_path}: cannot read metadata ({err})") from err
        if verify_hash and "onnx_sha256" in meta:
            digest = hashlib.sha256(onnx_path.read_bytes()).hexdigest()
            if digest != meta["onnx_sha256"]:
                raise ModelError(f"{onnx_path}: sha256 does not match {json_path.name}; the "
                                 "two files come from different exports")
        return cls(onnx_path, meta, threads, provider, on_note, head_blend)

    # -- inference -------------------------------------------------------------------------

    def _check(self, head: np.ndarray, hands: np.ndarray, visible: np.ndarray, batched: bool
               ) -> None:
        lead = 2 if batched else 1
        if head.ndim != lead + 1 or head.shape[-1] != HEAD_DIM:
            want = "(B, T, 18)" if batched else "(T, 18)"
            raise InputError(f"head must be {want}, got {head.shape}")
        t_shape = head.shape[:lead]
        d = self.hand_dimensions
        if hands.shape != (*t_shape, 2, d):
            raise InputError(f"hands must be {(*t_shape, 2, d)} for {self.hand_representation}, "
                             f"got {hands.shape}")
        if visible.shape != (*t_shape, 2):
            raise InputError(f"visible must be {(*t_shape, 2)}, got {visible.shape}")
        if visible.dtype != np.bool_:
            raise InputError(f"visible must be bool, got {visible.dtype}")
        if not np.isfinite(head).all():
            raise InputError("head contains NaN or inf")
        if not np.isfinite(hands[visible]).all():
            raise InputError("a visible hand contains NaN or inf")
        t = head.shape[lead - 1]
        if t == 0 or t > self.window:
            raise InputError(f"window must have 1..{self.window} frames, got {t}")

    def model_feed(self, head: np.ndarray, hands: np.ndarray, visible: np.ndarray,
                   prior: np.ndarray | None = None
                   ) -> tuple[dict[str, np.ndarray], CanonicalFrame]:
        """World-frame windows (B, T_w, ...) -> the graph's inputs and the canonical frame
        (prior: the world-frame hand prior where the caller has it already)."""
        head_n, hands_n, frame = prepare_model_inputs(head, hands, visible, self.norm, self.canon)
        feed = {"head": head_n, "hands": hands_n, "visible": visible}
        if self.prior_offsets is not None:
            feed["prior"], feed["gap"] = prior_inputs(head, hands, visible, self.prior_offsets,
                                                      self.norm, frame, self.canon.forward_axis,
                                                      prior=prior, kind=self.prior_kind)
        return feed, frame

    def _run(self, feed: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        mean, var = self.session.run(None, feed)
        return mean.astype(np.float64), var.astype(np.float64)

    def impute_batch(self, head: np.ndarray | None, hands: np.ndarray, visible: np.ndarray,
                     head_pose: np.ndarray | None = None, blend: bool = True,
                     head_blend: bool = True, check: bool = True) -> ImputedHands:
        """Batched impute: head (B, T, 18) [or head_pose (B, T, 7)], hands (B, T, 2, D),
        visible (B, T, 2) -> ImputedHands with (B, T, ...) arrays. blend=False leaves out the
        interpolation blend, check=False only its observation check (inference.
        observation_check), head_blend=False the head-regressor blend (where it was loaded)."""
        head = self._head_features(head, head_pose, batched=True)
        hands = np.asarray(hands, np.float64)
        visible = np.asarray(visible)
        self._check(head, hands, visible, batched=True)
        t = head.shape[1]
        if t < self.window:
            padded = [pad_window(h, g, v, self.window) for h, g, v in zip(head, hands, visible,
                                                                        strict=True)]
            head = np.stack([p[0] for p in padded])
            hands = np.stack([p[1] for p in padded])
            vis_in = np.stack([p[2] for p in padded])
        else:
            vis_in = visible
        prior = None
        if blend and self.blend is not None:
            prior = hand_prior(head, hands, vis_in, self.prior_offsets, self.canon.forward_axis,
                               self.prior_kind)
        feed, frame = self.model_feed(head, hands, vis_in, prior)
        checks: list[tuple] = []
        if check and prior is not None and self.blend.check_prior_runs is not None:
            checks = check_windows(self, head, hands, vis_in)
        # one run for all: the check's windows ride in the same batch
        feeds = [feed, *(c[2] for c in checks)]
        member_mean, member_var = self._run(
            {k: np.concatenate([f[k] for f in feeds]) for k in feed} if checks else feed)
        ends = np.cumsum([head.shape[0], *(len(c[0]) for c in checks)])
        checks = [(*c, member_mean[:, a:b], member_var[:, a:b])
                  for c, a, b in zip(checks, ends[:-1], ends[1:], strict=True)]
        member_mean, member_var = member_mean[:, :ends[0]], member_var[:, :ends[0]]
        mean, ale, epi = restore_outputs(member_mean, member_var, self.norm, frame)
        if prior is not None:  # on the raw variances, so the scale below leaves the mean alone
            scales = check_scales(self, head, hands, vis_in, checks) if checks else None
            mean = self.blend.apply(mean, self.interpolant(head, hands, vis_in, prior), vis_in,
                                    ale + epi, hands, scales)
        if head_blend and self.head_blend is not None:
            mean = self.head_blend.apply(mean, self.head_regressor.predict(head), vis_in)
        # the calibration (fitted on validation data, see evaluation.imputation) scales both
        # variance types by one factor per frame and hand, hence also their sum
        factor = scale_factor(self.calibration or self.variance_scale, ale + epi)
        ale, epi = ale * factor, epi * factor
        n_pad = self.window - t
        return ImputedHands(mean=mean[:, n_pad:], aleatoric=ale[:, n_pad:],
                            epistemic=epi[:, n_pad:], observed=visible.astype(bool).copy())

    def interpolant(self, head: np.ndarray, hands: np.ndarray, visible: np.ndarray,
                     prior: np.ndarray) -> np.ndarray:
        """What the blend weighs the model against (InterpolationBlend.interpolant)."""
        if self.blend.interpolant == self.prior_kind:
            return prior
        return hand_prior(head, hands, visible, self.prior_offsets, self.canon.forward_axis,
                          self.blend.interpolant)

    def check_ratios(self, head: np.ndarray, hands: np.ndarray, visible: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The observation check's ratios of every hidden run of these whole world-frame
        windows (B, T_w, ...), the model's and interpolation's (flat arrays): what
        evaluation.blend_fit averages on validation for check_expected_ratio."""
        if self.blend is None:
            raise ModelError("this model has no interpolation blend to check")
        head = self._head_features(head, None, batched=True)
        hands, visible = np.asarray(hands, np.float64), np.asarray(visible)
        checks = check_windows(self, head, hands, visible)
        if not checks:
            return np.zeros(0), np.zeros(0)
        out_m, out_i = [], []
        for c in checks:
            ratio_m, ratio_i, has = window_run_ratios(self, head, hands, visible,
                                                      (*c, *self._run(c[2])))
            out_m.append(ratio_m[has])
            out_i.append(ratio_i[has])
        return np.concatenate(out_m), np.concatenate(out_i)

    def impute(self, head: np.ndarray | None, hands: np.ndarray, visible: np.ndarray,
               head_pose: np.ndarray | None = None, blend: bool = True,
               head_blend: bool = True, check: bool = True) -> ImputedHands:
        """Impute both hands over one window (world frame in, world frame out).

        head: (T, 18) head features [6D rot, 6D rot velocity, position m, velocity m/frame] as
        dsposer_ros.signals.tracking builds them; or None and head_pose: (T, 7) headset position
        (m) + quaternion xyzw per frame (what /hmd/pose carries), from which the features are
        built (the first frame then has zero velocity). Give exactly one of the two.
        hands: (T, 2, D) hand vectors in the world frame (values of invisible frames ignored);
        visible: (T, 2) bool. T <= window. blend: the interpolation blend where the model has one
        (inference.interpolation_blend), check: its observation check where it has one
        (inference.observation_check); head_blend: the head-regressor blend where it was
        loaded (inference.head_regressor_blend). Returns ImputedHands with (T, 2, D) arrays.
        """
        hands, visible = np.asarray(hands), np.asarray(visible)
        if hands.ndim != 3 or visible.ndim != 2:
            raise InputError(f"impute takes hands (T, 2, D), visible (T, 2); got {hands.shape}, "
                             f"{visible.shape} (use impute_batch for batches)")
        head_b = None if head is None else np.asarray(head)[None]
        pose_b = None if head_pose is None else np.asarray(head_pose)[None]
        out = self.impute_batch(head_b, hands[None], visible[None], pose_b, blend, head_blend,
                                check)
        return ImputedHands(out.mean[0], out.aleatoric[0], out.epistemic[0], out.observed[0])

    @staticmethod
    def _head_features(head: np.ndarray | None, head_pose: np.ndarray | None, batched: bool
                       ) -> np.ndarray:
        if (head is None) == (head_pose is None):
            raise InputError("give exactly one of head (features) and head_pose")
        if head is not None:
            return np.asarray(head, np.float64)
        from dsposer_ros.signals.tracking import head_signal_from_poses

        pose = np.asarray(head_pose, np.float64)
        if pose.ndim != (3 if batched else 2) or pose.shape[-1] != 7:
            raise InputError(f"head_pose must be (..., T, 7) position + quaternion xyzw, got "
                             f"{pose.shape}")
        if not np.isfinite(pose).all():
            raise InputError("head_pose contains NaN or inf")
        return np.stack([head_signal_from_poses(p[:, :3], p[:, 3:]) for p in pose])
