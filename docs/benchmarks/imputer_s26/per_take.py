"""Per-take invisible-frame error of two 9-D imputers, test dataset-1 and held-out, cone / camera.

    mkdir OLD && for f in onnx json; do
        git show 3eb9e33:models/hand_imputer/hand_imputer.$f > OLD/hand_imputer.$f; done
    python docs/benchmarks/imputer_s26/per_take.py OLD models/hand_imputer > per_take_test.txt

(Session 27 made this a command: `dsposer imputer-by-take --model NEW --against OLD --out F.json`,
which groups windows by their whole take name.)

"never-seen window": frames of a hand that is not seen anywhere in its 40-frame window (the
network answers from the head alone); "anchored": the other invisible frames.
"""

import argparse
import sys

import numpy as np

from dsposer_ros.evaluation.generalisation import regime_visibility, run_imputer
from dsposer_ros.evaluation.imputation import load_subset
from dsposer_ros.inference.imputer import HandTrajectoryImputer


def position_error_cm(imp: HandTrajectoryImputer, head: np.ndarray, hands: np.ndarray,
                      vis: np.ndarray) -> np.ndarray:
    out = run_imputer(imp, head, hands, vis)
    return np.linalg.norm(out.mean[..., :3] - hands[..., :3], axis=-1) * 100


def main() -> None:
    args = argparse.Namespace(data="bandai", stride=20, cache_dir=None, max_windows=0)
    old, new = (HandTrajectoryImputer.from_directory(d) for d in sys.argv[1:3])
    for subset in ("test-dataset-1", "heldout"):
        w = load_subset(subset, new, args)
        for regime in ("cone90", "camera"):
            vis = regime_visibility(regime, w)
            err = {"old": position_error_cm(old, w.head, w.hands, vis),
                   "new": position_error_cm(new, w.head, w.hands, vis)}
            inv = ~vis
            never = inv.all(axis=1, keepdims=True) & inv
            print(f"\n{subset} {regime}: windows {len(w)}, invisible frames {inv.sum()}, "
                  f"in never-seen windows {never.sum()}")
            for k, e in err.items():
                print(f"  {k}: all {e[inv].mean():.2f}  never-seen window {e[never].mean():.2f}"
                      f"  anchored {e[inv & ~never].mean():.2f}")
            takes: dict[str, list[int]] = {}
            for i, t in enumerate(w.take):
                takes.setdefault("_".join(str(t).split("_")[1:3]), []).append(i)
            rows = []
            for name, idx in takes.items():
                m = inv[idx]
                if m.any():
                    a, b = err["old"][idx][m].mean(), err["new"][idx][m].mean()
                    rows.append((b - a, name, len(idx), int(m.sum()), a, b))
            rows.sort()
            for label, chosen in (("worst", rows[-5:]), ("best ", rows[:3])):
                for d, name, n, f, a, b in chosen:
                    print(f"   {label} {name:32s} windows {n:3d} frames {f:5d}  "
                          f"{a:6.2f} -> {b:6.2f} ({d:+.2f})")


if __name__ == "__main__":
    main()
