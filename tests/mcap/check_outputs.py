#!/usr/bin/env python3
"""Reads every output of `eepnet calibrate --out DIR` back with independent code (scipy's
Rotation, numpy, PyYAML, xml.etree) and checks that each gives the same LiDAR -> camera transform
as calibration.json's `T_lidar_to_camera`, and the same frame names.

    check_outputs.py DIR

Prints one JSON object: the transform each format gives (4 x 4, row-major) and the largest
deviation of each from calibration.json's; exits 1 when one deviates by more than 1e-6 (the text
formats carry 9 decimals) or a frame name differs.
"""

import json
import sys
import xml.etree.ElementTree as ET

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

TOL = 1e-6


def pose(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def main():
    d = sys.argv[1]
    with open(f"{d}/calibration.json") as f:
        cal = json.load(f)
    t = np.array(cal["T_lidar_to_camera"], dtype=float).reshape(4, 4)
    inv = np.array(cal["T_camera_to_lidar"], dtype=float).reshape(4, 4)
    lidar, camera = cal["lidar_frame"], cal["camera_frame"]
    problems = []
    got = {"json_inverse": np.linalg.inv(inv)}

    # URDF: the camera in the LiDAR frame, rpy = fixed-axis x-y-z (scipy's lower-case "xyz").
    joint = ET.parse(f"{d}/calibration.urdf").getroot()
    if joint.find("parent").get("link") != lidar or joint.find("child").get("link") != camera:
        problems.append("URDF parent/child links")
    o = joint.find("origin")
    xyz = [float(v) for v in o.get("xyz").split()]
    rpy = [float(v) for v in o.get("rpy").split()]
    got["urdf"] = np.linalg.inv(pose(Rotation.from_euler("xyz", rpy).as_matrix(), xyz))

    # Autoware YAML: parent: child: {x, y, z, roll, pitch, yaw}.
    with open(f"{d}/calibration.yaml") as f:
        y = yaml.safe_load(f)
    e = y[lidar][camera]
    r = Rotation.from_euler("xyz", [e["roll"], e["pitch"], e["yaw"]]).as_matrix()
    got["autoware_yaml"] = np.linalg.inv(pose(r, [e["x"], e["y"], e["z"]]))

    # tf: x y z qx qy qz qw parent child (child in parent).
    with open(f"{d}/tf.txt") as f:
        line = [ln for ln in f if ln.strip() and not ln.startswith("#")][-1].split()
    if line[7:] != [lidar, camera]:
        problems.append(f"tf frames {line[7:]}")
    v = [float(x) for x in line[:7]]
    got["tf"] = np.linalg.inv(pose(Rotation.from_quat(v[3:7]).as_matrix(), v[:3]))

    # KITTI: Tr_velo_to_cam, with P2 = [K | 0] and R0_rect = I.
    rows = {}
    with open(f"{d}/kitti_calib.txt") as f:
        for ln in f:
            k, vals = ln.split(":", 1)
            rows[k] = np.array([float(x) for x in vals.split()])
    tr = pose(rows["Tr_velo_to_cam"].reshape(3, 4)[:, :3], rows["Tr_velo_to_cam"][[3, 7, 11]])
    p2 = rows["P2"].reshape(3, 4)
    r0 = pose(rows["R0_rect"].reshape(3, 3), [0, 0, 0])
    k = cal["intrinsics"]
    kk = np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]])
    if np.abs(p2[:, :3] - kk).max() > TOL or np.abs(p2[:, 3]).max() > TOL:
        problems.append("KITTI P2 is not [K | 0]")
    got["kitti"] = r0 @ tr

    dev = {name: float(np.abs(m - t).max()) for name, m in got.items()}
    for name, v in dev.items():
        if not v <= TOL:
            problems.append(f"{name} deviates by {v:g}")
    if not Rotation.from_matrix(t[:3, :3]).magnitude() >= 0:
        problems.append("not a rotation")
    print(json.dumps({"deviation": dev, "problems": problems,
                      "transforms": {n: m.reshape(-1).tolist() for n, m in got.items()}}))
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
