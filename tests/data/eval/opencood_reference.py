#!/usr/bin/env python3
"""Independent reference for the C++ evaluation (tests/eval/test_eval_fixture.cpp, tests/cli/eval_smoke.sh).

A pure-Python re-implementation (standard library only: no numpy, no shapely) of OpenCOOD's
opencood/utils/eval_utils.py:
  - caluclate_tp_fp: per frame, detections in descending score order; each one is compared with the
    ground-truth polygons NOT yet matched; FP if none is left or max IoU < threshold, else TP and
    that ground truth (first argmax) is removed;
  - calculate_ap: TP/FP lists of all frames either concatenated frame by frame (OpenCOOD's original
    eval_utils, "per_frame") or re-sorted by score over all frames (the newer global_sort_detections
    variant, "global"); cumulative sums; recall = TP/gt_total, precision = TP/(TP+FP);
  - voc_ap: VOC 2010 all-point interpolation.
The BEV IoU of two rotated rectangles is polygon intersection area / union area (what OpenCOOD's
common_utils.compute_iou does with shapely), computed here with our own Sutherland-Hodgman
clipping and the shoelace formula.

Usage:
  python3 opencood_reference.py --generate   # (re)writes pred.json and gt.json (seeded), then expected.json
  python3 opencood_reference.py              # recomputes expected.json from pred.json and gt.json
  python3 opencood_reference.py --check OUT.json   # compares an `lde eval --json` output with expected.json
"""

import json
import math
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
IOUS = (0.3, 0.5, 0.7)
BANDS = (("0-30m", 0.0, 30.0), ("30-50m", 30.0, 50.0), ("50m+", 50.0, float("inf")))


# ----------------------------------------------------------------------------------------------
# Geometry

def corners(b):
    """BEV corners of box dict b, counter-clockwise."""
    c, s = math.cos(b["yaw"]), math.sin(b["yaw"])
    hl, hw = b["l"] / 2.0, b["w"] / 2.0
    out = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        dx, dy = sx * hl, sy * hw
        out.append((b["x"] + c * dx - s * dy, b["y"] + s * dx + c * dy))
    return out


def area(poly):
    n = len(poly)
    return 0.5 * sum(poly[i][0] * poly[(i + 1) % n][1] - poly[(i + 1) % n][0] * poly[i][1] for i in range(n))


def clip(subject, clipper):
    """Sutherland-Hodgman: the part of convex `subject` inside convex counter-clockwise `clipper`."""
    out = list(subject)
    for i in range(len(clipper)):
        if not out:
            break
        ax, ay = clipper[i]
        bx, by = clipper[(i + 1) % len(clipper)]

        def side(p):
            return (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax)

        def cut(p, q):
            sp, sq = side(p), side(q)
            t = sp / (sp - sq)
            return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))

        inp, out = out, []
        for j in range(len(inp)):
            p, q = inp[j], inp[(j + 1) % len(inp)]
            if side(p) >= 0:
                out.append(p)
                if side(q) < 0:
                    out.append(cut(p, q))
            elif side(q) >= 0:
                out.append(cut(p, q))
    return out


def bev_iou(a, b):
    pa, pb = corners(a), corners(b)
    aa, ab = abs(area(pa)), abs(area(pb))
    if aa <= 0 or ab <= 0:
        return 0.0
    inter_poly = clip(pa, pb)
    inter = max(0.0, area(inter_poly)) if len(inter_poly) >= 3 else 0.0
    union = aa + ab - inter
    return inter / union if union > 0 else 0.0


# ----------------------------------------------------------------------------------------------
# OpenCOOD's protocol

def caluclate_tp_fp(dets, gts, thr, stat):
    order = sorted(range(len(dets)), key=lambda i: -dets[i]["score"])
    remaining = list(gts)
    tp, fp = [], []
    for i in order:
        ious = [bev_iou(dets[i], g) for g in remaining]
        if not remaining or max(ious) < thr:
            fp.append(1)
            tp.append(0)
            continue
        fp.append(0)
        tp.append(1)
        remaining.pop(ious.index(max(ious)))
    stat["score"] += [dets[i]["score"] for i in order]
    stat["tp"] += tp
    stat["fp"] += fp
    stat["gt"] += len(gts)


def voc_ap(rec, prec):
    mrec = [0.0] + list(rec) + [1.0]
    mpre = [0.0] + list(prec) + [0.0]
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    ap = 0.0
    for i in range(1, len(mrec)):
        if mrec[i] != mrec[i - 1]:
            ap += (mrec[i] - mrec[i - 1]) * mpre[i]
    return ap


def calculate_ap(stat, global_sort):
    tp, fp = list(stat["tp"]), list(stat["fp"])
    if global_sort:
        order = sorted(range(len(tp)), key=lambda i: -stat["score"][i])
        tp = [tp[i] for i in order]
        fp = [fp[i] for i in order]
    if stat["gt"] == 0:
        return None  # OpenCOOD divides by zero here; we report "undefined"
    ctp = cfp = 0
    rec, prec = [], []
    for t, f in zip(tp, fp):
        ctp += t
        cfp += f
        rec.append(ctp / stat["gt"])
        prec.append(ctp / (ctp + cfp))
    return voc_ap(rec, prec)


def evaluate(pairs, global_sort):
    """pairs: list of (dets, gts) per frame. Returns {ap30, ap50, ap70, recall30, precision30, ...}."""
    out = {}
    for thr in IOUS:
        stat = {"tp": [], "fp": [], "gt": 0, "score": []}
        for dets, gts in pairs:
            caluclate_tp_fp(dets, gts, thr, stat)
        key = str(int(round(thr * 100)))
        out["ap" + key] = calculate_ap(stat, global_sort)
        n_tp, n_det = sum(stat["tp"]), len(stat["tp"])
        out["recall" + key] = n_tp / stat["gt"] if stat["gt"] else None
        out["precision" + key] = n_tp / n_det if n_det else None
    return out


