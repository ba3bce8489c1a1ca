"""`dsposer info` and `dsposer reindex` on good, unfinished, damaged and broken bags."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers.bag_damage import mcap_file, overwrite_middle, truncate, write_chunked_bag

from dsposer_ros.cli import main


def run(capsys, *argv: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as done:
        main(list(argv))
    out, err = capsys.readouterr()
    return int(done.value.code or 0), out, err


def test_info_of_a_good_bag(tmp_path: Path, capsys) -> None:
    bag = write_chunked_bag(tmp_path / "good", chunks=2, per_chunk=5)
    code, out, err = run(capsys, "info", str(bag))
    assert code == 0 and err == "" and "messages:  10" in out


def test_info_of_a_damaged_bag_fails_and_says_where(tmp_path: Path, capsys) -> None:
    bag = write_chunked_bag(tmp_path / "damaged", chunks=6, per_chunk=20)
    overwrite_middle(mcap_file(bag))
    code, _, err = run(capsys, "info", str(bag))
    assert code == 1
    assert err.startswith("dsposer info: error:") and "chunk at byte" in err and "CRC" in err


def test_info_and_reindex_of_an_unfinished_bag(tmp_path: Path, capsys) -> None:
    bag = write_chunked_bag(tmp_path / "killed", chunks=4, per_chunk=10)
    truncate(mcap_file(bag), 0.8)
    code, out, err = run(capsys, "info", str(bag))
    assert code == 0 and "not closed properly" in err and len(err.splitlines()) == 1
    assert "messages:  30" in out
    code, out, err = run(capsys, "reindex", str(bag))
    assert code == 0 and "reindexed" in out
    code, out, err = run(capsys, "info", str(bag))
    assert code == 0 and err == "" and "messages:  30" in out


@pytest.mark.parametrize(
    "make",
    [
        lambda p: (p / "metadata.yaml").write_text(
            "rosbag2_bagfile_information:\n  a: [b\n  c: {\n"
        ),
        lambda p: (p / "metadata.yaml").write_bytes(bytes(range(128, 256))),
        lambda p: None,
        lambda p: (p / "random.mcap").write_bytes(bytes(range(256)) * 4),
    ],
)
def test_broken_bags_are_one_line(tmp_path: Path, capsys, make) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    make(bag)
    code, out, err = run(capsys, "info", str(bag))
    assert code == 1 and out == "" and len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "metadata file" not in err
