"""Imputation node: head pose + sparse hand observations -> imputed hand trajectories.

Subscribes /hmd/pose (geometry_msgs/PoseStamped) and /hands/observations
(dsposer_msgs/HandObservations), assembles frames at the model's frame rate, keeps a sliding window
of T_w frames and, every T_s frames, runs the MAE ensemble (onnxruntime) and publishes
/hands/imputed (dsposer_msgs/ImputedHandTrajectory: mean, aleatoric and epistemic variance,
observed mask) plus /hands/imputed/markers for RViz / Foxglove. With `catch_up_lag_s` (live)
windows a newer one supersedes at once are left out while it works through a backlog
(inference/catch_up.py), and of the windows that fall due while input that waited in the
readers is handled only the newest is computed (docs/architecture.md, readers are drained).
A lifecycle node: the model is loaded in on_configure; bad input is dropped and reported, never
fatal.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from dsposer_msgs.msg import HandObservations, ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from visualization_msgs.msg import MarkerArray

from dsposer_ros.errors import DsposerError, InvalidInputError
from dsposer_ros.inference.catch_up import CatchUp
from dsposer_ros.inference.frame_sync import (
    Frame,
    FrameAssembler,
    Reset,
    SlidingWindow,
    StreamEvents,
)
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import (
    checked_head_pose,
    hand_observations_to_numpy,
    imputed_trajectory_msg,
    stamp_ns,
)
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.lifecycle import AutostartLifecycleNode
from dsposer_ros.ros.markers import imputed_hand_markers
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer
from dsposer_ros.ros.qos import chain_qos, sensor_qos


class ImputationNode(AutostartLifecycleNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("imputation", **kwargs)
        self.model = declare(
            self, "model", "hand_imputer",
            "Bundled model (models/<name>): hand_imputer (wrist position + 6D rotation) or "
            "hand_imputer_position (wrist position only, e.g. hands from egocentric video).",
        )  # fmt: skip
        self.model_dir = declare(
            self, "model_dir", "", "Folder with hand_imputer.onnx/.json; overrides `model`."
        )
        self.world_frame = declare(self, "world_frame", "world", "Frame of every input and output.")
        self.frame_rate_hz = declare(
            self,
            "frame_rate_hz",
            30.0,
            "Model frame rate; faster head poses are resampled to it (nearest stamp).",
            min_value=1.0,
        )
        self.window = declare(
            self, "window", 0, "Window length T_w in frames (0: the model's).", min_value=0
        )
        self.stride = declare(self, "stride", 20, "Publish every T_s frames.", min_value=1)
        self.min_frames = declare(
            self,
            "min_frames",
            10,
            "Publish partial windows once this many frames exist.",
            min_value=1,
        )
        self.max_hand_latency_s = declare(
            self,
            "max_hand_latency_s",
            1.0,
            "Frames wait for the hand stream to reach their stamp; only while no hand observation "
            "arrives (detection stalled) are frames that waited this long (steady time) unseen.",
            min_value=0.0,
        )
        self.head_queue_depth = declare(
            self, "head_queue_depth", 100,
            "Head poses queued in the reader; live.yaml: 30 (of a burst the newest are kept, the "
            "rest lost in the reader, counted, instead of taken one by one).",
            min_value=1,
        )  # fmt: skip
        self.max_gap_s = declare(
            self,
            "max_gap_s",
            0.5,
            "A longer gap in the head stream resets the window.",
            min_value=0.0,
        )
        self.interpolation_blend = declare(
            self, "interpolation_blend", True,
            "Blend the network's mean with interpolation between observations by their variances "
            "where the model has a fitted blend (inference/interpolation_blend.py); false: the "
            "network alone.",
        )  # fmt: skip
        self.observation_check = declare(
            self, "observation_check", True,
            "Where a hand was seen in two or more runs of frames, check the blend's variances on "
            "every second run hidden (inference/observation_check.py; one more batch row per "
            "window): better on motions unlike the training data; false: the blend as fitted.",
        )  # fmt: skip
        self.head_regressor_blend = declare(
            self, "head_regressor_blend", False,
            "Blend hands not seen in the window with the head-only regressor the model names "
            "(inference/head_regressor_blend.py): better on the Bandai test datasets (90-degree "
            "cone: 24.7 / 10.4 -> 22.7 / 9.2 cm), worse on held-out styles (13.6 -> 14.8 cm); "
            "see the model card.",
        )  # fmt: skip
        self.catch_up_lag_s = declare(
            self, "catch_up_lag_s", 0.0,
            "Live: while working through a backlog (a burst), a due window whose frame is this "
            "much further behind than frames usually are is left out, a newer one follows at "
            "once (inference/catch_up.py; counted as a skip); and windows that fall due while "
            "input waiting in the readers is handled give way to the newest (a node that cannot "
            "keep up sheds windows instead of queueing them); 0: every due window is computed. "
            "Stride 1 only.",
            min_value=0.0,
        )  # fmt: skip
        self.catch_up_max_skip = declare(
            self, "catch_up_max_skip", 10, "Windows left out in a row at most.", min_value=1
        )
        self.threads = declare(self, "threads", 2, "onnxruntime intra-op threads.", min_value=1)
        self.execution_provider = declare(
            self, "execution_provider", "cpu",
            "onnxruntime provider: cpu, cuda, tensorrt, openvino, ...; one this onnxruntime "
            "lacks falls back to the CPU (logged, and on /diagnostics).",
        )  # fmt: skip
        self.head_topic = declare(self, "head_topic", "/hmd/pose", "Head pose input.")
        self.hands_topic = declare(self, "hands_topic", "/hands/observations", "Hands input.")
        self.output_topic = declare(self, "output_topic", "/hands/imputed", "Imputed output.")
        self.imputer: HandTrajectoryImputer | None = None
        self.diagnostics.latency_reference_topic = self.head_topic
        self.exit_code = 0

    # -- lifecycle -------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            path = Path(self.model_dir) if self.model_dir else find_resource(f"models/{self.model}")
            self.imputer = HandTrajectoryImputer.from_directory(
                path, threads=self.threads, provider=self.execution_provider,
                on_note=self._provider_note, head_blend=self.head_regressor_blend,
            )  # fmt: skip
        except DsposerError as err:
            self.diagnostics.error(f"cannot load the imputation model: {err}")
            return TransitionCallbackReturn.FAILURE
        self.diagnostics.clear_error()
        length = self.window or self.imputer.window
        if length > self.imputer.window:
            self.get_logger().warning(
                f"window {length} > the model's {self.imputer.window}; using {self.imputer.window}"
            )
            length = self.imputer.window
        self.assembler = FrameAssembler(
            self.frame_rate_hz, self.max_hand_latency_s, self.max_gap_s, max_pending=8 * length
        )
        # Frames otherwise wait for the hand stream; this only acts when it has stopped.
        self._hands_at_last_tick = -1
        # Steady time the newest frame's window was left out while catching up: if no newer
        # frame has come a model period later (the stream stopped after a burst), a tick computes
        # it, so a frame's window is either superseded or published.
        self._left_out_at: float | None = None
        self._expiry = steady_timer(
            self, max(0.05, self.max_hand_latency_s / 4), self.diagnostics.guard(self._expire)
        )
        self.sliding = SlidingWindow(
            length, self.stride, self.imputer.hand_dimensions, min(self.min_frames, length)
        )
        lag_s = self.catch_up_lag_s
        if lag_s > 0 and self.stride > 1:
            # A window left out at stride T_s > 1 is not superseded at once, but T_s frames later.
            self.get_logger().warning(f"catch_up_lag_s is for stride 1; off at {self.stride}")
            lag_s = 0.0
        self.catch_up = CatchUp(lag_s, self.catch_up_max_skip)
        # Live (catch-up on): a window that falls due while the node handles input that was
        # waiting in its readers is computed once they are empty, the newest due window only
        # (the generator keeps only the newest anyway). Offline every due window is computed.
        self._merge_waiting = lag_s > 0
        self._pending = False  # a due window waits for the readers to be handled
        self._since_published = 0  # frames pushed since the last window went out
        reliable = chain_qos()
        self.trajectory_pub = self.create_lifecycle_publisher(
            ImputedHandTrajectory, self.output_topic, reliable
        )
        self.marker_pub = self.create_lifecycle_publisher(
            MarkerArray, f"{self.output_topic}/markers", chain_qos(depth=5)
        )
        self.inputs = [
            subscribe_input(
                self, PoseStamped, self.head_topic, self._on_head,
                sensor_qos(self.head_queue_depth), self.diagnostics, sensor=True, drain=True,
                after=self._publish_waiting,
            ),
            subscribe_input(
                self, HandObservations, self.hands_topic, self._on_hands, reliable,
                self.diagnostics, drain=self._merge_waiting, after=self._publish_waiting,
            ),
        ]  # fmt: skip
        self.diagnostics.set_value("model", str(path))
        self.diagnostics.set_value("window", length)
        blend = self.imputer.blend
        checked = (self.observation_check and blend is not None
                   and blend.check_prior_runs is not None)
        blend_note = ("none in this model" if blend is None else
                      f"on (strength {blend.strength:.3g}, {blend.interpolant} interpolation"
                      f"{', observation check' if checked else ''})"
                      if self.interpolation_blend else "off")
        self.diagnostics.set_value("interpolation blend", blend_note)
        head_note = "on" if self.imputer.head_blend is not None else "off"
        self.diagnostics.set_value("head-regressor blend", head_note)
        self.get_logger().info(
            f"model {path}: {self.imputer.ensemble_size} members, T_w={length}, "
            f"T_s={self.stride}, {self.imputer.hand_representation}, interpolation blend "
            f"{blend_note}, head-regressor blend {head_note}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.imputer = None
        return TransitionCallbackReturn.SUCCESS

    # -- callbacks -------------------------------------------------------------------------

    def _on_head(self, msg: PoseStamped) -> None:
        if self.imputer is None or not self._frame_ok(msg.header.frame_id):
            return
        self.diagnostics.count("head poses")
        try:
            stamp, position, quat = checked_head_pose(msg)
        except InvalidInputError as err:
            self.diagnostics.drop(err.reason)
            return
        self._handle(self.assembler.add_head(stamp, position, quat))

    def _on_hands(self, msg: HandObservations) -> None:
        if self.imputer is None or not self._frame_ok(msg.header.frame_id):
            return
        visible, hands, problems = hand_observations_to_numpy(msg, self.imputer.hand_dimensions)
        for problem in problems:
            self.diagnostics.drop(problem)
        self.diagnostics.count("hand observations")
        self._handle(self.assembler.add_hands(stamp_ns(msg.header.stamp), visible, hands))

    def _expire(self) -> None:
        # Only after a whole period without a hand observation: if this node was busy (an
        # inference), hands queued meanwhile are handled before the next tick.
        hands = self.diagnostics.counts["hand observations"]
        if self.imputer is not None and hands == self._hands_at_last_tick:
            self._handle(self.assembler.expire())
            self._publish_waiting()
        self._hands_at_last_tick = hands
        left_out = self._left_out_at
        waited = left_out is not None and time.monotonic() - left_out > 1 / self.frame_rate_hz
        if self.imputer is not None and waited:
            self._left_out_at = None
            self.diagnostics.count("windows left out, then published: no newer frame came")
            self._impute_and_publish()

    def _handle(self, events: StreamEvents) -> None:
        for reason in events.drops:
            self.diagnostics.drop(reason)
        for reason in events.skipped:
            self.diagnostics.skip(reason)
        for i, event in enumerate(events.ordered):
            if isinstance(event, Reset):
                self._publish_waiting()  # the last window before the gap
                self.diagnostics.warn("window reset", f"window reset: {event.reason}")
                self.diagnostics.count("resets")
                self.sliding.reset()
                self._since_published = 0
                self._left_out_at = None
                self._report_fill()
                continue
            if self._since_published >= self.sliding.length // 2:
                self._publish_waiting()  # half a window at most between two published ones
            self.sliding.push(event)
            self._since_published += 1
            self._left_out_at = None
            self._report_fill()
            self.diagnostics.count("frames")
            if not self.sliding.due():
                continue
            later = events.ordered[i + 1] if i + 1 < len(events.ordered) else None
            superseded = isinstance(later, Frame)
            if self.catch_up.skip(event.stamp_ns, self.assembler.clock(), superseded):
                self.sliding.restart_stride()
                self.diagnostics.skip("window superseded while catching up")
                self._left_out_at = time.monotonic()
                continue
            if not self._merge_waiting:
                self._impute_and_publish()
                continue
            if self._pending:
                self.sliding.restart_stride()
                self.diagnostics.skip("window superseded by frames that were waiting")
            self._pending = True

    def _publish_waiting(self) -> None:
        """The window that fell due last, once the input waiting in the readers is handled."""
        if self._pending and self.imputer is not None:
            self._pending = False
            self._impute_and_publish()

    def _report_fill(self) -> None:
        self.diagnostics.set_value("window fill", f"{len(self.sliding)}/{self.sliding.length}")

    def _impute_and_publish(self) -> None:
        assert self.imputer is not None
        stamps, head, hands, visible = self.sliding.arrays()
        try:
            result = self.imputer.impute(head, hands, visible, blend=self.interpolation_blend,
                                         check=self.observation_check)
        except DsposerError as err:
            self.diagnostics.drop("inference failed", str(err))
            return
        msg = imputed_trajectory_msg(
            stamps,
            result.mean,
            result.aleatoric,
            result.epistemic,
            result.observed,
            frame_id=self.world_frame,
            representation=self.imputer.hand_representation,
            dimension_names=self.imputer.dimension_names,
            ensemble_size=self.imputer.ensemble_size,
        )
        self.trajectory_pub.publish(msg)
        self._since_published = 0
        # The newest frame's stamp is the head pose the window answers.
        self.diagnostics.published(self.output_topic, int(stamps[-1]))
        if self.marker_pub.get_subscription_count():  # built only for someone listening
            self.marker_pub.publish(
                imputed_hand_markers(msg.header, result.mean, result.total, result.observed)
            )
        self.diagnostics.count("windows published")
        self.diagnostics.set_value(
            "mean total sigma of imputed positions (cm)",
            f"{100 * float(np.sqrt(result.total[..., :3][~result.observed].mean())):.1f}"
            if (~result.observed).any()
            else "-",
        )


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ImputationNode, args))


if __name__ == "__main__":
    main()
