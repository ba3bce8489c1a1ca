from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from helpers.sample_bags import BASE_NS, PERIOD_NS, write_sample_bag
from mcap.reader import make_reader

from dsposer_ros.bags.io import BagReader, BagWriter, deserialize
from dsposer_ros.bags.qos import OfferedQos, replay_durability
from dsposer_ros.errors import BagError
from dsposer_ros.resources import share_directory


def test_write_then_read_round_trip(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=10)
    with BagReader(bag) as reader:
        topics = reader.topics()
        assert topics["/hmd/pose"].msgtype == "geometry_msgs/msg/PoseStamped"
        assert topics["/hands/device"].count == 10
        hands = [deserialize(m.data, m.msgtype) for m in reader.messages(["/hands/device"])]
    assert [h.left.visible for h in hands] == [i % 3 == 0 for i in range(10)]
    assert len(hands[1].left.keypoints) == 21 and len(hands[0].left.keypoints) == 0
    assert hands[3].header.stamp.nanosec == (BASE_NS + 3 * PERIOD_NS) % 10**9


def test_bag_is_what_ros2_bag_play_reads(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=3)
    assert (bag / "metadata.yaml").read_text().startswith("rosbag2_bagfile_information:")
    mcap_files = list(bag.glob("*.mcap"))
    assert len(mcap_files) == 1
    with mcap_files[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    with mcap_files[0].open("rb") as f:
        assert make_reader(f).get_header().profile == "ros2"
    schema = next(
        s for s in summary.schemas.values() if s.name == "dsposer_msgs/msg/HandObservations"
    )
    # Nested custom types travel inside the schema, so other tools can decode them.
    assert b"MSG: dsposer_msgs/HandObservation" in schema.data


def test_single_mcap_file_is_readable(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=4)
    with BagReader(next(bag.glob("*.mcap"))) as reader:
        assert reader.message_count == 8


def test_order_and_log_times_preserved(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=6)
    with BagReader(bag) as reader:
        times = [m.log_time_ns for m in reader.messages(["/hmd/pose"])]
    assert times == [BASE_NS + i * PERIOD_NS for i in range(6)]


def test_missing_bag_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nope")


def test_corrupt_bag_is_a_clear_error(tmp_path: Path) -> None:
    bag = tmp_path / "garbage.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n" + b"\x00\x17" * 500)
    with pytest.raises(BagError, match=r"garbage\.mcap"):
        with BagReader(bag) as reader:
            list(reader.messages())


def test_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=1)
    with pytest.raises(BagError, match="exists"):
        BagWriter(bag)


def test_undecodable_bytes_are_a_clear_error() -> None:
    with pytest.raises(BagError, match="PoseStamped"):
        deserialize(b"\x00\x01\x00\x00\x05", "geometry_msgs/msg/PoseStamped")


def test_metadata_is_what_native_tools_use(tmp_path: Path) -> None:
    latched = OfferedQos(history="unknown", depth=0, durability="transient_local")
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", offered_qos=(latched,))
        bag.add_topic("/hmd/pose", "geometry_msgs/msg/PoseStamped")
        bag.write_raw("/hmd/pose", b"\x00\x01\x00\x00" + bytes(64), BASE_NS)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["ros_distro"] == "jazzy"
    assert info["starting_time"]["nanoseconds_since_epoch"] == BASE_NS
    topics = {
        t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]
    }
    (profile,) = topics["/tf_static"]["offered_qos_profiles"]
    assert profile["durability"] == "transient_local" and profile["reliability"] == "reliable"
    assert profile["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert topics["/hmd/pose"]["offered_qos_profiles"] == []
    # The hash is the one the installed interface package gives (rosidl's type description).
    installed = share_directory("geometry_msgs") / "msg" / "PoseStamped.json"
    expected = json.loads(installed.read_text())["type_hashes"][0]["hash_string"]
    assert topics["/hmd/pose"]["type_description_hash"] == expected
    with next((tmp_path / "bag").glob("*.mcap")).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        channels = {c.topic: c.metadata for c in reader.get_summary().channels.values()}
        distro = {m.name: m.metadata for m in reader.iter_metadata()}
    assert channels["/hmd/pose"]["topic_type_hash"] == expected
    assert yaml.safe_load(channels["/tf_static"]["offered_qos_profiles"]) == [profile]
    assert distro["rosbag2"]["ROS_DISTRO"] == "jazzy"
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics()["/tf_static"].offered_qos == (latched,)
        assert replay_durability(reader.topics()["/tf_static"].offered_qos) == "transient_local"


def test_metadata_yaml_is_current_after_each_flush(tmp_path: Path) -> None:
    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/hmd/pose", "geometry_msgs/msg/PoseStamped")
    assert "message_count: 0" in (tmp_path / "bag" / "metadata.yaml").read_text()
    for i in range(3):
        bag.write_raw("/hmd/pose", b"\x00\x01\x00\x00" + bytes(64), BASE_NS + i)
    bag.flush()
    assert "message_count: 3" in (tmp_path / "bag" / "metadata.yaml").read_text()
    bag.close()
