#!/usr/bin/env python3
"""Install-time step: obtain the hand keypoint model and convert it to ONNX.

Source: the PyPI wheel mediapipe==0.10.21 (Apache-2.0), which bundles
mediapipe/modules/palm_detection/palm_detection_full.tflite and
mediapipe/modules/hand_landmark/hand_landmark_full.tflite. The wheel is fetched with
``pip download --no-deps`` (never installed: its numpy<2 / protobuf<5 / opencv-contrib pins clash
with the project's venv), the two files are checked against pinned SHA-256 sums, converted with
dsposer_ros.detection.tflite_onnx (needs the ``tflite`` and ``onnx`` packages) and written with a
manifest and the licence to the destination (default: $DSPOSER_HAND_MODEL_DIR, else
<venv>/share/dsposer_ros/models/hand_landmarks). Idempotent: a second run with a complete
destination returns at once.

    python scripts/fetch_hand_model.py [--dest DIR] [--wheel mediapipe-0.10.21-...whl] [--force]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsposer_ros.detection.model_files import (  # noqa: E402
    LANDMARK_ONNX,
    MANIFEST,
    PALM_ONNX,
    default_model_dir,
)
from dsposer_ros.detection.tflite_onnx import convert_tflite_to_onnx  # noqa: E402

MEDIAPIPE_VERSION = "0.10.21"
SOURCES = {
    PALM_ONNX: (
        "mediapipe/modules/palm_detection/palm_detection_full.tflite",
        "1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
    ),
    LANDMARK_ONNX: (
        "mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
        "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
    ),
}
LICENSE_MEMBER = f"mediapipe-{MEDIAPIPE_VERSION}.dist-info/LICENSE"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def up_to_date(dest: Path) -> bool:
    try:
        manifest = json.loads((dest / MANIFEST).read_text())
        return all(sha256(dest / name) == manifest["onnx_sha256"][name] for name in SOURCES)
    except (OSError, KeyError, ValueError):
        return False


def download_wheel(workdir: Path) -> Path:
    # Any platform's wheel carries the same .tflite files; pin one so the host does not matter.
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
           "--disable-pip-version-check", "-q", "--platform", "manylinux_2_28_x86_64",
           "--python-version", "3.11", "--implementation", "cp", "--abi", "cp311",
           "-d", str(workdir), f"mediapipe=={MEDIAPIPE_VERSION}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wheels = sorted(workdir.glob(f"mediapipe-{MEDIAPIPE_VERSION}-*.whl"))
    if proc.returncode != 0 or not wheels:
        sys.exit(f"fetch_hand_model: pip download of mediapipe=={MEDIAPIPE_VERSION} failed:\n"
                 f"{proc.stderr.strip()}")
    return wheels[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dest", type=Path, default=None, help="output folder")
    ap.add_argument("--wheel", type=Path, default=None, help="a local mediapipe 0.10.21 wheel")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = ap.parse_args()
    dest = (args.dest or default_model_dir()).expanduser().resolve()
    if not args.force and up_to_date(dest):
        print(f"[fetch_hand_model] up to date: {dest}")
        return 0
    t0 = time.monotonic()
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="dsposer-hand-") as tmp:
        work = Path(tmp)
        wheel = args.wheel or download_wheel(work)
        onnx_sums: dict[str, str] = {}
        with zipfile.ZipFile(wheel) as zf:
            for out_name, (member, want) in SOURCES.items():
                src = work / Path(member).name
                src.write_bytes(zf.read(member))
                got = sha256(src)
                if got != want:
                    sys.exit(f"fetch_hand_model: {member} has sha256 {got}, expected {want}")
                convert_tflite_to_onnx(src, dest / out_name)
                onnx_sums[out_name] = sha256(dest / out_name)
            (dest / "LICENSE.mediapipe").write_bytes(zf.read(LICENSE_MEMBER))
    manifest = {
        "source": f"PyPI mediapipe=={MEDIAPIPE_VERSION} (Apache-2.0), converted by "
                  "dsposer_ros.detection.tflite_onnx",
        "tflite": {name: {"member": m, "sha256": s} for name, (m, s) in SOURCES.items()},
        "onnx_sha256": onnx_sums,
    }
    (dest / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"[fetch_hand_model] wrote {dest} in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
