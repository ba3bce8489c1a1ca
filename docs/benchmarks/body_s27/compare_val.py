import json, sys
base = json.load(open('docs/benchmarks/body_s27/committed.json'))
cand = json.load(open(sys.argv[1]))
rows = sys.argv[2:]
diffs = []
for row in rows:
    for reg in ("cone90", "camera", "random35", "random70"):
        b = base['by_regime'][reg]['rows'][row]; c = cand['by_regime'][reg]['rows'][row]
        d = c['mpjpe_cm'] - b['mpjpe_cm']; diffs.append(d)
        print(f"{row:22s} {reg:9s} {b['mpjpe_cm']:.3f} -> {c['mpjpe_cm']:.3f} ({d:+.3f})  jitter x truth {b['jitter']/b['jitter_gt']:.2f} -> {c['jitter']/c['jitter_gt']:.2f}  hand PE {b['hand_pe_cm']:.2f} -> {c['hand_pe_cm']:.2f}")
print(f"mean change {sum(diffs)/len(diffs):+.4f}, worst {max(diffs):+.4f}")
