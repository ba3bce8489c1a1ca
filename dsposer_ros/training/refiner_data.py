"""What the body refiner learns from: the committed diffusion generator's bodies for prebuilt
generator windows (training/generator_data.py), under the settings it runs with.

    python -m dsposer_ros.training.refiner_data --data out/refine/train.npz \
        --out out/refine/train_generated.npz

Per window the generator's published body vector (N, T, 132, float16) under two settings, each
its own key: ``offline`` (the model's defaults: the evaluation's `dsposer` row) and ``live``
(config/live.yaml's generation: mean guidance, coupled draws, expected-code decoding, every window
afresh), both without the refiner. The refiner (training/body_refiner.py) is trained on both,
so it corrects either. Windows are generated in batches with one seeded rng per setting: the
file is reproducible.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dsposer_ros.inference.body_generator import load_body_generator
from dsposer_ros.inference.imputer import ImputedHands

SETTINGS = ("offline", "live")


def setting_options(setting: str) -> dict:
    """Generator options of a setting (live: from config/live.yaml, as the live evaluation),
    unrefined whatever the config says: the refiner learns from the generator's own bodies."""
    if setting == "offline":
        return {"refine": False}
    from dsposer_ros.evaluation.body_live import live_generation

    _, options = live_generation()
    return {**options, "refine": False}


def generated_bodies(
    generator_dir: Path, data: dict[str, np.ndarray], setting: str, batch: int, seed: int,
    progress: bool = True,
) -> np.ndarray:  # fmt: skip
    gen = load_body_generator(generator_dir, **setting_options(setting))
    rng = np.random.default_rng(seed)
    n = len(data["head"])
    out = np.empty((*data["head"].shape[:2], 132), dtype=np.float16)
    for i in tqdm(range(0, n, batch), desc=setting, unit="batch", disable=not progress):
        s = slice(i, i + batch)
        hands = ImputedHands(data["mean"][s], data["aleatoric"][s], data["epistemic"][s],
                             data["visible"][s])  # fmt: skip
        out[s] = gen.generate(data["head"][s], hands, data["offsets"][s].astype(np.float64),
                              rng).body  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="generator windows (.npz)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--generator", type=Path, default=Path("models/body_generator"))
    p.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    with np.load(args.data, allow_pickle=False) as f:
        data = {k: f[k] for k in ("head", "mean", "aleatoric", "epistemic", "visible", "offsets")}
    t0 = time.time()
    out = {s: generated_bodies(args.generator, data, s, args.batch, args.seed + i)
           for i, s in enumerate(args.settings)}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **out)
    print(f"{len(data['head'])} windows, settings {args.settings}, {time.time() - t0:.0f} s -> "
          f"{args.out}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
