"""What the shipped Foxglove layout (config/foxglove/dsposer_layout.json) reads from the topics."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from dsposer_ros.resources import find_resource
from dsposer_ros.ros.foxglove_live import LAYOUT

FILTER = re.compile(r'\{(\w+)=="([^"]*)"\}')


def load_layout() -> dict[str, Any]:
    path: Path = find_resource(LAYOUT)
    return json.loads(path.read_text())


def panel_ids(tree: Any) -> list[str]:
    """The panels of a layout tree (a panel id, or a split of two trees)."""
    if isinstance(tree, str):
        return [tree]
    return panel_ids(tree["first"]) + panel_ids(tree["second"])


def plot_paths(layout: dict[str, Any]) -> list[str]:
    return [
        p["value"]
        for panel, config in layout["configById"].items()
        if panel.startswith("Plot!")
        for p in config["paths"]
    ]


def topic_of(path: str) -> str:
    return path.split(".", 1)[0]


def scene_topics(layout: dict[str, Any]) -> list[str]:
    return [
        topic
        for panel, config in layout["configById"].items()
        if panel.startswith("3D!")
        for topic in config["topics"]
    ]


def diagnostic_values(layout: dict[str, Any]) -> set[tuple[str, str]]:
    """(status name, key) of every /diagnostics value the plots draw."""
    found = set()
    for path in plot_paths(layout):
        if topic_of(path) == "/diagnostics":
            filters = dict(FILTER.findall(path))
            found.add((filters["name"], filters["key"]))
    return found


def marker_namespaces(layout: dict[str, Any], topic: str) -> set[str]:
    return {
        dict(FILTER.findall(path))["ns"] for path in plot_paths(layout) if topic_of(path) == topic
    }


def fields_of(path: str) -> list[list[str]]:
    """Each step of a message path after the topic: the field and the fields its filter reads."""
    steps = []
    for step in FILTER.sub(lambda m: "{" + m.group(1) + "}", path).split(".")[1:]:
        name = step.split("[", 1)[0].split("{", 1)[0]
        steps.append([name, *re.findall(r"\{(\w+)\}", step)])
    return steps
