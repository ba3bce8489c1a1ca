"""Body generator node: head poses + imputed hand trajectories -> a full body for every head pose.

Subscribes /hmd/pose (geometry_msgs/PoseStamped, any rate) and /hands/imputed
(dsposer_msgs/ImputedHandTrajectory); for each window generates the bodies of its frames with the
generator behind `load_body_generator` (regression or diffusion, onnxruntime) and publishes a
dsposer_msgs/BodyPose on /body/pose for every head pose the window covers, stamped with that head
pose's stamp, plus a MarkerArray skeleton on /body/markers and the REP 155 style TF tree on /tf
(dsposer_ros/ros/body_messages.py). Streaming and carrying between model frames:
dsposer_ros/inference/body_stream.py. A lifecycle node: the model is loaded in on_configure; bad
input is dropped and reported, never fatal.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from dsposer_msgs.msg import BodyPose, ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from dsposer_ros.errors import DsposerError, InvalidInputError
from dsposer_ros.inference.body_generator import (
    default_offsets,
    generator_options,
    load_with_options,
)
from dsposer_ros.inference.body_stream import Body, BodyEvents, BodyStream, HeadPose, ImputedWindow
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.metering import LatencyWindow, format_percentiles
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.body_messages import body_markers, body_pose_msg, body_transforms
from dsposer_ros.ros.conversions import checked_head_pose, imputed_trajectory_to_numpy, to_stamp
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.lifecycle import AutostartLifecycleNode
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer
from dsposer_ros.ros.qos import chain_qos, sensor_qos
from dsposer_ros.signals.one_euro import OneEuroFilter

STATS_WINDOW_S = 30.0


class BodyGeneratorNode(AutostartLifecycleNode):
    def __init__(self) -> None:
        super().__init__("body_generator")
        self.model = declare(
            self, "model", "body_generator",
            "Bundled model (models/<name>): body_generator (discrete diffusion) or "
            "body_regressor (deterministic regression baseline).",
        )  # fmt: skip
        self.model_dir = declare(
            self, "model_dir", "", "Folder with body_generator.json (+ ONNX); overrides `model`."
        )
        self.num_samples = declare(
            self, "num_samples", 0, "Samples averaged per window (0: the model's default).",
            min_value=0,
        )  # fmt: skip
        self.steps = declare(
            self, "steps", 0, "Diffusion sampling steps (0: the model's default).", min_value=0
        )
        self.guidance = declare(
            self, "guidance", "",
            "Uncertainty guidance: mean, sample, dropout or embedding (empty: the model's).",
        )  # fmt: skip
        self.uncertainty = declare(
            self, "uncertainty", "",
            "Variance guiding it: aleatoric, epistemic or total (empty: the model's).",
        )  # fmt: skip
        self.seed = declare(self, "seed", 0, "Seed of the generator's sampling.", min_value=0)
        self.threads = declare(self, "threads", 1, "onnxruntime intra-op threads.", min_value=1)
        self.world_frame = declare(self, "world_frame", "world", "Frame of every input and output.")
        self.body_id = declare(
            self,
            "body_id",
            "wearer",
            "Body id (BodyPose.body_id; TF frames body_<id>, <joint>_<id>).",
        )
        self.frame_rate_hz = declare(
            self, "frame_rate_hz", 30.0, "The models' frame rate (the imputer's frames).",
            min_value=1.0,
        )  # fmt: skip
        self.execution_provider = declare(
            self, "execution_provider", "cpu",
            "onnxruntime provider: cpu, cuda, tensorrt, openvino, ...; one this onnxruntime "
            "lacks falls back to the CPU (logged, and on /diagnostics).",
        )  # fmt: skip
        self.carry_ahead = declare(
            self, "carry_ahead", 0.5,
            "Answer head poses up to this many model periods past a window's newest frame from "
            "it, at once (0.5: the nearest model frame; live: 0.75, head poses between model "
            "frames get the newest body carried with the head instead of waiting a period).",
            min_value=0.0, max_value=1.0,
        )  # fmt: skip
        self.max_body_rate_hz = declare(
            self, "max_body_rate_hz", 0.0,
            "At most this many bodies a second; a head pose in the same 1/rate slot of time as "
            "the last body gets none (counted as a skip): a 250 Hz - 1 kHz head stream then "
            "costs what this rate costs (live.yaml: 150). 0: a body for every head pose.",
            min_value=0.0,
        )  # fmt: skip
        self.revise_frames = declare(
            self, "revise_frames", 0,
            "Diffusion: of the frames a window shares with the previous one, give the newest this "
            "many new codes too (0: all keep theirs, the default: revising measured worse, see "
            "the body generator's model card).",
            min_value=0, max_value=39,
        )  # fmt: skip
        self.chain_context = declare(
            self, "chain_context", True,
            "Generate each window given the codes of the previous one (the frames they share "
            "keep theirs); false: every window afresh (live.yaml: false, more accurate at "
            "stride 1; README, live latency).",
        )  # fmt: skip
        self.coupled_sampling = declare(
            self, "coupled_sampling", False,
            "Diffusion: each sample draws its codes at a fixed quantile of their distributions "
            "instead of at fresh random numbers, so windows generated afresh agree where their "
            "distributions do (less flicker live; README, live latency).",
        )  # fmt: skip
        self.decode_expected = declare(
            self, "decode_expected", False,
            "Diffusion: publish the decoding of the expected codes under the denoiser's "
            "distributions instead of the mean of the samples' bodies (no sampling flicker); "
            "the samples still give position_std (README, live latency).",
        )  # fmt: skip
        self.refine = declare(
            self, "refine", False,
            "Diffusion: correct the generated body with the body refiner from the head and the "
            "imputed hands (its model card; needs body_refiner.onnx beside the denoiser).",
        )  # fmt: skip
        self.blend_frames = declare(
            self, "blend_frames", 5,
            "Fade the disagreement of a new window with the body already published at its border "
            "into this many frames (0: off).",
            min_value=0,
        )  # fmt: skip
        self.smoothing_min_cutoff_hz = declare(
            self, "smoothing_min_cutoff_hz", 0.0,
            "One Euro smoothing of the published joints relative to the head (0: off; live.yaml: "
            "1.0): cut-off at rest in Hz. Takes out sample-to-sample flicker, adds some lag.",
            min_value=0.0,
        )  # fmt: skip
        self.smoothing_beta = declare(
            self, "smoothing_beta", 2.0,
            "One Euro speed coefficient (s/m): the cut-off rises by beta x joint speed.",
            min_value=0.0,
        )  # fmt: skip
        self.smoothing_derivative_cutoff_hz = declare(
            self, "smoothing_derivative_cutoff_hz", 5.0,
            "One Euro cut-off of the speed estimate (Hz).", min_value=0.1,
        )  # fmt: skip
        self.catch_up_lag_s = declare(
            self, "catch_up_lag_s", 0.0,
            "Live (live.yaml: 0.25): head poses that arrived in a burst this many seconds later "
            "than head poses usually do get no body, nor is a window ending at one generated "
            "(counted as skips; inference/body_catch_up.py); 0: every head pose a window covers "
            "gets one.",
            min_value=0.0,
        )  # fmt: skip
        self.head_queue_depth = declare(
            self, "head_queue_depth", 1000,
            "Head poses queued in the reader while a window is generated: deep (a replay's head "
            "stream runs ahead of the windows, and a window needs its frames' head poses; a "
            "burst's late ones cost little: catch_up_lag_s).",
            min_value=1,
        )  # fmt: skip
        self.history_s = declare(
            self, "history_s", 5.0, "Head poses kept for windows still to come (s).", min_value=0.5
        )
        self.max_head_wait_s = declare(
            self, "max_head_wait_s", 1.0,
            "A window waits for its head poses; only if none arrive for this long (steady time) "
            "is it dropped.",
            min_value=0.0,
        )  # fmt: skip
        self.max_pending_windows = declare(
            self, "max_pending_windows", 8, "Windows waiting for head poses at most (a burst).",
            min_value=1,
        )  # fmt: skip
        self.window_queue_depth = declare(
            self, "window_queue_depth", 50,
            "Imputed windows queued while one is generated; 1 (live.yaml): only the newest "
            "waits, so a busy moment costs a window, not latency (live windows overlap: the "
            "newest answers the frames of those it replaced).",
            min_value=1,
        )  # fmt: skip
        self.publish_tf = declare(self, "publish_tf", True, "Publish the body's frames on /tf.")
        self.head_topic = declare(self, "head_topic", "/hmd/pose", "Head pose input.")
        self.imputed_topic = declare(self, "imputed_topic", "/hands/imputed", "Imputed hands in.")
        self.output_topic = declare(self, "output_topic", "/body/pose", "BodyPose output.")
        self.markers_topic = declare(self, "markers_topic", "/body/markers", "Skeleton markers.")
        self.stream: BodyStream | None = None
        self.diagnostics.latency_reference_topic = self.head_topic
        self.exit_code = 0

    # -- lifecycle -------------------------------------------------------------------------

    def _options(self) -> dict[str, Any]:
        options = generator_options({
            "num_samples": self.num_samples, "steps": self.steps, "guidance": self.guidance,
            "uncertainty": self.uncertainty, "revise_frames": self.revise_frames,
            "coupled_sampling": self.coupled_sampling, "decode_expected": self.decode_expected,
            "refine": self.refine,
        })  # fmt: skip
        if self.execution_provider.strip().lower() != "cpu":
            options["provider"] = self.execution_provider
            options["on_note"] = self._provider_note
        return options

    def _smoothing(self) -> OneEuroFilter | None:
        if self.smoothing_min_cutoff_hz <= 0:
            return None
        return OneEuroFilter(self.smoothing_min_cutoff_hz, self.smoothing_beta,
                             self.smoothing_derivative_cutoff_hz)  # fmt: skip

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        path = Path(self.model_dir) if self.model_dir else None
        try:
            path = path or find_resource(f"models/{self.model}")
            generator, ignored = load_with_options(path, self.threads, self._options())
            offsets = default_offsets(generator.meta)
        except DsposerError as err:
            self.diagnostics.error(f"cannot load the body generator model: {err}")
            self.diagnostics.set_value("model", f"not loaded: {path or self.model}")
            return TransitionCallbackReturn.FAILURE
        self.diagnostics.clear_error()
        if ignored:
            self.diagnostics.warn(
                "options", f"the {generator.kind} model takes no {', '.join(ignored)}: ignored"
            )
        self.stream = BodyStream(
            generator, offsets, self.frame_rate_hz, self.blend_frames, self.history_s,
            self.max_pending_windows, self.max_head_wait_s, np.random.default_rng(self.seed),
            carry_ahead=self.carry_ahead, smoothing=self._smoothing(),
            chain_context=self.chain_context, catch_up_lag_s=self.catch_up_lag_s,
            max_body_rate_hz=self.max_body_rate_hz,
        )  # fmt: skip
        self._generation = LatencyWindow(STATS_WINDOW_S)
        self.body_pub = self.create_lifecycle_publisher(BodyPose, self.output_topic, chain_qos())
        self.marker_pub = self.create_lifecycle_publisher(
            MarkerArray, self.markers_topic, chain_qos(depth=5)
        )
        self.tf_pub = None
        if self.publish_tf:
            tf_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
            self.tf_pub = self.create_lifecycle_publisher(TFMessage, "/tf", tf_qos)
        self.inputs = [
            subscribe_input(
                self, PoseStamped, self.head_topic, self._on_head,
                sensor_qos(self.head_queue_depth),
                self.diagnostics, sensor=True, drain=True,
            ),
            subscribe_input(
                self, ImputedHandTrajectory, self.imputed_topic, self._on_window,
                chain_qos(self.window_queue_depth), self.diagnostics,
                lost_reason="superseded by a newer window" if self.window_queue_depth == 1
                else None,
            ),
        ]  # fmt: skip
        self._expiry = steady_timer(self, 0.25, self.diagnostics.guard(self._expire))
        self.diagnostics.set_value("model", f"{path} ({generator.kind}, T_w={generator.window})")
        shown = {k: v for k, v in self._options().items() if k != "on_note"}
        self.get_logger().info(
            f"model {path}: {generator.kind}, T_w={generator.window}, options {shown}"
            f"{f' (ignored: {ignored})' if ignored else ''}, blend_frames={self.blend_frames}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stream = None
        return TransitionCallbackReturn.SUCCESS

    # -- callbacks -------------------------------------------------------------------------

    def _on_head(self, msg: PoseStamped) -> None:
        if self.stream is None or not self._frame_ok(msg.header.frame_id):
            return
        self.diagnostics.count("head poses")
        try:
            stamp, position, quat = checked_head_pose(msg)
        except InvalidInputError as err:
            self.diagnostics.drop(err.reason)
            return
        received = self.inputs[0].received_ns  # the head input's
        self._handle(self.stream.add_head(HeadPose(stamp, position, quat), received))

    def _on_window(self, msg: ImputedHandTrajectory) -> None:
        if self.stream is None or not self._frame_ok(msg.header.frame_id):
            return
        self.diagnostics.count("windows")
        try:
            arrays = imputed_trajectory_to_numpy(msg)
        except ValueError:
            self.diagnostics.drop("malformed window (array sizes)")
            return
        hands = ImputedHands(
            arrays["mean"], arrays["aleatoric"], arrays["epistemic"], arrays["observed"]
        )
        self._handle(self.stream.add_window(ImputedWindow(arrays["stamps_ns"], hands)))

    def _expire(self) -> None:
        if self.stream is not None:
            self._handle(self.stream.expire())

    def _handle(self, events: BodyEvents) -> None:
        assert self.stream is not None
        for reason in events.drops:
            self.diagnostics.drop(reason)
        for reason in events.skips:
            self.diagnostics.skip(reason)
        for reason in events.resets:
            self.diagnostics.warn("reset", f"reset: {reason}")
            self.diagnostics.count("resets")
        now = time.monotonic()
        for seconds in events.generation_s:
            self._generation.add(now, seconds)
            self.diagnostics.count("windows generated")
        for body in events.bodies:
            self._publish(body)
        if events.generation_s:
            self._report()

    def _publish(self, body: Body) -> None:
        header = Header(stamp=to_stamp(body.stamp_ns), frame_id=self.world_frame)
        msg = body_pose_msg(
            header, self.body_id, body.joints_m, body.rotations, body.position_std_m,
            body.num_samples,
        )  # fmt: skip
        self.body_pub.publish(msg)
        self.diagnostics.published(self.output_topic, body.stamp_ns)
        self.diagnostics.count("bodies published")
        # Markers and transforms only for someone listening: building them costs as much as
        # the body itself, on cores the models share.
        if self.marker_pub.get_subscription_count():
            self.marker_pub.publish(body_markers(header, self.body_id, body.joints_m))
        if self.tf_pub is not None and self.tf_pub.get_subscription_count():
            self.tf_pub.publish(
                body_transforms(header, self.body_id, body.joints_m, body.rotations)
            )

    def _report(self) -> None:
        assert self.stream is not None
        now = time.monotonic()
        self.diagnostics.set_value(
            "generation latency (ms)", format_percentiles(self._generation.percentiles(now))
        )
        for name, jumps in (("border", self.stream.border_jumps_m),
                            ("inside", self.stream.inside_jumps_m)):  # fmt: skip
            if jumps:
                j = 100 * np.asarray(jumps)
                self.diagnostics.set_value(
                    f"{name} jump (cm) p50 / p95 / max",
                    f"{np.median(j):.2f} / {np.percentile(j, 95):.2f} / {j.max():.2f}",
                )


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(BodyGeneratorNode, args))


if __name__ == "__main__":
    main()
