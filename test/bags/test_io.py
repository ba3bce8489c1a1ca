from __future__ import annotations

from pathlib import Path

import pytest
from helpers.sample_bags import BASE_NS, PERIOD_NS, write_sample_bag
from mcap.reader import make_reader

from dsposer_ros.bags.io import BagReader, BagWriter, deserialize
from dsposer_ros.errors import BagError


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


def test_truncated_bag_is_a_clear_error(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "sample", frames=30)
    mcap_file = next(bag.glob("*.mcap"))
    mcap_file.write_bytes(mcap_file.read_bytes()[: mcap_file.stat().st_size // 2])
    with pytest.raises(BagError, match="sample"):
        with BagReader(bag) as reader:
            list(reader.messages())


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
