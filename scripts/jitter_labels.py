#!/usr/bin/env python3
"""Perturb a detections JSON (docs/formats.md) to mimic collaborative-perception errors.

Used for the FoV-filter measurement in docs/results.md: ground-truth boxes seen by any agent,
optionally jittered, stand in for CP pseudo labels until a trained CP model exists.

  scripts/jitter_labels.py IN.json OUT.json [--pos-sigma M] [--size-sigma F] [--yaw-sigma RAD]
                           [--seed S] [--score S]

Every box gets `score` (kept if present, else --score) so `lde eval --pred` accepts the set.
Position noise is Gaussian in x and y (σ metres), size noise multiplies l, w, h by N(1, σ)
(clamped to >= 0.2), yaw noise is Gaussian (σ radians). Extra keys are kept. Standard library only.
"""
import argparse
import json
import math
import os
import random
import sys
import tempfile


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inp")
    p.add_argument("out")
    p.add_argument("--pos-sigma", type=float, default=0.0, help="σ of x/y noise, m (default 0)")
    p.add_argument("--size-sigma", type=float, default=0.0, help="σ of the l/w/h factor (default 0)")
    p.add_argument("--yaw-sigma", type=float, default=0.0, help="σ of yaw noise, rad (default 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score", type=float, default=1.0, help="score for boxes without one (default 1)")
    a = p.parse_args()
    for name in ("pos_sigma", "size_sigma", "yaw_sigma"):
        v = getattr(a, name)
        if not (v >= 0 and math.isfinite(v)):
            print(f"jitter_labels: --{name.replace('_', '-')} must be finite and >= 0, got {v}", file=sys.stderr)
            return 2
    with open(a.inp) as f:
        doc = json.load(f)
    if doc.get("format") != "lde-detections":
        print(f"jitter_labels: {a.inp}: not an lde-detections file", file=sys.stderr)
        return 3
    rng = random.Random(a.seed)
    for frame in doc["frames"]:
        for b in frame["boxes"]:
            b.setdefault("score", a.score)
            if a.pos_sigma > 0:
                b["x"] += rng.gauss(0.0, a.pos_sigma)
                b["y"] += rng.gauss(0.0, a.pos_sigma)
            if a.size_sigma > 0:
                for k in ("l", "w", "h"):
                    b[k] = max(0.2, b[k] * rng.gauss(1.0, a.size_sigma))
            if a.yaw_sigma > 0:
                y = b["yaw"] + rng.gauss(0.0, a.yaw_sigma)
                b["yaw"] = (y + math.pi) % (2 * math.pi) - math.pi
    doc["jitter"] = {"source": a.inp, "pos_sigma_m": a.pos_sigma, "size_sigma": a.size_sigma,
                     "yaw_sigma_rad": a.yaw_sigma, "seed": a.seed}
    d = os.path.dirname(os.path.abspath(a.out))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".jitter.")
    with os.fdopen(fd, "w") as f:
        json.dump(doc, f, indent=1)
    os.replace(tmp, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
