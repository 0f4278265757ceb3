#!/usr/bin/env python3
"""Mean box size (l, w, h) of every label set in an experiment store, beside the domain's ground
truth (the learner's objects in the adaptation frames): does a teacher trained on `source`
inherit its sizes? usage: label_sizes.py STORE..."""
import json, glob, os, sys, statistics as st

def mean_lwh(boxes):
    if not boxes: return None
    return tuple(st.fmean(b[k] for b in boxes) for k in ("l", "w", "h"))

for store in sys.argv[1:]:
    for f in sorted(glob.glob(os.path.join(store, "labels", "*", "labels.json"))):
        j = json.load(open(f))
        p = j["provenance"]
        boxes = [b for fr in j["frames"] for b in fr["boxes"]]
        strong = [b for b in boxes if b.get("score", 1.0) >= 0.5]
        m, ms = mean_lwh(boxes), mean_lwh(strong)
        opts = p.get("options", {})
        desc = f'{p.get("method")} {json.dumps(opts.get("sharing", {}).get("policy", ""))} fov={opts.get("fov_filter")}'
        fmt = lambda t: "—" if t is None else " × ".join(f"{x:.2f}" for x in t)
        print(f"{store.split('/')[-2]:>12} {desc:<40} n={len(boxes):5d} all {fmt(m)}   score≥0.5 {fmt(ms)} (n={len(strong)})")
