#!/usr/bin/env python3
"""Writes ROS 2 MCAP recordings from the real KITTI raw frames, with the reference writer
(`mcap-ros2-support`, not the project's code), for `tests/tests/calibrate.rs`.

    make_bag.py --drive ../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0005_sync --out DIR

writes into DIR:

- `drive_zstd.mcap`: zstd chunks; `/kitti/velo/pointcloud` (PointCloud2: float32 x y z
  intensity, point_step 16), `/kitti/camera_color_left/image_raw` (Image, bgr8),
  `/kitti/camera_color_left/camera_info` (plumb_bob, D = 0, K = P_rect_02's 3 x 3),
  `/tf_static` (base_link -> velo_link and base_link -> camera_color_left, so that the recorded
  LiDAR -> camera transform is a two-hop chain), and one extra image 5 s after the last sweep
  (unpaired). Image stamps are 3 ms after the sweeps'.
- `drive_plain.mcap`: uncompressed chunks; PointCloud2 with float32 x y z at 0, 4, 8, a float64
  `t` at 16, uint8 `reflectivity` (round(255 r)) at 24, point_step 32;
  `/kitti/camera_color_left/image_raw/compressed` (CompressedImage, JPEG quality 95); image
  stamps 20 ms after the sweeps'.
- `wrong_type.mcap`: the LiDAR topic carries sensor_msgs/msg/Image (2 frames).
- `fisheye.mcap`: CameraInfo with distortion_model `equidistant` (2 frames).
- `two_lidars.mcap`: two PointCloud2 topics (2 frames).
- `manifest.json`: per bag, its topics and per frame the source files, stamps, point count and
  image size.

Stamps: frame N of the drive at 1317000000 s + N x 0.1 s (the drive runs at 10 Hz; the shared
copy has no timestamps file). The recorded extrinsic is KITTI's (NOTES.md):
`[R_rect_00 | 0] [R | T]`, then camera 2's baseline from `P_rect_02`.
"""

import argparse
import io
import json
import os

import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer
from PIL import Image as PILImage

HEADER = """\
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

POINT_CLOUD2 = """\
std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: sensor_msgs/PointField
uint8 INT8    = 1
uint8 UINT8   = 2
uint8 INT16   = 3
uint8 UINT16  = 4
uint8 INT32   = 5
uint8 UINT32  = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8  datatype
uint32 count
""" + HEADER

IMAGE = """\
std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""" + HEADER

COMPRESSED_IMAGE = """\
std_msgs/Header header
string format
uint8[] data
""" + HEADER

CAMERA_INFO = """\
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9]  k
float64[9]  r
float64[12] p
uint32 binning_x
uint32 binning_y
RegionOfInterest roi
================================================================================
MSG: sensor_msgs/RegionOfInterest
uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
""" + HEADER

TF_MESSAGE = """\
geometry_msgs/TransformStamped[] transforms
================================================================================
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
Transform transform
================================================================================
MSG: geometry_msgs/Transform
Vector3 translation
Quaternion rotation
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""" + HEADER

T0 = 1317000000 * 10**9
LIDAR = "/kitti/velo/pointcloud"
CAM_NS = "/kitti/camera_color_left"
LIDAR_FRAME = "velo_link"
CAMERA_FRAME = "camera_color_left"


def read_calib(path):
    out = {}
    with open(path) as f:
        for line in f:
            if ":" not in line:
                continue
            k, v = line.split(":", 1)
            try:
                out[k.strip()] = np.array([float(x) for x in v.split()])
            except ValueError:
                pass
    return out


def velo_to_cam2(day):
    """KITTI's LiDAR -> rectified camera 2 transform, 4 x 4 (module doc)."""
    c2c = read_calib(os.path.join(day, "calib_cam_to_cam.txt"))
    v2c = read_calib(os.path.join(day, "calib_velo_to_cam.txt"))
    tr = np.eye(4)
    tr[:3, :3] = v2c["R"].reshape(3, 3)
    tr[:3, 3] = v2c["T"]
    rect = np.eye(4)
    rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    p = c2c["P_rect_02"].reshape(3, 4)
    fx, fy, cx, cy = p[0, 0], p[1, 1], p[0, 2], p[1, 2]
    tz = p[2, 3]
    base = np.eye(4)
    base[:3, 3] = [(p[0, 3] - cx * tz) / fx, (p[1, 3] - cy * tz) / fy, tz]
    size = c2c["S_rect_02"]
    return base @ rect @ tr, p, (int(round(size[0])), int(round(size[1])))


