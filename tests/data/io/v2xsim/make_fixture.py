#!/usr/bin/env python3
"""Writes the hand-made V2X-Sim 2.0 fixture: nuScenes-schema tables (schema_nuscenes.md) in
v2.0-mini/, sweeps/LIDAR_TOP_id_<k>/*.pcd.bin as float32 x, y, z, intensity, ring. Agent 0 is
the RSU. tests/io/test_v2xsim.cpp checks the values chosen here."""
import json, math, os, struct

def quat_z(yaw):
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]

def quat_y(a):
    return [math.cos(a / 2), 0.0, math.sin(a / 2), 0.0]

def qmul(a, b):
    w1, x1, y1, z1 = a; w2, x2, y2, z2 = b
    return [w1*w2 - x1*x2 - y1*y2 - z1*z2, w1*x2 + x1*w2 + y1*z2 - z1*y2,
            w1*y2 - x1*z2 + y1*w2 + z1*x2, w1*z2 + x1*y2 - y1*x2 + z1*w2]

def rot(q, v):
    qc = [q[0], -q[1], -q[2], -q[3]]
    return qmul(qmul(q, [0.0] + list(v)), qc)[1:]

def inv_apply(q, t, p):  # sensor point of world p for pose (q, t)
    qc = [q[0], -q[1], -q[2], -q[3]]
    return rot(qc, [a - b for a, b in zip(p, t)])

def compose(q1, t1, q2, t2):  # (q1, t1) ∘ (q2, t2)
    return qmul(q1, q2), [a + b for a, b in zip(rot(q1, t2), t1)]

tables = {n: [] for n in ["scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
                          "sample_annotation", "instance", "category", "log", "attribute", "visibility"]}
for k in range(3):
    tables["sensor"].append({"token": "sensor_lidar_%d" % k, "channel": "LIDAR_TOP_id_%d" % k, "modality": "lidar"})
tables["sensor"].append({"token": "sensor_cam_1", "channel": "CAM_FRONT_id_1", "modality": "camera"})
# Calibrations (sensor → ego): agent 1 lidar yawed 90° (x right, as nuScenes' LIDAR_TOP), agent 2
# plain, RSU (agent 0) pitched 10° down at 5 m.
calib = {0: (quat_y(math.radians(10)), [0.0, 0.0, 5.0]), 1: (quat_z(math.pi / 2), [0.5, 0.0, 1.7]),
         2: ([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.8])}
for k, (q, t) in calib.items():
    tables["calibrated_sensor"].append({"token": "cs_%d" % k, "sensor_token": "sensor_lidar_%d" % k,
                                        "translation": t, "rotation": q, "camera_intrinsic": []})
tables["calibrated_sensor"].append({"token": "cs_cam_1", "sensor_token": "sensor_cam_1", "translation": [1, 0, 1.5],
                                    "rotation": [1, 0, 0, 0], "camera_intrinsic": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})
cats = ["vehicle.car", "human.pedestrian.adult", "vehicle.bicycle", "movable_object.barrier", "vehicle.truck"]
for c in cats:
    tables["category"].append({"token": "cat_" + c, "name": c, "description": ""})
instances = [("inst_carA", "vehicle.car"), ("inst_ped", "human.pedestrian.adult"), ("inst_bike", "vehicle.bicycle"),
             ("inst_barrier", "movable_object.barrier"), ("inst_body1", "vehicle.car"), ("inst_body2", "vehicle.truck")]
for tok, c in instances:
    tables["instance"].append({"token": tok, "category_token": "cat_" + c, "nbr_annotations": 1,
                               "first_annotation_token": "", "last_annotation_token": ""})

