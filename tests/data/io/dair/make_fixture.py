#!/usr/bin/env python3
"""Writes the hand-made DAIR-V2X-C fixture (layout and keys from the DAIR-V2X devkit's
data/README.md; corner order of world_8_points from the devkit's get_3d_8points). Re-run to
regenerate; tests/io/test_dair.cpp checks the values chosen here."""
import json, math, os

def rz(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]

def mul(R, v):
    return [sum(R[i][k] * v[k] for k in range(3)) for i in range(3)]

def matmul(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]

def transpose(R):
    return [[R[j][i] for j in range(3)] for i in range(3)]

def corners(c, l, w, h, yaw):  # devkit get_3d_8points, bottom centre = c - h/2
    xs = [l/2, l/2, -l/2, -l/2, l/2, l/2, -l/2, -l/2]
    ys = [w/2, -w/2, -w/2, w/2, w/2, -w/2, -w/2, w/2]
    zs = [0, 0, 0, 0, h, h, h, h]
    R = rz(yaw)
    return [[a + b for a, b in zip(mul(R, [xs[i], ys[i], zs[i]]), [c[0], c[1], c[2] - h/2])] for i in range(8)]

def dump(path, obj):
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)

def pcd(path, pts):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\n"
                "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH %d\nHEIGHT 1\n"
                "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n" % (len(pts), len(pts)))
        for p in pts:
            f.write("%.9g %.9g %.9g %.9g\n" % tuple(p))

# Vehicle: lidar_to_novatel = Rz(90°), t (0.5, 0, 1.5); novatel_to_world = Rz(30°), t (1000, 2000, 10).
R_ln, t_ln = rz(math.pi / 2), [0.5, 0.0, 1.5]
R_nw, t_nw = rz(math.pi / 6), [1000.0, 2000.0, 10.0]
R_v = matmul(R_nw, R_ln)
t_v = [a + b for a, b in zip(mul(R_nw, t_ln), t_nw)]
# Infrastructure: virtuallidar_to_world = Rz(-90°), t (1030, 1990, 16); relative_error (9, 9);
# the cooperative entries of frames 10 and 20 carry system_error_offset (0.5, -0.25), frame 11 none.
R_i, t_i = rz(-math.pi / 2), [1030.0, 1990.0, 16.0]

def to_lidar(R, t, p):
    return mul(transpose(R), [a - b for a, b in zip(p, t)])

A = dict(c=[1012.0, 2004.0, 10.8], l=4.5, w=1.9, h=1.6, yaw=0.6)     # Car
B = dict(c=[1025.0, 1995.0, 11.5], l=9.0, w=2.6, h=3.0, yaw=-2.0)    # Truck
coop_label = [
    {"type": "Car", "world_8_points": corners(**A),
     "3d_dimensions": {"h": A["h"], "w": A["w"], "l": A["l"]}, "3d_location": dict(zip("xyz", A["c"]))},
    {"type": "Truck", "world_8_points": corners(**B),
     "3d_dimensions": {"h": B["h"], "w": B["w"], "l": B["l"]}, "3d_location": dict(zip("xyz", B["c"]))},
    {"type": "TrafficCone", "world_8_points": corners([1001.0, 2001.0, 10.3], 0.3, 0.3, 0.6, 0.0)},
]
t_i_off = [t_i[0] + 0.5, t_i[1] - 0.25, t_i[2]]
vpts = [to_lidar(R_v, t_v, A["c"]) + [37.0], to_lidar(R_v, t_v, [1012.5, 2004.2, 10.5]) + [255.0],
        [60.0, 0.0, -1.0, 0.0]]
ipts = [to_lidar(R_i, t_i_off, B["c"]) + [12.0], to_lidar(R_i, t_i_off, A["c"]) + [200.0]]

