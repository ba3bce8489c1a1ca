"""Lifecycle nodes that bring themselves up (ros2 lifecycle / a lifecycle manager may be absent).

With `autostart` the node configures and activates itself at start; when configuring fails (a
missing or broken model file) it stays alive, reports the error on its log and /diagnostics, and
tries again every `retry_configure_s` seconds, so dropping the file in place brings it up.
"""

from __future__ import annotations

from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.params import declare, steady_timer

PRIMARY_UNCONFIGURED = 1
PRIMARY_INACTIVE = 2


class AutostartLifecycleNode(LifecycleNode):
    def __init__(self, name: str, **kwargs: Any) -> None:
        """kwargs: rclpy Node's (context, parameter_overrides, ...), e.g. for a node in a test."""
        super().__init__(name, **kwargs)
        self.autostart = declare(self, "autostart", True, "Configure and activate at start.")
        self.retry_configure_s = declare(
            self, "retry_configure_s", 5.0, "Retry a failed configure this often (s); 0: never.",
            min_value=0.0,
        )
        self.diagnostics = DiagnosticsReporter(self)
        self.diagnostics.state = lambda: str(self._state_machine.current_state[1])
        self._retry_timer = None
        if self.autostart:
            self._retry_timer = steady_timer(self, 0.01, self._bring_up)

    def _bring_up(self) -> None:
        if self._retry_timer is not None:
            self._retry_timer.cancel()
        state = self._state_machine.current_state[0]
        if state == PRIMARY_UNCONFIGURED:
            self.trigger_configure()
            state = self._state_machine.current_state[0]
        if state == PRIMARY_INACTIVE:
            self.trigger_activate()
            return
        if self.retry_configure_s > 0:
            self._retry_timer = steady_timer(self, self.retry_configure_s, self._bring_up)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.diagnostics.error(f"lifecycle error in state {state.label}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().info("active")
        return super().on_activate(state)

    # -- shared by the model nodes -------------------------------------------------------------

    world_frame = "world"  # the frame every input must be in (nodes declare it as a parameter)

    def _frame_ok(self, frame_id: str) -> bool:
        """An empty frame_id is taken as the world; another one is dropped and counted."""
        if frame_id and frame_id != self.world_frame:
            self.diagnostics.drop("wrong frame_id", f"{frame_id!r}, expected {self.world_frame!r}")
            return False
        return True

    def _provider_note(self, text: str) -> None:
        """An onnxruntime provider fell back to the CPU: say it once, and on /diagnostics."""
        self.get_logger().warning(text)
        self.diagnostics.set_value("execution provider", text)
