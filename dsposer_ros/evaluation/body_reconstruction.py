"""VQ-VAE reconstruction on the splits (the paper's "VQ-VAE (Recons)" row), onnxruntime only.

    python -m dsposer_ros.evaluation.body_reconstruction --model models/body_vqvae \
        --splits test heldout unseen_content --out models/body_vqvae/metrics.json

Every window (T_w = 40, stride --stride, 20 as the paper's T_s) of each split is encoded to codes
and decoded back through the exported graphs; joints come from FK with the window's own bone
offsets, turned back to the world with the window's canonical frame and placed with the head
joint on the headset (the placement of AvatarPoser / AGRoL / BoDiffusion). Rows: each split, and
for the test split also its dataset-1 / dataset-2 subsets. Metrics and intervals:
dsposer_ros/evaluation/body_metrics.py (95% CI over takes). Writes the JSON and a Markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros.data.body_repr import decode_body, encode_body
from dsposer_ros.errors import ModelError
from dsposer_ros.evaluation.body_metrics import ROW_KEYS, summarise, window_metrics
from dsposer_ros.geometry import rot6d_to_matrix

JSON_NAME = "body_vqvae.json"


class OnnxBodyCodec:
    """The exported encoder and decoder in onnxruntime: body vectors <-> code indices."""

    def __init__(self, model_dir: Path, threads: int = 2) -> None:
        import onnxruntime as ort

        try:
            self.meta = json.loads((Path(model_dir) / JSON_NAME).read_text())
        except (OSError, ValueError) as err:
            raise ModelError(f"{model_dir}: cannot read {JSON_NAME}: {err}") from err
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.encoder = ort.InferenceSession(
            str(Path(model_dir) / self.meta["encoder_file"]),
            opts,
            providers=["CPUExecutionProvider"],
        )
        self.decoder = ort.InferenceSession(
            str(Path(model_dir) / self.meta["decoder_file"]),
            opts,
            providers=["CPUExecutionProvider"],
        )
        self.window = int(self.meta["window"])

    def encode(self, body: np.ndarray) -> np.ndarray:
        """(B, T, 132) -> (B, T') int64."""
        return self.encoder.run(None, {"body": body.astype(np.float32)})[0]

    def decode(self, codes: np.ndarray) -> np.ndarray:
        """(B, T') int64 -> (B, T, 132) float32."""
        return self.decoder.run(None, {"codes": codes.astype(np.int64)})[0]


def reconstruct(
    codec: OnnxBodyCodec, joints: np.ndarray, rot6d: np.ndarray, head: np.ndarray, batch: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame windows -> reconstructed positions (N, T, 22, 3), global rotations
    (N, T, 22, 3, 3) and the codes (N, T')."""
    pos, rot, codes = [], [], []
    for i in range(0, joints.shape[0], batch):
        w = encode_body(joints[i : i + batch], rot6d[i : i + batch], head[i : i + batch])
        c = codec.encode(w.body)
        p, r = decode_body(codec.decode(c), w.offsets_m, w.frame, w.head_m)
        pos.append(p)
        rot.append(r)
        codes.append(c)
    return np.concatenate(pos), np.concatenate(rot), np.concatenate(codes)


def evaluate_split(
    codec: OnnxBodyCodec, split: str, stride: int, cache_dir: Path | None = None
) -> list[dict]:
    """Rows for one split (plus its dataset subsets for 'test')."""
    from dsposer_ros.data.windows import load_windows

    w = load_windows(split, window=codec.window, stride=stride, cache_dir=cache_dir)
    pos, rot, codes = reconstruct(codec, w.joints, w.joint_rot6d, w.head)
    per = window_metrics(pos, w.joints, rot, rot6d_to_matrix(w.joint_rot6d), w.fps)
    subsets = {"all": np.ones(len(w), bool)}
    if split == "test":
        for d in ("dataset-1", "dataset-2"):
            subsets[d] = np.char.startswith(w.take.astype(str), d + "_")
    rows = []
    for name, sel in subsets.items():
        row = summarise({k: v[sel] for k, v in per.items()}, w.take[sel])
        row["codes_used"] = int(np.unique(codes[sel]).size)
        rows.append({"split": split, "subset": name, **row})
    return rows


def markdown_table(rows: list[dict]) -> str:
    head = "| split | subset | windows | takes | " + " | ".join(ROW_KEYS) + " | jitter_gt |"
    lines = [head, "|" + "---|" * (len(ROW_KEYS) + 5)]
    for r in rows:
        cells = [f"{r[k]:.2f} ± {r[k + '_ci95']:.2f}" for k in ROW_KEYS]
        lines.append(
            f"| {r['split']} | {r['subset']} | {r['windows']} | {r['groups']} | "
            + " | ".join(cells)
            + f" | {r['jitter_gt']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="VQ-VAE reconstruction metrics on the splits.")
    p.add_argument("--model", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--splits", nargs="+", default=["test", "heldout", "unseen_content"])
    p.add_argument("--stride", type=int, default=20, help="window stride (paper T_s = 20)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None, help="JSON file (a .md table beside it)")
    args = p.parse_args(argv)
    codec = OnnxBodyCodec(args.model, threads=args.threads)
    rows = [r for s in args.splits for r in evaluate_split(codec, s, args.stride, args.cache_dir)]
    table = markdown_table(rows)
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"model": str(args.model), "stride": args.stride, "rows": rows}, indent=1)
            + "\n"
        )
        args.out.with_suffix(".md").write_text(table)
        print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    main()