def quat(r):
    """Rotation matrix -> (x, y, z, w), Shepperd's method (no scipy needed here)."""
    m = r
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = [0.0, 0.0, 0.0]
    q[i] = s / 4
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    w = (m[k, j] - m[j, k]) / s
    return (q[0], q[1], q[2], w)


def header(ns, frame):
    return {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame}


def transform(parent, child, t4):
    x, y, z, w = quat(t4[:3, :3])
    return {
        "header": header(T0, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": t4[0, 3], "y": t4[1, 3], "z": t4[2, 3]},
            "rotation": {"x": x, "y": y, "z": z, "w": w},
        },
    }


def cloud_float(pts):
    fields = [
        {"name": n, "offset": 4 * i, "datatype": 7, "count": 1}
        for i, n in enumerate(["x", "y", "z", "intensity"])
    ]
    return fields, 16, pts.astype("<f4").tobytes()


def cloud_mixed(pts):
    n = len(pts)
    rec = np.zeros(
        n,
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "V4"), ("t", "<f8"),
               ("reflectivity", "u1"), ("pad2", "V7")],
    )
    assert rec.dtype.itemsize == 32
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec["t"] = np.arange(n) * 1e-6
    rec["reflectivity"] = np.round(np.clip(pts[:, 3], 0, 1) * 255).astype(np.uint8)
    fields = [
        {"name": "x", "offset": 0, "datatype": 7, "count": 1},
        {"name": "y", "offset": 4, "datatype": 7, "count": 1},
        {"name": "z", "offset": 8, "datatype": 7, "count": 1},
        {"name": "t", "offset": 16, "datatype": 8, "count": 1},
        {"name": "reflectivity", "offset": 24, "datatype": 2, "count": 1},
    ]
    return fields, 32, rec.tobytes()


