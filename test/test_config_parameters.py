"""Every parameter a config file sets is one its node declares: rclpy ignores the others
silently, so a misspelt or renamed key would leave the node on its default without a word."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
NODES = REPO_ROOT / "dsposer_ros" / "nodes"
# Modules that declare parameters on a node they are given (the hand detection's video mode).
HELPERS = {"hand_detection": ["video_hands"]}
DECLARED = re.compile(r"declare\(\s*(?:self|node)\s*,\s*\"([^\"]+)\"")


def declared(node: str) -> set[str]:
    sources = [(NODES / f"{m}.py").read_text() for m in [node, *HELPERS.get(node, [])]]
    if "AutostartLifecycleNode" in sources[0]:  # its base class declares autostart and more
        sources.append((REPO_ROOT / "dsposer_ros" / "ros" / "lifecycle.py").read_text())
    return {name for source in sources for name in DECLARED.findall(source)}


def flattened(params: dict, prefix: str = "") -> set[str]:
    keys = set()
    for key, value in params.items():
        if isinstance(value, dict):
            keys |= flattened(value, f"{prefix}{key}.")
        else:
            keys.add(f"{prefix}{key}")
    return keys


def sections(path: Path) -> list[tuple[str, set[str]]]:
    """(node, keys) per section; `/**` is the node the file is named after."""
    content = yaml.safe_load(path.read_text())
    return [
        (path.stem if name == "/**" else name, flattened(body["ros__parameters"]))
        for name, body in content.items()
    ]


CONFIGS = sorted(p for p in (REPO_ROOT / "config").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_config_keys_are_declared_parameters(path: Path) -> None:
    for node, keys in sections(path):
        if not (NODES / f"{node}.py").is_file():
            continue  # a node of another package (none so far)
        unknown = keys - declared(node) - {"use_sim_time"}
        assert not unknown, f"{path.name} [{node}]: not declared by the node: {sorted(unknown)}"


def test_the_check_sees_the_parameters() -> None:
    assert {"catch_up_lag_s", "head_queue_depth", "window_queue_depth"} <= declared(
        "body_generator"
    )
    assert {"fov.cone_deg", "queue_depth", "video.queue_depth"} <= declared("hand_detection")
    assert "autostart" in declared("imputation")
    assert [node for node, _ in sections(REPO_ROOT / "config" / "live.yaml")] == [
        "hand_detection", "imputation", "body_generator"
    ]
