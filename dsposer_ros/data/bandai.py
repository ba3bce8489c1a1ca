"""The Bandai-Namco Research motion datasets: archives -> canonical takes -> on-disk cache.

The archives (``bandai-motion-*.tar.xz``) are read in place with :mod:`tarfile` (streamed, no
unpacking); an unpacked ``Bandai-Namco-Research-Motiondataset-*/data/*.bvh`` tree works too. Each
take is parsed, mapped to the canonical skeleton in REP 103 (config/skeletons/bandai.yaml) and
stored, per archive, in one uncompressed .npz under the cache directory:

    <cache>/bandai/<archive>-<CACHE_VERSION>-<mapping sha256[:10]>-<archive stamp>.npz

holding the frames of all its takes concatenated: joints (F, 22, 3) float32 metres, quats
(F, 22, 4) float32 xyzw global joint rotations, and per take its name, first frame, length,
dataset, content, style and fps. Takes that fail to parse (DataError) are skipped and listed in the
cache (``skipped``) with the reason; the build prints them.
"""

from __future__ import annotations

import hashlib
import os
import tarfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dsposer_ros.data.bvh import parse_bvh
from dsposer_ros.data.mapping import SkeletonMapping, canonical_from_bvh, load_mapping
from dsposer_ros.data.resample import TARGET_FPS
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import matrix_to_quat
from dsposer_ros.resources import REPO_ROOT

CACHE_VERSION = "v1"
# The project's shared/ folder sits beside the checkout (and beside CI's clone).
DEFAULT_DATA_DIRS = (
    str(REPO_ROOT.parent / "shared" / "data" / "bandai-namco"),
    "~/data/bandai-namco",
)


def cache_root(cache_dir: str | Path | None = None) -> Path:
    """The cache directory: argument, else $DSPOSER_CACHE, else ~/.cache/dsposer_ros."""
    if cache_dir is not None:
        return Path(cache_dir).expanduser()
    env = os.environ.get("DSPOSER_CACHE")
    return Path(env).expanduser() if env else Path("~/.cache/dsposer_ros").expanduser()


def data_root(data_dir: str | Path | None = None) -> Path:
    """Where the archives are: argument, else $DSPOSER_BANDAI_DIR, else the first default found."""
    if data_dir is not None:
        return Path(data_dir).expanduser()
    env = os.environ.get("DSPOSER_BANDAI_DIR")
    if env:
        return Path(env).expanduser()
    for d in DEFAULT_DATA_DIRS:
        if Path(d).expanduser().is_dir():
            return Path(d).expanduser()
    raise DataError(
        "Bandai-Namco data not found: set DSPOSER_BANDAI_DIR to the folder with "
        f"bandai-motion-*.tar.xz (looked in {', '.join(DEFAULT_DATA_DIRS)})"
    )


def find_sources(data_dir: str | Path | None = None) -> list[Path]:
    """The archives (or unpacked dataset folders) in the data directory, sorted by name."""
    root = data_root(data_dir)
    sources = sorted(root.glob("bandai-motion-*.tar.xz"))
    sources += sorted(p for p in root.glob("Bandai-Namco-Research-Motiondataset-*") if p.is_dir())
    if not sources:
        raise DataError(f"{root}: no bandai-motion-*.tar.xz archives or unpacked dataset folders")
    return sources


@dataclass(frozen=True)
class TakeInfo:
    """What the file name tells: dataset-{1,2}_{content}_{style}_{id}."""

    name: str
    dataset: str
    content: str
    style: str
    take_id: str


def parse_take_name(name: str) -> TakeInfo:
    """'dataset-1_walk-left_tired_001' -> TakeInfo; DataError for other names."""
    stem = Path(name).name.removesuffix(".bvh")
    parts = stem.split("_")
    if len(parts) != 4 or not parts[0].startswith("dataset-"):
        raise DataError(f"{name}: not a Bandai take name (dataset-N_content_style_id)")
    return TakeInfo(stem, parts[0], parts[1], parts[2], parts[3])


def source_dataset(take_name: str) -> str:
    """A take's source dataset: its name up to the first "_" (dataset-1_dance-short_... ->
    dataset-1); the whole name where there is none (takes from other sources)."""
    return take_name.split("_", 1)[0]


def iter_bvh_texts(source: Path) -> Iterator[tuple[str, str]]:
    """(take name, BVH text) for every .bvh in an archive (streamed) or folder, in stored order."""
    if source.is_dir():
        for p in sorted(source.glob("**/*.bvh")):
            yield p.stem, p.read_text(encoding="utf-8", errors="replace")
        return
    try:
        with tarfile.open(source, "r:*") as tar:
            for member in tar:
                if not member.isfile() or not member.name.endswith(".bvh"):
                    continue
                f = tar.extractfile(member)
                if f is None:
                    continue
                yield Path(member.name).stem, f.read().decode("utf-8", errors="replace")
    except (tarfile.TarError, OSError, EOFError) as err:
        raise DataError(f"{source}: cannot read archive: {err}") from err


