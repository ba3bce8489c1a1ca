"""Windows, takes, splits and the cache, on a small synthetic archive in the Bandai layout."""

import io
import os
import tarfile
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros import skeleton as sk
from dsposer_ros.data import bandai, windows
from dsposer_ros.data.synthetic import bvh_text, synthetic_motion
from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.signals.tracking import head_signal_from_poses
from dsposer_ros.signals.visibility import FovConfig, hands_visible

CONTENTS = ("walk", "wave-both-hands", "run")
STYLES = ("normal", "active", "elderly")
FRAMES = 100


def take_names() -> list[str]:
    return [f"dataset-2_{c}_{s}_{i:03d}" for c in CONTENTS for s in STYLES for i in range(1, 8)]


@pytest.fixture
def archive(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    data = tmp_path / "data"
    data.mkdir()
    path = data / "bandai-motion-9-test.tar.xz"
    with tarfile.open(path, "w:xz", preset=0) as tar:
        for k, name in enumerate(take_names()):
            text = bvh_text(synthetic_motion(frames=FRAMES, seed=k))
            if name == "dataset-2_run_normal_007":
                text = text[: len(text) // 2]  # truncated take: skipped with its reason
            blob = text.encode()
            info = tarfile.TarInfo(f"Bandai-Namco-Research-Motiondataset-2/data/{name}.bvh")
            info.size = len(blob)
            tar.addfile(info, io.BytesIO(blob))
    monkeypatch.setenv("DSPOSER_BANDAI_DIR", str(data))
    windows._CORPUS.clear()
    return tmp_path / "cache"


def test_split_rule_is_by_take_and_stable() -> None:
    names = take_names()
    splits = {n: windows.split_of(n) for n in names}
    assert {splits[n] for n in names if "_elderly_" in n} == {"heldout"}
    assert {splits[n] for n in names if "_elderly_" not in n} <= {"train", "val", "test"}
    assert windows.split_of("dataset-1_walk_old_001") == "heldout"
    assert windows.split_of("dataset-1_kick_normal_001") == "unseen_content"
    assert windows.split_of("dataset-1_dance-short_old_001") == "heldout"  # style rule first
    assert splits == {n: windows.split_of(n) for n in names}  # pure function of the name
    with pytest.raises(ValueError, match="split must be one of"):
        windows.load_windows("training")
    with pytest.raises(ValueError, match="split must be one of"):
        windows.load_takes("testing")
    with pytest.raises(ValueError, match="hand_repr"):
        windows.load_windows("train", hand_repr="rot6d")  # type: ignore[arg-type]


def test_windows_shapes_and_contents(archive: Path) -> None:
    w = windows.load_windows("train", window=40, stride=20, cache_dir=archive)
    train_takes = [n for n in take_names() if windows.split_of(n) == "train"]
    train_takes.remove(
        "dataset-2_run_normal_007"
    ) if "dataset-2_run_normal_007" in train_takes else None
    n = len(w)
    assert n == 4 * len(train_takes)  # starts 0, 20, 40, 60 in 100 frames
    assert w.head.shape == (n, 40, 18) and w.head.dtype == np.float32
    assert w.hands.shape == (n, 40, 2, 9)
    assert w.visible.shape == (n, 40, 2) and w.visible.dtype == np.bool_
    assert w.joints.shape == (n, 40, 22, 3) and w.joint_rot6d.shape == (n, 40, 22, 6)
    assert w.head_pose.shape == (n, 40, 7)
    assert sorted(set(w.take)) == sorted(train_takes)
    assert sorted(set(w.start.tolist())) == [0, 20, 40, 60]
    # a window is the matching slice of its whole take
    takes = {t.name: t for t in windows.load_takes("train", cache_dir=archive)}
    i = 5
    take = takes[str(w.take[i])]
    sl = slice(int(w.start[i]), int(w.start[i]) + 40)
    np.testing.assert_array_equal(w.head[i], take.head[sl])
    np.testing.assert_array_equal(w.joints[i], take.joints[sl])
    # head features are those of the headset poses; hands are the wrists
    np.testing.assert_allclose(
        head_signal_from_poses(take.head_pose[:, :3], take.head_pose[:, 3:]), take.head, atol=1e-5
    )
    np.testing.assert_allclose(take.hands[:, :, :3], take.joints[:, list(sk.WRISTS)])
    np.testing.assert_allclose(take.head_pose[:, :3], take.joints[:, sk.HEAD])
    rot = quat_to_matrix(take.head_pose[:, 3:])
    vis = hands_visible(take.head_pose[:, :3], rot, take.joints[:, list(sk.WRISTS)], FovConfig())
    assert (vis == take.visible).mean() > 0.99  # float32 round-off at the cone's edge only
    # position-only hands
    w3 = windows.load_windows(
        "train", window=40, stride=40, hand_repr="position", cache_dir=archive
    )
    assert w3.hands.shape == (2 * len(train_takes), 40, 2, 3)


def test_splits_are_disjoint_and_cache_is_reused(archive: Path, monkeypatch) -> None:
    seen: dict[str, str] = {}
    for split in windows.SPLITS:
        for t in windows.load_takes(split, cache_dir=archive):
            assert t.name not in seen
            seen[t.name] = split
    assert "dataset-2_run_normal_007" not in seen  # truncated take skipped
    corpus = bandai.load_corpus(cache_dir=archive)
    assert len(corpus.skipped) == 1 and "dataset-2_run_normal_007" in corpus.skipped[0]
    assert list((archive / "bandai").glob("*.npz"))

    def no_rebuild(*args, **kwargs):
        raise AssertionError("cache rebuilt")

    monkeypatch.setattr(bandai, "build_source_cache", no_rebuild)
    windows._CORPUS.clear()
    assert len(windows.load_windows("val", cache_dir=archive)) > 0
    assert len(windows.load_windows("heldout", cache_dir=archive)) == 4 * 21


def test_too_short_window_gives_none(archive: Path) -> None:
    w = windows.load_windows("test", window=FRAMES + 1, cache_dir=archive)
    assert len(w) == 0 and w.head.shape == (0, FRAMES + 1, 18)


def test_the_cache_follows_the_archive_content_not_its_times(archive: Path) -> None:
    source = next((archive.parent / "data").glob("*.tar.xz"))
    bandai.load_corpus(cache_dir=archive, progress=False)
    first = sorted((archive / "bandai").glob("*.npz"))
    assert len(first) == 1
    os.utime(source, (1_000_000_000, 1_000_000_000))  # copied, re-mounted: new times
    assert bandai.cache_file(source, bandai.load_mapping("bandai"), archive) == first[0]
    with tarfile.open(source, "r:xz") as tar:  # other content: one take fewer
        kept = [(m, tar.extractfile(m).read()) for m in tar.getmembers()][:-1]
    with tarfile.open(source, "w:xz", preset=0) as tar:
        for member, blob in kept:
            tar.addfile(member, io.BytesIO(blob))
    rebuilt = bandai.cache_file(source, bandai.load_mapping("bandai"), archive)
    assert rebuilt != first[0]
    building = rebuilt.with_name(f"{rebuilt.stem}.999999.tmp.npz")  # another process's build
    building.write_bytes(b"")
    bandai.load_corpus(cache_dir=archive, progress=False)
    assert sorted((archive / "bandai").glob("*.npz")) == sorted([rebuilt, building])
    # the stale cache removed, the other build left alone
