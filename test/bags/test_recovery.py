"""Bags a killed writer left unfinished, and damaged bags: what is read, what is reported."""

from __future__ import annotations

import shutil
from io import BytesIO
from pathlib import Path

import pytest
from helpers.bag_damage import (
    BASE_NS,
    PERIOD_NS,
    mcap_file,
    overwrite_middle,
    payload,
    truncate,
    write_chunked_bag,
)
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import StreamReader

from dsposer_ros.bags.io import BagReader
from dsposer_ros.bags.reindex import reindex
from dsposer_ros.errors import BagError

BUNDLED = Path(__file__).resolve().parents[2] / "bags" / "bandai_test_walk"


def test_unfinished_bag_gives_every_complete_chunk_and_says_so(tmp_path: Path, capsys) -> None:
    bag = write_chunked_bag(tmp_path / "killed", chunks=6, per_chunk=20)
    truncate(mcap_file(bag), 0.75)  # the footer and part of the last chunks are gone
    with BagReader(bag) as reader:
        got = list(reader.messages())
        assert reader.recovered
    note = capsys.readouterr().err
    assert "not closed properly" in note and "dsposer reindex" in note
    assert len(note.strip().splitlines()) == 1
    # Whole chunks only, in order, byte-identical, same log times.
    assert len(got) % 20 == 0 and len(got) >= 60
    assert [m.data for m in got] == [payload(i) for i in range(len(got))]
    assert [m.log_time_ns for m in got] == [BASE_NS + i * PERIOD_NS for i in range(len(got))]


def test_bag_without_footer_loses_nothing_flushed(tmp_path: Path) -> None:
    bag = write_chunked_bag(tmp_path / "killed", chunks=3, per_chunk=10)
    file = mcap_file(bag)
    # What a kill right after a flush leaves: the data section without its end and summary.
    data = file.read_bytes()
    file.write_bytes(data[: _data_end_offset(data)])
    with BagReader(bag, on_note=lambda _: None) as reader:
        assert [m.data for m in reader.messages()] == [payload(i) for i in range(30)]


def _data_end_offset(data: bytes) -> int:
    stream = BytesIO(data)
    reader = StreamReader(stream, emit_chunks=True)
    offset = 8
    for record in reader.records:
        if isinstance(record, DataEnd):
            return offset
        offset = stream.tell()
    raise AssertionError("no DataEnd record")


def test_reindex_makes_a_finished_bag_that_other_readers_accept(tmp_path: Path) -> None:
    bag = write_chunked_bag(tmp_path / "killed", chunks=5, per_chunk=20)
    truncate(mcap_file(bag), 0.7)
    kept = len(list(BagReader(bag, on_note=lambda _: None).messages()))
    summary, problems = reindex(bag)
    assert problems == [] and f"{kept} messages" in summary
    with mcap_file(bag).open("rb") as f:  # the mcap library: an independent reader
        reader = make_reader(f, validate_crcs=True)
        stats = reader.get_summary().statistics
        data = [m.data for _, _, m in reader.iter_messages()]
    assert stats.message_count == kept
    assert data == [payload(i) for i in range(kept)]
    assert f"message_count: {kept}" in (bag / "metadata.yaml").read_text()
    with BagReader(bag, on_note=pytest.fail) as reader:  # finished now: no note
        assert not reader.recovered and reader.message_count == kept


def test_damaged_chunk_is_reported_with_its_place(tmp_path: Path) -> None:
    bag = write_chunked_bag(tmp_path / "damaged", chunks=6, per_chunk=20)
    overwrite_middle(mcap_file(bag))
    with BagReader(bag) as reader:
        with pytest.raises(BagError, match=r"chunk at byte \d+ .* is corrupt"):
            list(reader.messages())
    with BagReader(bag) as reader:
        intact = list(reader.messages(strict=False))
        problems = reader.problems
    assert 1 <= len(problems) <= 2 and "CRC mismatch" in problems[0]
    assert 80 <= len(intact) < 120  # the other chunks are still there
    assert BagReader(bag).verify() == problems


def test_damage_without_crcs_is_found_by_structure(tmp_path: Path) -> None:
    # The bundled bags were written without chunk CRCs; zeros in a chunk break its records.
    bag = tmp_path / "walk"
    shutil.copytree(BUNDLED, bag)
    file = mcap_file(bag)
    data = bytearray(file.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 2048] = bytes(2048)
    file.write_bytes(bytes(data))
    with BagReader(bag) as reader:
        assert reader.message_count == 1158  # what the summary claims
        problems = reader.verify()
    assert len(problems) == 1 and "is corrupt" in problems[0]
    with pytest.raises(BagError, match="damaged"):
        list(BagReader(bag).messages())


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (
            lambda p: (p / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  a: [b\n"),
            "not valid YAML",
        ),
        (lambda p: (p / "metadata.yaml").write_bytes(b"\xff\xfe\x00garbage\x9c"), "not a text"),
        (lambda p: (p / "metadata.yaml").write_text("- 1\n- 2\n"), "not rosbag2 metadata"),
        (lambda p: None, "no metadata.yaml and no .mcap"),
        (lambda p: (p / "x.mcap").write_bytes(bytes(range(256)) * 8), "not an MCAP file"),
    ],
)
def test_file_errors_are_one_clear_line(tmp_path: Path, make, expected: str) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    make(bag)
    with pytest.raises(BagError, match=expected) as err:
        BagReader(bag)
    assert "\n" not in str(err.value) and str(bag) in str(err.value)
