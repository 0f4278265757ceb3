#!/usr/bin/env python3
"""Writes tiny_native/: a 2-frame native dataset (docs/formats.md) for the CLI smoke test.

Learner (agent 0) at world (100, 50) heading 90 degrees; a roadside unit (agent 3).
Objects, given in the learner's sensor frame (x forward, y left), with points per agent:
  id 1  (12, 3)   points [5, 2]   -> GT for every rule with K <= 5
  id 2  (25, -8)  points [0, 40]  -> GT only with --visible-to any, or --min-points 0
  id 3  (70, 0)   points [9, 9]   -> outside the BEV range (51.2 m): never GT
  id 4  (-6, 2)   pedestrian      -> not a vehicle: never GT
  id 5  (38, 26)  points [1, 0]   -> GT with K <= 1 (learner)
Frame 1 is the same scene with the objects moved 1 m forward.
"""
import json, math, os, struct

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "tiny_native")
YAW = math.pi / 2
LX, LY = 100.0, 50.0


def world_of(x, y):
    c, s = math.cos(YAW), math.sin(YAW)
    return LX + c * x - s * y, LY + s * x + c * y


def pose(x, y, z, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return [[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z]]


LIDAR = {"vertical_angles_deg": [2.0, -8.0, -15.0, -24.9], "azimuth_steps": 360, "horizontal_fov_deg": 360.0,
         "range_m": 100.0, "mount_height_m": 1.9, "range_noise_m": 0.02, "dropout": 0.0}
OBJECTS = [(1, "vehicle", "car", 12, 3, 0.3, [5, 2]), (2, "vehicle", "van", 25, -8, -1.2, [0, 40]),
           (3, "vehicle", "car", 70, 0, 0.0, [9, 9]), (4, "pedestrian", "pedestrian", -6, 2, 0.0, [30, 1]),
           (5, "vehicle", "truck", 38, 26, 2.5, [1, 0])]

frames = []
for k in range(2):
    d = os.path.join(ROOT, "frames", "s0", "%06d" % k)
    os.makedirs(d, exist_ok=True)
    agents = []
    for aid, kind, x, y, yaw, n in ((0, "vehicle", LX, LY, YAW, 3), (3, "infrastructure", 120.0, 60.0, 0.0, 2)):
        pts = [(1.0 + i, 0.5 * i, -1.0, 0.25 * i) for i in range(n)]
        with open(os.path.join(d, "agent_%d.bin" % aid), "wb") as f:
            for p in pts:
                f.write(struct.pack("<4f", *p))
        a = {"id": aid, "kind": kind, "T_world_from_sensor": pose(x, y, 1.9, yaw), "lidar": LIDAR, "points": n}
        if kind == "vehicle":
            a["box_world"] = {"x": x, "y": y, "z": 0.8, "l": 4.5, "w": 1.9, "h": 1.6, "yaw": yaw}
        agents.append(a)
    objects = []
    for oid, cls, typ, x, y, yaw, ppa in OBJECTS:
        wx, wy = world_of(x + k, y)
        objects.append({"id": oid, "class": cls, "type": typ,
                        "box_world": {"x": wx, "y": wy, "z": -1.0 + 1.9, "l": 4.4, "w": 1.9, "h": 1.6, "yaw": yaw + YAW},
                        "points_per_agent": ppa})
    doc = {"format": "lde-native-frame", "format_version": 1, "sequence": "s0", "index": k,
           "timestamp_s": 0.1 * k, "agents": agents, "objects": objects}
    with open(os.path.join(d, "frame.json"), "w") as f:
        json.dump(doc, f, indent=1)
    frames.append(k)

with open(os.path.join(ROOT, "dataset.yaml"), "w") as f:
    f.write("format: lde-native\nformat_version: 1\nname: \"tiny\"\ndomain: \"source\"\n"
            "bev_range: {x_min: -51.2, x_max: 51.2, y_min: -51.2, y_max: 51.2}\n"
            "attributes: {}\nsplits:\n  test:\n    sequences: [\"s0\"]\n"
            "frames:\n" + "".join("  - {sequence: \"s0\", index: %d}\n" % k for k in frames))

# Predictions for the smoke test: object 1 found in both frames, object 5 found in frame 0 only
# (slightly off), one false positive. Boxes in the learner frame.
pred = {"format": "lde-detections", "version": 1, "coordinates": "learner", "frames": []}
for k in range(2):
    boxes = [{"x": 12.0 + k, "y": 3.0, "z": -1.0, "l": 4.4, "w": 1.9, "h": 1.6, "yaw": 0.3, "score": 0.9 - 0.1 * k,
              "class": "vehicle"}]
    if k == 0:
        boxes.append({"x": 38.3, "y": 26.0, "z": -1.0, "l": 4.4, "w": 1.9, "h": 1.6, "yaw": 2.5, "score": 0.6,
                      "class": "vehicle"})
        boxes.append({"x": -20.0, "y": -20.0, "z": -1.0, "l": 4.4, "w": 1.9, "h": 1.6, "yaw": 0.0, "score": 0.7,
                      "class": "vehicle"})
    pred["frames"].append({"sequence": "s0", "index": k, "boxes": boxes})
with open(os.path.join(HERE, "tiny_pred.json"), "w") as f:
    json.dump(pred, f, indent=1)