def write_bag(path, drive, ids, *, compression, mixed, compressed_image, dt_ns, extra_image,
              lidar_schema_is_image=False, distortion="plumb_bob", second_lidar=False, thin=1):
    day = os.path.dirname(drive)
    t, p, size = velo_to_cam2(day)
    k = [p[0, 0], 0.0, p[0, 2], 0.0, p[1, 1], p[1, 2], 0.0, 0.0, 1.0]
    base_velo = np.eye(4)
    base_velo[:3, 3] = [0.0, 0.0, 1.73]
    base_cam = base_velo @ np.linalg.inv(t)
    frames = []
    with open(path, "wb") as f:
        w = Writer(f, compression=compression)
        s_pc = w.register_msgdef("sensor_msgs/msg/PointCloud2", POINT_CLOUD2)
        s_im = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        s_ci = w.register_msgdef("sensor_msgs/msg/CameraInfo", CAMERA_INFO)
        s_cim = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE)
        s_tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_MESSAGE)
        w.write_message("/tf_static", s_tf, {"transforms": [
            transform("base_link", LIDAR_FRAME, base_velo),
            transform("base_link", CAMERA_FRAME, base_cam),
        ]}, log_time=T0, sequence=0)
        image_topic = CAM_NS + ("/image_raw/compressed" if compressed_image else "/image_raw")

        def image_msg(rgb, ns):
            if compressed_image:
                buf = io.BytesIO()
                PILImage.fromarray(rgb).save(buf, format="JPEG", quality=95)
                return s_cim, {"header": header(ns, CAMERA_FRAME), "format": "jpeg",
                               "data": buf.getvalue()}
            bgr = np.ascontiguousarray(rgb[:, :, ::-1])
            return s_im, {"header": header(ns, CAMERA_FRAME), "height": rgb.shape[0],
                          "width": rgb.shape[1], "encoding": "bgr8", "is_bigendian": 0,
                          "step": 3 * rgb.shape[1], "data": bgr.tobytes()}

        for seq, fid in enumerate(ids):
            velo = os.path.join(drive, "velodyne_points", "data", fid + ".bin")
            png = os.path.join(drive, "image_02", "data", fid + ".png")
            pts = np.fromfile(velo, dtype="<f4").reshape(-1, 4)[::thin]
            rgb = np.asarray(PILImage.open(png).convert("RGB"))
            if thin > 1:  # a fuzzing seed: a corner of the image keeps every message small
                rgb = np.ascontiguousarray(rgb[: 24 * 2, : 32 * 2])
            ns = T0 + int(fid) * 100_000_000
            fields, step, data = (cloud_mixed if mixed else cloud_float)(pts)
            pc = {"header": header(ns, LIDAR_FRAME), "height": 1, "width": len(pts),
                  "fields": fields, "is_bigendian": False, "point_step": step,
                  "row_step": step * len(pts), "data": data, "is_dense": True}
            if lidar_schema_is_image:
                _, im = image_msg(rgb, ns)
                w.write_message(LIDAR, s_im, im, log_time=ns + 1_000_000, sequence=seq)
            else:
                w.write_message(LIDAR, s_pc, pc, log_time=ns + 1_000_000, sequence=seq)
            if second_lidar:
                w.write_message("/other/points", s_pc, pc, log_time=ns + 1_000_000, sequence=seq)
            sch, im = image_msg(rgb, ns + dt_ns)
            w.write_message(image_topic, sch, im, log_time=ns + dt_ns + 1_000_000, sequence=seq)
            w.write_message(CAM_NS + "/camera_info", s_ci, {
                "header": header(ns + dt_ns, CAMERA_FRAME), "height": rgb.shape[0],
                "width": rgb.shape[1], "distortion_model": distortion,
                "d": [0.0, 0.0, 0.0, 0.0] if distortion == "equidistant" else [0.0] * 5,
                "k": k, "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "p": list(p.reshape(-1)),
                "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                        "do_rectify": False},
            }, log_time=ns + dt_ns + 1_000_000, sequence=seq)
            frames.append({"id": fid, "velodyne": velo, "image": png, "points": len(pts),
                           "width": rgb.shape[1], "height": rgb.shape[0], "lidar_stamp_ns": ns,
                           "image_stamp_ns": ns + dt_ns})
        if extra_image:
            ns = T0 + int(ids[-1]) * 100_000_000 + 5 * 10**9
            sch, im = image_msg(rgb, ns)
            w.write_message(image_topic, sch, im, log_time=ns, sequence=len(ids))
        w.finish()
    return {"path": path, "lidar_topic": LIDAR, "image_topic": image_topic,
            "camera_info_topic": CAM_NS + "/camera_info", "lidar_frame": LIDAR_FRAME,
            "camera_frame": CAMERA_FRAME, "image_size": list(size),
            "T_lidar_to_camera": t.reshape(-1).tolist(), "k": k, "frames": frames,
            "extra_images": int(extra_image), "mixed_fields": mixed,
            "compressed_image": compressed_image}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=0, help="first N frames only (0: all)")
    ap.add_argument("--fuzz-seeds", action="store_true",
                    help="instead: two small bags (first 2 frames, every 256th point, a 64 x 48 "
                         "image corner; zstd + raw Image, plain + JPEG) as the MCAP fuzzer's seeds")
    a = ap.parse_args()
    ids = sorted(f[:-4] for f in os.listdir(os.path.join(a.drive, "velodyne_points", "data"))
                 if f.endswith(".bin"))
    if a.frames:
        ids = ids[: a.frames]
    os.makedirs(a.out, exist_ok=True)
    o = lambda n: os.path.join(a.out, n)
    zstd, none = CompressionType.ZSTD, CompressionType.NONE
    if a.fuzz_seeds:
        write_bag(o("seed_zstd.mcap"), a.drive, ids[:2], compression=zstd, mixed=False,
                  compressed_image=False, dt_ns=3_000_000, extra_image=False, thin=256)
        write_bag(o("seed_plain.mcap"), a.drive, ids[:2], compression=none, mixed=True,
                  compressed_image=True, dt_ns=20_000_000, extra_image=False, thin=256)
        print("wrote", ", ".join(sorted(os.listdir(a.out))))
        return
    manifest = {
        "zstd": write_bag(o("drive_zstd.mcap"), a.drive, ids, compression=zstd, mixed=False,
                          compressed_image=False, dt_ns=3_000_000, extra_image=True),
        "plain": write_bag(o("drive_plain.mcap"), a.drive, ids, compression=none, mixed=True,
                           compressed_image=True, dt_ns=20_000_000, extra_image=False),
        "wrong_type": write_bag(o("wrong_type.mcap"), a.drive, ids[:2], compression=zstd,
                                mixed=False, compressed_image=False, dt_ns=0,
                                extra_image=False, lidar_schema_is_image=True),
        "fisheye": write_bag(o("fisheye.mcap"), a.drive, ids[:2], compression=zstd, mixed=False,
                             compressed_image=False, dt_ns=0, extra_image=False,
                             distortion="equidistant"),
        "two_lidars": write_bag(o("two_lidars.mcap"), a.drive, ids[:2], compression=zstd,
                                mixed=False, compressed_image=False, dt_ns=0,
                                extra_image=False, second_lidar=True),
    }
    with open(o("manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    print("wrote", ", ".join(sorted(os.listdir(a.out))))


if __name__ == "__main__":
    main()
