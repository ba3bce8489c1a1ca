"""Session 27's rule cells: a candidate's val table against the committed models' (MPJPE cm).

    python docs/benchmarks/body_s27/compare_val.py CANDIDATE.json ROW [ROW ...]
"""

import json
import sys

REGIMES = ("cone90", "camera", "random35", "random70")


def main() -> None:
    base = json.load(open("docs/benchmarks/body_s27/committed.json"))
    cand = json.load(open(sys.argv[1]))
    diffs = []
    for row in sys.argv[2:]:
        for reg in REGIMES:
            b = base["by_regime"][reg]["rows"][row]
            c = cand["by_regime"][reg]["rows"][row]
            d = c["mpjpe_cm"] - b["mpjpe_cm"]
            diffs.append(d)
            jb, jc = b["jitter"] / b["jitter_gt"], c["jitter"] / c["jitter_gt"]
            print(f"{row:22s} {reg:9s} {b['mpjpe_cm']:.3f} -> {c['mpjpe_cm']:.3f} ({d:+.3f})  "
                  f"jitter x truth {jb:.2f} -> {jc:.2f}  "
                  f"hand PE {b['hand_pe_cm']:.2f} -> {c['hand_pe_cm']:.2f}")
    print(f"mean change {sum(diffs) / len(diffs):+.4f}, worst {max(diffs):+.4f}")


if __name__ == "__main__":
    main()