root = "."
coop_info, veh_info, inf_info = [], [], []
for vid, iid, batch, offset in [(10, 1010, "7", True), (11, 1011, "7", False), (20, 1020, "3", True)]:
    v, i = "%06d" % vid, "%06d" % iid
    e = {"vehicle_image_path": "vehicle-side/image/%s.jpg" % v,
         "vehicle_pointcloud_path": "vehicle-side/velodyne/%s.pcd" % v,
         "infrastructure_image_path": "infrastructure-side/image/%s.jpg" % i,
         "infrastructure_pointcloud_path": "infrastructure-side/velodyne/%s.pcd" % i,
         "cooperative_label_path": "cooperative/label_world/%s.json" % v}
    if offset:
        e["system_error_offset"] = {"delta_x": 0.5, "delta_y": -0.25}
    coop_info.append(e)
    veh_info.append({"image_path": "image/%s.jpg" % v, "image_timestamp": str(1626155123882356 + vid * 100000),
                     "pointcloud_path": "velodyne/%s.pcd" % v,
                     "pointcloud_timestamp": str(1626155123880000 + vid * 100000),
                     "label_lidar_path": "label/lidar/%s.json" % v, "label_camera_path": "label/camera/%s.json" % v,
                     "calib_lidar_to_camera_path": "calib/lidar_to_camera/%s.json" % v,
                     "calib_lidar_to_novatel_path": "calib/lidar_to_novatel/%s.json" % v,
                     "calib_novatel_to_world_path": "calib/novatel_to_world/%s.json" % v,
                     "calib_camera_intrinsic_path": "calib/camera_intrinsic/%s.json" % v,
                     "batch_id": batch, "intersection_loc": "yizhuang06",
                     "batch_start_id": v, "batch_end_id": v})
    inf_info.append({"image_path": "image/%s.jpg" % i, "pointcloud_path": "velodyne/%s.pcd" % i,
                     "pointcloud_timestamp": str(1626155123870000 + vid * 100000),
                     "label_lidar_path": "label/virtuallidar/%s.json" % i,
                     "calib_virtuallidar_to_world_path": "calib/virtuallidar_to_world/%s.json" % i,
                     "calib_camera_intrinsic_path": "calib/camera_intrinsic/%s.json" % i,
                     "batch_id": batch, "intersection_loc": "yizhuang06"})
    dump("vehicle-side/calib/lidar_to_novatel/%s.json" % v,
         {"transform": {"rotation": R_ln, "translation": [[x] for x in t_ln]}})
    dump("vehicle-side/calib/novatel_to_world/%s.json" % v,
         {"rotation": R_nw, "translation": [[x] for x in t_nw]})
    dump("infrastructure-side/calib/virtuallidar_to_world/%s.json" % i,
         {"rotation": R_i, "translation": t_i, "relative_error": {"delta_x": 9.0, "delta_y": 9.0}})
    dump("cooperative/label_world/%s.json" % v, coop_label if vid == 10 else coop_label[:1])
    dump("vehicle-side/label/lidar/%s.json" % v,
         [{"type": "Pedestrian", "truncated_state": 0, "occluded_state": 0,
           "3d_dimensions": {"h": 1.7, "w": 0.6, "l": 0.5}, "3d_location": {"x": 8.0, "y": -2.0, "z": -0.9},
           "rotation": 0.25},
          {"type": "Van", "3d_dimensions": {"h": "2.1", "w": "2.0", "l": "5.1"},
           "3d_location": {"x": "-6.5", "y": "3.0", "z": "-0.7"}, "rotation": "-1.2"}])
    dump("infrastructure-side/label/virtuallidar/%s.json" % i,
         [{"type": "Motorcyclist", "3d_dimensions": {"h": 1.6, "w": 0.7, "l": 1.9},
           "3d_location": {"x": 20.0, "y": 4.0, "z": -5.2}, "rotation": 3.0}])
    pcd("vehicle-side/velodyne/%s.pcd" % v, vpts)
    pcd("infrastructure-side/velodyne/%s.pcd" % i, ipts)
dump("cooperative/data_info.json", coop_info)
dump("vehicle-side/data_info.json", veh_info)
dump("infrastructure-side/data_info.json", inf_info)
dump("split.json", {"cooperative_split": {"train": ["000010", "000020"], "val": ["000011"], "test": []}})
