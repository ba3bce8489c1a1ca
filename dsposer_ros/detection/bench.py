"""Latency benchmark of the hand detector at 640x480 (not a test).

    python -m dsposer_ros.detection.bench [--threads 2] [--spin] [--repeat 1] [--out FILE.json]

Frames: Megamind.avi (shared/data/hand-images, a hand in about half the frames) resized to
640x480 (pass --video for another clip; frames without hands alone would time only the no-hand
path). Reports p50 / p99 / mean in ms for: per-frame detection
(palm + landmarks every frame), tracking mode over the whole clip, tracking mode on frames where a
hand was tracked and no re-detection ran, and the two models alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from dsposer_ros.detection.hand_detector import DetectorConfig, HandKeypointDetector

DEFAULT_VIDEO = Path(__file__).resolve().parents[3] / "shared" / "data" / "hand-images" / \
    "Megamind.avi"


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean())}


def _frames(video: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(video))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(cv2.resize(f, (640, 480), interpolation=cv2.INTER_AREA))
    cap.release()
    return out


def run(video: Path, threads: int, repeat: int, model_dir: Path | None,
        spin: bool = False) -> dict:
    frames = _frames(video)
    if not frames:
        raise SystemExit(f"bench: no frames decoded from {video}")
    cfg = DetectorConfig(num_threads=threads, allow_spinning=spin)
    det = (HandKeypointDetector.from_path(model_dir, cfg) if model_dir
           else HandKeypointDetector.from_default(cfg))
    for f in frames[:5]:
        det.detect(f, "bgr8")

    detect_ms, track_ms, track_hand_ms = [], [], []
    found_detect = found_track = 0
    for _ in range(repeat):
        for f in frames:
            t = time.perf_counter()
            hands = det.detect(f, "bgr8")
            detect_ms.append((time.perf_counter() - t) * 1e3)
            found_detect += bool(hands)
        det.reset()
        for f in frames:
            t = time.perf_counter()
            hands = det.track(f, "bgr8")
            dt = (time.perf_counter() - t) * 1e3
            track_ms.append(dt)
            found_track += bool(hands)
            if hands and not det.last_redetected:
                track_hand_ms.append(dt)
        det.reset()

    palm_in = np.zeros((1, 192, 192, 3), np.float32)
    lm_in = np.zeros((1, 224, 224, 3), np.float32)
    palm_ms, lm_ms = [], []
    for _ in range(100):
        t = time.perf_counter()
        det._palm.run(None, {det._palm_in: palm_in})
        palm_ms.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        det._lm.run(None, {det._lm_in: lm_in})
        lm_ms.append((time.perf_counter() - t) * 1e3)

    import onnxruntime

    return {
        "frames": len(frames), "repeat": repeat, "resolution": [640, 480], "threads": threads,
        "allow_spinning": spin,
        "video": str(video),
        "detect_every_frame": {**_stats(detect_ms), "frames_with_hand": found_detect // repeat},
        "tracking_all_frames": {**_stats(track_ms), "frames_with_hand": found_track // repeat},
        "tracking_hand_in_view_no_redetect": _stats(track_hand_ms),
        "palm_model_only": _stats(palm_ms),
        "landmark_model_only": _stats(lm_ms),
        "onnxruntime": onnxruntime.__version__, "python": platform.python_version(),
        "cpu_count": os.cpu_count(), "loadavg_at_end": list(os.getloadavg()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="hand detector latency at 640x480")
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--spin", action="store_true", help="let onnxruntime threads busy-wait")
    ap.add_argument("--model-dir", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("bench_detection.json"))
    args = ap.parse_args(argv)
    if not args.video.is_file():
        print(f"bench: {args.video} not found (pass --video)", file=sys.stderr)
        return 2
    res = run(args.video, args.threads, args.repeat, args.model_dir, args.spin)
    for key in ("detect_every_frame", "tracking_all_frames", "tracking_hand_in_view_no_redetect",
                "palm_model_only", "landmark_model_only"):
        r = res[key]
        extra = f", frames with a hand {r['frames_with_hand']}" if "frames_with_hand" in r else ""
        print(f"{key:36s} p50 {r['p50_ms']:6.2f} ms  p99 {r['p99_ms']:6.2f} ms  "
              f"mean {r['mean_ms']:6.2f} ms  (n={r['n']}{extra})")
    print(f"threads {res['threads']}, spinning {res['allow_spinning']}, "
          f"onnxruntime {res['onnxruntime']}, "
          f"load average at end {res['loadavg_at_end']}")
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
