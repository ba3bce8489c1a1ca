"""Player -> recorder across processes on the real middleware (loopback Fast DDS)."""

from __future__ import annotations

from pathlib import Path

from helpers.bag_damage import mcap_file, overwrite_middle, write_chunked_bag
from helpers.sample_bags import write_sample_bag

from dsposer_ros.bags.io import BagReader
from dsposer_ros.launching import ProcessGraph

TOPICS = ["/hmd/pose", "/hands/device"]


def play_and_record(tmp_path: Path, source: Path, rate: float) -> Path:
    out = tmp_path / "recorded"
    expected = sum(1 for _ in BagReader(source).messages())
    with ProcessGraph(tmp_path / "logs") as graph:
        recorder = graph.start(
            "bag_recorder",
            {"output": str(out), "topics": TOPICS, "use_sim_time": True, "max_messages": expected},
        )
        player = graph.start(
            "bag_player", {"bag": str(source), "rate": rate, "wait_for_subscribers_s": 15.0}
        )
        assert graph.wait(player, 60) == 0, player.log()
        assert "starting without subscribers" not in player.log()
        # The recorder stops by itself once it has every message; a lost one times this out.
        assert graph.wait(recorder, 20) == 0, recorder.log()
    return out


def test_round_trip_is_byte_identical_in_order_with_stamps(tmp_path: Path) -> None:
    source = write_sample_bag(tmp_path / "source", frames=45)
    recorded = play_and_record(tmp_path, source, rate=3.0)
    original = {t: list(BagReader(source).messages([t])) for t in TOPICS}
    copy = {t: list(BagReader(recorded).messages([t])) for t in TOPICS}
    for topic in TOPICS:
        assert len(copy[topic]) == len(original[topic]) == 45
        assert [m.data for m in copy[topic]] == [m.data for m in original[topic]]
        # use_sim_time: the recorder stamps with the player's /clock, i.e. the bag's own times.
        assert [m.log_time_ns for m in copy[topic]] == [m.log_time_ns for m in original[topic]]
        assert (
            BagReader(recorded).topics()[topic].msgtype == BagReader(source).topics()[topic].msgtype
        )


def test_player_as_fast_as_possible_loses_nothing(tmp_path: Path) -> None:
    source = write_sample_bag(tmp_path / "source", frames=200)
    recorded = play_and_record(tmp_path, source, rate=0.0)
    for topic in TOPICS:
        got = [m.data for m in BagReader(recorded).messages([topic])]
        assert got == [m.data for m in BagReader(source).messages([topic])]


def test_corrupt_bag_gives_a_clear_error_and_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not a bag at all")
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {"bag": str(bad)})
        assert graph.wait(player, 30) == 1
    log = player.log()
    assert "broken.mcap" in log and "Traceback" not in log


def test_missing_bag_gives_a_clear_error(tmp_path: Path) -> None:
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {"bag": str(tmp_path / "absent")})
        assert graph.wait(player, 30) == 1
    assert player.log().count("does not exist") == 1 and "Traceback" not in player.log()


def test_damaged_bag_plays_until_the_damage_then_fails(tmp_path: Path) -> None:
    bag = write_chunked_bag(tmp_path / "damaged", chunks=6, per_chunk=20)
    overwrite_middle(mcap_file(bag))
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {"bag": str(bag), "rate": 0.0})
        assert graph.wait(player, 30) == 1
    log = player.log()
    assert log.count("is corrupt") == 1 and "chunk at byte" in log and "Traceback" not in log
