#!/usr/bin/env python3
"""Where the labels the FoV filter removes lie (issue 13, Table III): for LDE's label sets with and
without the filter on the reduced v2xsim adaptation split, each label matched (BEV centre within
2 m) to a simulated object, and that object's LiDAR points in the learner's scan.
usage: python3 scripts/analysis/fov_ablation.py STORE (an experiment store, e.g. of reduced.yaml)"""
import json, math, os, sys
from collections import Counter

store = sys.argv[1]
def what(kind, key): return json.load(open(f"{store}/{kind}/{key}/done.json"))["what"]
labels = {}
for key in os.listdir(f"{store}/labels"):
    w = what("labels", key)
    if w.get("method") == "lde" and w.get("sharing") == "greedy" and w.get("budget_ms") == 300:
        data = w["data"]
        if what("data", data)["preset"] == "v2xsim":
            labels[w["fov"]] = (key, data)
data = labels[True][1]
root = f"{store}/data/{data}/data/frames"

def objects(seq, idx):
    j = json.load(open(f"{root}/{seq}/{idx:06d}/frame.json"))
    T = j["agents"][0]["T_world_from_sensor"]
    out = []
    for o in j["objects"]:
        b = o["box_world"]
        dx, dy = b["x"] - T[0][3], b["y"] - T[1][3]
        # sensor frame: R^T (p - t)
        x = T[0][0] * dx + T[1][0] * dy
        y = T[0][1] * dx + T[1][1] * dy
        out.append((x, y, o["class"], o["points_per_agent"][0], max(o["points_per_agent"])))
    return out

def classify(key):
    c = Counter(); dist = Counter()
    lab = json.load(open(f"{store}/labels/{key}/labels.json"))
    for f in lab["frames"]:
        objs = objects(f["sequence"], f["index"])
        for b in f["boxes"]:
            if b.get("ignore"): continue
            best = min(objs, key=lambda o: (o[0] - b["x"]) ** 2 + (o[1] - b["y"]) ** 2, default=None)
            d = math.hypot(b["x"], b["y"])
            band = "0-30m" if d < 30 else "30-50m" if d < 50 else "50m+"
            if best is None or math.hypot(best[0] - b["x"], best[1] - b["y"]) > 2.0:
                k = "no object (a false CP box)"
            elif best[3] > 0:
                k = "object with learner points"
            elif best[4] > 0:
                k = "object seen only by another agent"
            else:
                k = "object seen by nobody"
            c[k] += 1; dist[(k, band)] += 1
    return c, dist

for fov in (True, False):
    c, dist = classify(labels[fov][0])
    n = sum(c.values())
    print(f"FoV filter {'on ' if fov else 'off'}: {n} labels")
    for k, v in c.most_common():
        bands = ", ".join(f"{b} {dist[(k, b)]}" for b in ("0-30m", "30-50m", "50m+"))
        print(f"  {k:36s} {v:5d} ({100 * v / n:4.1f} %)  [{bands}]")