def in_band(b, lo, hi):
    d = math.hypot(b["x"], b["y"])
    return lo <= d < hi


def reference(pred, gt):
    pred_frames = {(f["sequence"], f["index"]): f["boxes"] for f in pred["frames"]}
    pairs = [(pred_frames.get((f["sequence"], f["index"]), []), f["boxes"]) for f in gt["frames"]]
    result = {
        "global": evaluate(pairs, True),
        "per_frame": evaluate(pairs, False),
        "bands": {},
        "n_gt": sum(len(g) for _, g in pairs),
        "n_detections": sum(len(d) for d, _ in pairs),
    }
    for name, lo, hi in BANDS:
        sub = [([d for d in ds if in_band(d, lo, hi)], [g for g in gs if in_band(g, lo, hi)]) for ds, gs in pairs]
        result["bands"][name] = evaluate(sub, True)
        result["bands"][name]["n_gt"] = sum(len(g) for _, g in sub)
    return result


# ----------------------------------------------------------------------------------------------
# Fixture generation (seeded; only needed to rebuild pred.json / gt.json)

def generate():
    rng = random.Random(20240611)
    gt_frames, pred_frames, scores = [], [], set()

    def score():
        while True:
            s = round(rng.uniform(0.05, 0.99), 6)
            if s not in scores:  # distinct scores: the result does not depend on tie order
                scores.add(s)
                return s

    for k in range(24):
        seq, idx = "seq%d" % (k // 8), (k % 8) * 5
        n = 0 if k in (3, 17) else rng.randint(1, 9)
        gts = []
        for _ in range(n):
            r, a = rng.uniform(3, 70), rng.uniform(-math.pi, math.pi)
            gts.append({"x": round(r * math.cos(a), 4), "y": round(r * math.sin(a), 4),
                        "z": round(rng.uniform(-1.9, -0.6), 4), "l": round(rng.uniform(3.6, 5.2), 3),
                        "w": round(rng.uniform(1.6, 2.1), 3), "h": round(rng.uniform(1.4, 1.9), 3),
                        "yaw": round(rng.uniform(-math.pi, math.pi), 5), "class": "vehicle"})
        dets = []
        for g in gts:
            if rng.random() < 0.2:
                continue  # missed
            for _ in range(2 if rng.random() < 0.15 else 1):  # sometimes a duplicate
                q = rng.choice([0.1, 0.25, 0.5, 1.0])  # localisation error, metres
                d = dict(g)
                d["x"] = round(g["x"] + rng.gauss(0, q), 4)
                d["y"] = round(g["y"] + rng.gauss(0, q), 4)
                d["l"] = round(g["l"] * rng.uniform(0.85, 1.15), 3)
                d["w"] = round(g["w"] * rng.uniform(0.85, 1.15), 3)
                d["yaw"] = round(g["yaw"] + rng.gauss(0, 0.08), 5)
                d["score"] = score()
                dets.append(d)
        for _ in range(rng.randint(0, 3)):  # false positives
            r, a = rng.uniform(3, 70), rng.uniform(-math.pi, math.pi)
            dets.append({"x": round(r * math.cos(a), 4), "y": round(r * math.sin(a), 4), "z": -1.0,
                         "l": 4.3, "w": 1.8, "h": 1.6, "yaw": round(rng.uniform(-3, 3), 5),
                         "score": score(), "class": "vehicle"})
        rng.shuffle(dets)
        gt_frames.append({"sequence": seq, "index": idx, "boxes": gts})
        if k not in (5, 20):  # frames 5 and 20: no prediction entry at all (= no detections)
            pred_frames.append({"sequence": seq, "index": idx, "boxes": dets, "model": "fixture"})
    head = {"format": "lde-detections", "version": 1, "coordinates": "learner"}
    with open(os.path.join(HERE, "gt.json"), "w") as f:
        json.dump(dict(head, frames=gt_frames, note="fixture ground truth"), f, indent=1)
    with open(os.path.join(HERE, "pred.json"), "w") as f:
        json.dump(dict(head, frames=pred_frames), f, indent=1)


def check(path, expected):
    """Compares an `lde eval --json` output with the reference; exits 1 on disagreement > 1e-9."""
    with open(path) as f:
        got = json.load(f)
    mode = "per_frame" if got["protocol"]["sort"] == "per-frame" else "global"
    bad = []

    def cmp(name, a, b):
        if (a is None) != (b is None) or (a is not None and abs(a - b) > 1e-9):
            bad.append("%s: lde %r, reference %r" % (name, a, b))

    for k, v in expected[mode].items():
        cmp(k, got.get(k), v)
    if mode == "global":
        for band in got["bands"]:
            for k, v in expected["bands"][band["name"]].items():
                cmp(band["name"] + "." + k, band.get(k), v)
    if bad:
        print("\n".join(bad))
        sys.exit(1)
    print("agrees with the reference (%s sort)" % mode)


def main():
    if "--generate" in sys.argv:
        generate()
    expected_path = os.path.join(HERE, "expected.json")
    if "--check" in sys.argv:
        with open(expected_path) as f:
            check(sys.argv[sys.argv.index("--check") + 1], json.load(f))
        return
    with open(os.path.join(HERE, "pred.json")) as f:
        pred = json.load(f)
    with open(os.path.join(HERE, "gt.json")) as f:
        gt = json.load(f)
    with open(expected_path, "w") as f:
        json.dump(reference(pred, gt), f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
