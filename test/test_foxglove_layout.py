"""The Foxglove layout shipped in the package reads topics and fields the graph publishes."""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from helpers.foxglove_layout import (
    fields_of,
    load_layout,
    panel_ids,
    plot_paths,
    scene_topics,
    topic_of,
)
from visualization_msgs.msg import MarkerArray

from dsposer_ros.graph import TOPICS
from dsposer_ros.ros.msg_types import message_class

# Published besides the chain's TOPICS: the markers of the imputation node and of the body
# generator (issue 11: MarkerArray in "world"), /diagnostics of every node, /tf of a bag or driver.
VIEWED_TOPICS = {
    "/hands/imputed/markers": MarkerArray,
    "/body/markers": MarkerArray,
    "/diagnostics": DiagnosticArray,
    "/tf": message_class("tf2_msgs/msg/TFMessage"),
}


def field_type(msg_class: Any, name: str) -> Any:
    """The class of field `name` (of one element, for sequences), or None for a primitive."""
    types = msg_class.get_fields_and_field_types()
    assert name in types, f"{msg_class.__name__} has no field {name!r}"
    text = types[name].removeprefix("sequence<").removesuffix(">")
    return message_class(text) if "/" in text else None


def test_layout_is_one_tree_of_its_panels() -> None:
    layout = load_layout()
    assert sorted(panel_ids(layout["layout"])) == sorted(layout["configById"])
    kinds = {panel.split("!")[0] for panel in layout["configById"]}
    assert kinds == {"3D", "Plot"}


def test_scene_shows_skeleton_hands_and_tf_in_the_world_frame() -> None:
    layout = load_layout()
    assert set(scene_topics(layout)) == {"/body/markers", "/hands/imputed/markers", "/tf"}
    assert layout["configById"]["3D!dsposer"]["followTf"] == "world"


def test_every_topic_and_field_read_is_published() -> None:
    layout = load_layout()
    published = {t.name: message_class(t.msgtype) for t in TOPICS} | VIEWED_TOPICS
    for topic in scene_topics(layout):
        assert topic in published, topic
    paths = plot_paths(layout)
    assert {topic_of(p) for p in paths} == {"/hands/imputed/markers", "/diagnostics"}
    for path in paths:
        msg_class = published[topic_of(path)]
        for name, *filter_fields in fields_of(path):
            inner = field_type(msg_class, name)
            for field in filter_fields:
                field_type(inner, field)
            msg_class = inner
        assert msg_class is None, f"{path} ends on a message, not a number"


def test_the_latency_plot_has_every_chain_node_and_the_end_to_end_figure() -> None:
    layout = load_layout()
    values = [p["value"] for p in layout["configById"]["Plot!latency"]["paths"]]
    for node, topic in (("/hand_detection", "/hands/observations"),
                        ("/imputation", "/hands/imputed"), ("/body_generator", "/body/pose")):
        assert any(f'name=="{node}"' in v and f"p95 latency (ms) {topic}" in v
                   for v in values), (node, values)  # fmt: skip