def _source_stamp(source: Path) -> str:
    """An archive's content hash (0.2 s for the three Bandai archives): a copy, a re-download or
    a re-mounted share gives the files new times, and a stamp of times sent every session's first
    corpus use through minutes of parsing. A folder of BVH files: their names, sizes and times."""
    digest = hashlib.sha256(source.name.encode())
    if source.is_dir():
        for p in sorted(source.glob("**/*.bvh")):
            st = p.stat()
            digest.update(f"{p.relative_to(source)}:{st.st_size}:{int(st.st_mtime)}".encode())
        return digest.hexdigest()[:8]
    with source.open("rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()[:8]


def _remove_stale_caches(fresh: Path) -> None:
    """A rebuilt cache replaces those of older contents of the same archive (each ~20-90 MB)."""
    stem = fresh.name.rsplit("-", 1)[0]
    for old in fresh.parent.glob(f"{stem}-*.npz"):
        # another process's cache in the making (NAME.PID.tmp.npz) is not stale
        if old != fresh and old.name.rsplit("-", 1)[0] == stem and ".tmp." not in old.name:
            old.unlink(missing_ok=True)


def cache_file(source: Path, mapping: SkeletonMapping, cache_dir: str | Path | None = None) -> Path:
    stem = source.name.removesuffix(".tar.xz")
    key = f"{stem}-{CACHE_VERSION}-{mapping.digest[:10]}-{_source_stamp(source)}.npz"
    return cache_root(cache_dir) / "bandai" / key


def build_source_cache(
    source: Path, mapping: SkeletonMapping, out: Path, progress: bool = True
) -> Path:
    """Parse every take of one archive/folder and write its cache .npz (atomically)."""
    joints, quats, names, infos, lengths, fps, skipped = [], [], [], [], [], [], []
    for name, text in tqdm(
        iter_bvh_texts(source), desc=source.name, unit="take", disable=not progress
    ):
        try:
            info = parse_take_name(name)
            motion = parse_bvh(text, source=f"{source.name}:{name}.bvh")
            pos, rot = canonical_from_bvh(motion, mapping, fps=TARGET_FPS)  # any rate -> 30
        except DataError as err:
            skipped.append(f"{name}: {err}")
            tqdm.write(f"skipping {err}")
            continue
        joints.append(pos.astype(np.float32))
        quats.append(matrix_to_quat(rot).astype(np.float32))
        names.append(name)
        infos.append(info)
        lengths.append(pos.shape[0])
        fps.append(TARGET_FPS)
    if not names:
        raise DataError(f"{source}: no readable takes")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f"{out.stem}.{os.getpid()}.tmp.npz")  # two builders never share one
    lengths_a = np.asarray(lengths, dtype=np.int64)
    np.savez(
        tmp,
        joints=np.concatenate(joints),
        quats=np.concatenate(quats),
        take=np.asarray(names),
        take_start=np.concatenate([[0], np.cumsum(lengths_a)[:-1]]).astype(np.int64),
        take_len=lengths_a,
        dataset=np.asarray([i.dataset for i in infos]),
        content=np.asarray([i.content for i in infos]),
        style=np.asarray([i.style for i in infos]),
        fps=np.asarray(fps, dtype=np.float64),
        skipped=np.asarray(skipped, dtype=str),
        mapping=np.asarray(mapping.digest),
        version=np.asarray(CACHE_VERSION),
    )
    os.replace(tmp, out)
    return out


@dataclass(frozen=True)
class Corpus:
    """All cached takes, frames concatenated. Arrays as in the cache file (see module doc)."""

    joints: np.ndarray  # (F, 22, 3) float32 m
    quats: np.ndarray  # (F, 22, 4) float32 xyzw
    take: np.ndarray  # (K,) str
    take_start: np.ndarray  # (K,) int64
    take_len: np.ndarray  # (K,) int64
    dataset: np.ndarray
    content: np.ndarray
    style: np.ndarray
    fps: np.ndarray  # (K,)
    skipped: tuple[str, ...]

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    def take_slice(self, k: int) -> slice:
        s = int(self.take_start[k])
        return slice(s, s + int(self.take_len[k]))

    def take_index(self, name: str) -> int:
        hits = np.flatnonzero(self.take == name)
        if hits.size == 0:
            raise DataError(f"no take named {name!r} in the Bandai corpus")
        return int(hits[0])


def load_corpus(
    cache_dir: str | Path | None = None,
    data_dir: str | Path | None = None,
    mapping: SkeletonMapping | str | Path = "bandai",
    progress: bool = True,
) -> Corpus:
    """Load every archive's cache, building the missing ones first (minutes, once)."""
    m = mapping if isinstance(mapping, SkeletonMapping) else load_mapping(mapping)
    parts = []
    for source in find_sources(data_dir):
        path = cache_file(source, m, cache_dir)
        if not path.exists():
            start = time.perf_counter()
            build_source_cache(source, m, path, progress=progress)
            print(f"built {path.name} in {time.perf_counter() - start:.1f} s")
            _remove_stale_caches(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                parts.append({k: z[k] for k in z.files})
        except (OSError, ValueError, KeyError) as err:
            raise DataError(f"{path}: unreadable cache file (delete it to rebuild): {err}") from err
    offsets = np.cumsum([0] + [len(p["joints"]) for p in parts[:-1]])
    return Corpus(
        joints=np.concatenate([p["joints"] for p in parts]),
        quats=np.concatenate([p["quats"] for p in parts]),
        take=np.concatenate([p["take"] for p in parts]),
        take_start=np.concatenate(
            [p["take_start"] + o for p, o in zip(parts, offsets, strict=True)]
        ),
        take_len=np.concatenate([p["take_len"] for p in parts]),
        dataset=np.concatenate([p["dataset"] for p in parts]),
        content=np.concatenate([p["content"] for p in parts]),
        style=np.concatenate([p["style"] for p in parts]),
        fps=np.concatenate([p["fps"] for p in parts]),
        skipped=tuple(str(s) for p in parts for s in p["skipped"]),
    )