# Agent ego poses per sample (yaw about z), and annotations (centre, [w, l, h], yaw).
samples = [
    ("s1_0", "scene_1", 0, 1000000, {0: ((115.0, 40.0, 0.0), 0.0), 1: ((100.0, 50.0, 0.0), math.radians(30)),
                                     2: ((130.0, 55.0, 0.0), math.radians(-60))}),
    ("s1_1", "scene_1", 1, 1200000, {1: ((101.0, 50.5, 0.0), math.radians(30)),
                                     2: ((129.0, 56.0, 0.0), math.radians(-60))}),
    ("s2_0", "scene_2", 0, 5000000, {1: ((0.0, 0.0, 0.0), 0.0)}),
]
ann = {
    "s1_0": [("inst_carA", (110.0, 52.0, 0.8), (1.9, 4.5, 1.6), 0.4), ("inst_ped", (105.0, 45.0, 0.9), (0.6, 0.5, 1.8), -1.0),
             ("inst_bike", (95.0, 58.0, 0.8), (0.7, 1.8, 1.6), 2.5), ("inst_barrier", (99.0, 40.0, 0.5), (0.3, 2.0, 1.0), 0.0),
             ("inst_body1", (100.2, 50.1, 0.75), (1.9, 4.4, 1.5), math.radians(30)),
             ("inst_body2", (130.0, 55.0, 1.0), (2.4, 7.0, 2.0), math.radians(-60)),
             ("inst_carA", (110.0, 52.0, 0.8), (1.9, 4.5, 1.6), 0.4)],  # duplicate row: one box per instance
    "s1_1": [("inst_carA", (111.0, 52.5, 0.8), (1.9, 4.5, 1.6), 0.4)],
    "s2_0": [],
}
points = {  # world points per (sample, agent): inside car A, the pedestrian, and far away
    ("s1_0", 1): [((110.0, 52.0, 0.8), 0.5, 3), ((110.5, 52.3, 1.0), 0.25, 7), ((140.0, 10.0, 0.2), 1.0, 1)],
    ("s1_0", 2): [((110.0, 52.0, 0.8), 0.75, 0), ((105.0, 45.0, 0.9), 0.1, 2)],
    ("s1_0", 0): [((105.0, 45.0, 0.9), 0.3, 9), ((float("nan"), 0.0, 0.0), 0.0, 0)],
    ("s1_1", 1): [((111.0, 52.5, 0.8), 0.5, 3)],
    ("s1_1", 2): [],
    ("s2_0", 1): [((3.0, 1.0, -1.0), 0.2, 4)],
}
tables["scene"] = [{"token": "scene_tok_1", "name": "scene_1", "description": "", "log_token": "log",
                    "nbr_samples": 2, "first_sample_token": "s1_0", "last_sample_token": "s1_1"},
                   {"token": "scene_tok_2", "name": "scene_2", "description": "", "log_token": "log",
                    "nbr_samples": 1, "first_sample_token": "s2_0", "last_sample_token": "s2_0"}]
order = {"scene_1": ["s1_0", "s1_1"], "scene_2": ["s2_0"]}
for tok, scene, idx, ts, agents in samples:
    seq = order[scene]
    i = seq.index(tok)
    tables["sample"].append({"token": tok, "timestamp": ts, "scene_token": "scene_tok_" + scene[-1],
                             "prev": seq[i - 1] if i > 0 else "", "next": seq[i + 1] if i + 1 < len(seq) else ""})
    for k, (t, yaw) in agents.items():
        ego_tok = "ego_%s_%d" % (tok, k)
        tables["ego_pose"].append({"token": ego_tok, "timestamp": ts, "translation": list(t), "rotation": quat_z(yaw)})
        fname = "sweeps/LIDAR_TOP_id_%d/%s_%06d.pcd.bin" % (k, scene, idx)
        tables["sample_data"].append({"token": "sd_%s_%d" % (tok, k), "sample_token": tok, "ego_pose_token": ego_tok,
                                      "calibrated_sensor_token": "cs_%d" % k, "timestamp": ts, "fileformat": "pcd",
                                      "is_key_frame": True, "height": 0, "width": 0, "filename": fname,
                                      "prev": "", "next": ""})
        qs, tsns = compose(quat_z(yaw), list(t), *calib[k])
        os.makedirs(os.path.dirname(fname), exist_ok=True)
        with open(fname, "wb") as f:
            for p, inten, ring in points[(tok, k)]:
                s = inv_apply(qs, tsns, p) if not math.isnan(p[0]) else [float("nan"), 0.0, 0.0]
                f.write(struct.pack("<5f", s[0], s[1], s[2], inten, ring))
    if tok == "s1_0":  # a camera frame and a non-key-frame sweep: both ignored
        tables["sample_data"].append({"token": "sd_cam", "sample_token": tok, "ego_pose_token": "ego_s1_0_1",
                                      "calibrated_sensor_token": "cs_cam_1", "timestamp": ts, "fileformat": "jpg",
                                      "is_key_frame": True, "filename": "samples/CAM_FRONT_id_1/x.jpg", "prev": "", "next": ""})
        tables["sample_data"].append({"token": "sd_sweep", "sample_token": tok, "ego_pose_token": "ego_s1_0_1",
                                      "calibrated_sensor_token": "cs_1", "timestamp": ts + 50000, "fileformat": "pcd",
                                      "is_key_frame": False, "filename": "sweeps/LIDAR_TOP_id_1/missing.pcd.bin",
                                      "prev": "", "next": ""})
    for j, (inst, c, wlh, yaw) in enumerate(ann[tok]):
        tables["sample_annotation"].append({"token": "ann_%s_%d" % (tok, j), "sample_token": tok, "instance_token": inst,
                                            "visibility_token": "", "attribute_tokens": [], "translation": list(c),
                                            "size": list(wlh), "rotation": quat_z(yaw), "prev": "", "next": "",
                                            "num_lidar_pts": 0, "num_radar_pts": 0})
os.makedirs("v2.0-mini", exist_ok=True)
for name, rows in tables.items():
    with open("v2.0-mini/%s.json" % name, "w") as f:
        json.dump(rows, f, indent=1)
