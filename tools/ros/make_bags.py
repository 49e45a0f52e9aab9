#!/usr/bin/env python3
"""Writes robot recordings of a native psg4d video folder with `rosbags`
(an independent implementation of rosbag2 and ROS 1 bags), for psg4d's
tests of its bag readers.

    python tools/ros/make_bags.py VIDEO_DIR OUT_DIR [--only NAME,...]

VIDEO_DIR is a native video (rgb/, depth/ 16-bit millimetre PNGs,
camera.json). Each recording holds the same frames at 15 Hz from stamp
1 700 000 000 s, colour on /camera/color/image_raw (or .../compressed),
depth on /camera/aligned_depth_to_color/image_raw (or .../compressedDepth)
and CameraInfo on /camera/color/camera_info:

    mcap_raw/        rosbag2 MCAP, no compression: rgb8 + 16UC1
    mcap_zstd/       rosbag2 MCAP, zstd chunks: bgr8 + 32FC1 (metres)
    sqlite_raw/      rosbag2 SQLite3: rgba8 with padded rows + 16UC1 big-endian
    ros1_bz2.bag     ROS 1, bz2 chunks: bgra8 + mono16
    ros1_lz4.bag     ROS 1, lz4 chunks: CompressedImage png + compressedDepth png (16UC1)
    mcap_jpeg/       rosbag2 MCAP: CompressedImage jpeg + compressedDepth (32FC1, inverse depth)
    realsense.bag    ROS 1, lz4 chunks, RealSense Viewer's topics: depth unaligned, from its own
                     camera, with extrinsics and Depth Units (0.5 mm)

Needs: pip install rosbags numpy pillow
"""

import argparse
import io
import json
import struct
import sys
from pathlib import Path

import numpy as np
from PIL import Image as PILImage

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

STAMP0 = 1_700_000_000
COLOUR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
INFO = "/camera/color/camera_info"


def poses(video: Path):
    """camera_to_world of every frame (4x4)."""
    cam = json.loads((video / "camera.json").read_text())
    return [np.array(m, dtype=np.float64) for m in cam["camera_to_world"]]


def quaternion(r):
    """x, y, z, w of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        return [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
    q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    return q


# /tf_static's world -> base_link (a robot base 1.2 m up, turned 30 degrees
# about z); /tf's base_link -> camera_color_optical_frame per frame.
BASE = np.array([[np.cos(0.5236), -np.sin(0.5236), 0, 0.4], [np.sin(0.5236), np.cos(0.5236), 0, -0.3], [0, 0, 1, 1.2], [0, 0, 0, 1]])


def tf_messages(store, ns_list, pose_list):
    TF = store.types["tf2_msgs/msg/TFMessage"]
    TS = store.types["geometry_msgs/msg/TransformStamped"]
    Tr = store.types["geometry_msgs/msg/Transform"]
    V = store.types["geometry_msgs/msg/Vector3"]
    Q = store.types["geometry_msgs/msg/Quaternion"]

    def ts(ns, parent, child, m):
        x, y, z, w = quaternion(m[:3, :3])
        return TS(header=header(None, store, ns, parent), child_frame_id=child,
                  transform=Tr(translation=V(x=m[0, 3], y=m[1, 3], z=m[2, 3]), rotation=Q(x=x, y=y, z=z, w=w)))

    static = [(ns_list[0], TF(transforms=[ts(ns_list[0], "world", "base_link", BASE)]))]
    inv = np.linalg.inv(BASE)
    dynamic = [(ns, TF(transforms=[ts(ns, "base_link", "camera_color_optical_frame", inv @ p)]))
               for ns, p in zip(ns_list, pose_list)]
    return static, dynamic


def frames(video: Path):
    cam = json.loads((video / "camera.json").read_text())
    rgb = sorted((video / "rgb").glob("*.png"))
    depth = sorted((video / "depth").glob("*.png"))
    assert len(rgb) == len(depth) and rgb, video
    scale = cam["depth_scale"]  # metres per count
    out = []
    for r, d in zip(rgb, depth):
        c = np.asarray(PILImage.open(r).convert("RGB"), dtype=np.uint8)
        mm = np.asarray(PILImage.open(d), dtype=np.uint16)
        out.append((c, mm))
    return cam["intrinsics"], scale, out


def stamp(ts, i, offset_ns=0):
    ns = STAMP0 * 10**9 + i * 10**9 // 15 + offset_ns
    return ns


def header(ts, store, ns, frame_id):
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    t = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    if "seq" in Header.__dataclass_fields__:
        return Header(seq=0, stamp=t, frame_id=frame_id)
    return Header(stamp=t, frame_id=frame_id)


def image(store, ns, frame_id, enc, arr, bigendian=False, pad=0):
    Image = store.types["sensor_msgs/msg/Image"]
    h, w = arr.shape[:2]
    raw = arr
    if arr.dtype != np.uint8:
        raw = arr.astype(arr.dtype.newbyteorder(">" if bigendian else "<"))
    rows = raw.reshape(h, -1).view(np.uint8)
    step = rows.shape[1] + pad
    buf = np.zeros((h, step), dtype=np.uint8)
    buf[:, : rows.shape[1]] = rows
    return Image(
        header=header(None, store, ns, frame_id),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=1 if bigendian else 0,
        step=step,
        data=buf.reshape(-1),
    )


def compressed(store, ns, frame_id, fmt, data):
    C = store.types["sensor_msgs/msg/CompressedImage"]
    return C(header=header(None, store, ns, frame_id), format=fmt, data=np.frombuffer(data, dtype=np.uint8))


def png(arr):
    b = io.BytesIO()
    PILImage.fromarray(arr).save(b, format="PNG")
    return b.getvalue()


def jpeg(arr):
    b = io.BytesIO()
    PILImage.fromarray(arr).save(b, format="JPEG", quality=95)
    return b.getvalue()


def png16(arr):
    """A 16-bit grey PNG (PIL's I;16 writes it)."""
    b = io.BytesIO()
    PILImage.fromarray(np.ascontiguousarray(arr, dtype=np.uint16)).save(b, format="PNG")
    return b.getvalue()


def compressed_depth_16(mm):
    return struct.pack("<iff", 0, 0.0, 0.0) + png16(mm)


# image_transport's quantisation of 32-bit depth into 16-bit inverse depth:
# v = a / d + b for a depth range [0.3, 10] m (the ROS default parameters).
DEPTH_MAX, DEPTH_QUANT = 10.0, 100.0


def inverse_depth(metres):
    """compressed_depth_image_transport's encoding of 32-bit depth:
    A = q (q + 1), B = 1 - A / depth_max, v = A / d + B (truncated to
    16 bits) for 0 < d < depth_max, else 0; decoding is d = A / (v - B)."""
    qa = DEPTH_QUANT * (DEPTH_QUANT + 1.0)
    qb = 1.0 - qa / DEPTH_MAX
    v = np.zeros(metres.shape, dtype=np.uint16)
    ok = (metres > 0) & (metres < DEPTH_MAX)
    v[ok] = (np.float32(qa) / metres[ok] + np.float32(qb)).astype(np.uint16)
    return struct.pack("<iff", 0, qa, qb) + png16(v), qa, qb


# plumb_bob coefficients of the "distorted" recording (k1, k2, p1, p2, k3).
DISTORTION = [-0.12, 0.05, 0.001, -0.0015, 0.004]


def camera_info(store, ns, intr, w, h, d=None):
    CI = store.types["sensor_msgs/msg/CameraInfo"]
    RoI = store.types["sensor_msgs/msg/RegionOfInterest"]
    fx, fy, cx, cy = intr["fx"], intr["fy"], intr["cx"], intr["cy"]
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    r = np.eye(3).reshape(-1)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    fields = dict(
        header=header(None, store, ns, "camera_color_optical_frame"),
        height=h,
        width=w,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
    dist = np.array(d if d is not None else [0.0] * 5, dtype=np.float64)
    if "K" in CI.__dataclass_fields__:
        fields.update(D=dist, K=k, R=r, P=p)
    else:
        fields.update(d=dist, k=k, r=r, p=p)
    return CI(**fields)


def colour_of(kind, c):
    if kind == "rgb8":
        return c
    if kind == "bgr8":
        return c[:, :, ::-1].copy()
    if kind == "rgba8":
        return np.dstack([c, np.full(c.shape[:2], 255, np.uint8)])
    if kind == "bgra8":
        return np.dstack([c[:, :, ::-1], np.full(c.shape[:2], 255, np.uint8)])
    raise ValueError(kind)


SPECS = {
    "mcap_raw": dict(kind="ros2", storage="mcap", compress=False, colour="rgb8", depth="16UC1"),
    "mcap_zstd": dict(kind="ros2", storage="mcap", compress=True, colour="bgr8", depth="32FC1"),
    "sqlite_raw": dict(kind="ros2", storage="sqlite3", compress=False, colour="rgba8", depth="16UC1", pad=8, bigendian=True),
    "ros1_bz2.bag": dict(kind="ros1", compress="bz2", colour="bgra8", depth="mono16"),
    "ros1_lz4.bag": dict(kind="ros1", compress="lz4", colour="png", depth="cdepth16"),
    "mcap_jpeg": dict(kind="ros2", storage="mcap", compress=False, colour="jpeg", depth="cdepth32"),
    # The frames as recorded by a lens with plumb_bob distortion.
    "mcap_distorted": dict(kind="ros2", storage="mcap", compress=False, colour="rgb8", depth="16UC1", distorted=True),
    # Camera poses on /tf (per frame) and /tf_static (the robot base).
    "mcap_tf": dict(kind="ros2", storage="mcap", compress=False, colour="rgb8", depth="16UC1", tf=True),
    # Recordings psg4d must refuse or report, each for one reason.
    "mcap_yuv": dict(kind="ros2", storage="mcap", compress=False, colour="yuv422", depth="16UC1"),
    "mcap_colour_only": dict(kind="ros2", storage="mcap", compress=False, colour="rgb8", depth=None),
    "mcap_sizes": dict(kind="ros2", storage="mcap", compress=False, colour="rgb8", depth="16UC1", depth_half=True),
    "ros1_unordered.bag": dict(kind="ros1", compress="none", colour="rgb8", depth="16UC1", shuffle=True),
    # RealSense Viewer's layout: depth as its own, unaligned stream, with
    # the depth camera's intrinsics, the extrinsics and Depth Units.
    "realsense.bag": dict(kind="ros1", compress="lz4", realsense=True),
    # A ROS 2 driver's unaligned depth: depth/image_rect_raw in its own
    # optical frame with its own camera info, the depth camera's pose in
    # the colour camera on /tf_static; and the same without /tf_static.
    "mcap_unaligned": dict(kind="ros2", storage="mcap", compress=False, unaligned=True, tf=True),
    "mcap_unaligned_no_tf": dict(kind="ros2", storage="mcap", compress=False, unaligned=True, tf=False),
}

# The RealSense recording's depth camera: its own intrinsics (a smaller,
# shifted sensor), the colour camera's pose in the depth camera's frame (a
# translation of exactly representable metres, so both implementations
# compute the same transform), and 0.5 mm per depth count.
RS_DEPTH_UNITS = 0.0005
RS_COLOUR_IN_DEPTH = (0.015625, -0.001953125, 0.0009765625)
RS_COLOUR = "/device_0/sensor_1/Color_0"
RS_DEPTH = "/device_0/sensor_0/Depth_0"


def rs_depth_intrinsics(intr):
    w, h = intr["width"] * 7 // 8, intr["height"] * 7 // 8
    return dict(fx=intr["fx"] * 0.9, fy=intr["fy"] * 0.9, cx=(w - 1) / 2 + 0.3, cy=(h - 1) / 2 - 0.2,
                width=w, height=h)


def splat(z, k_from, k_to, shift):
    """Depth `z` (metres, 0 = none) seen from camera k_from, moved by
    `shift` (p_to = p_from + shift) and projected into camera k_to: the
    nearest depth per pixel, 0 where nothing lands. The same arithmetic,
    in the same order, as psg4d's registration (pixel (u, v) at
    ((u - cx) z / fx, (v - cy) z / fy, z), rounding x + 0.5 down)."""
    h, w = z.shape
    out = np.zeros((k_to["height"], k_to["width"]), dtype=np.float32)
    vs, us = np.nonzero(z > 0)
    zz = z[vs, us].astype(np.float64)
    x = (us.astype(np.float64) - k_from["cx"]) * zz / k_from["fx"] + shift[0]
    y = (vs.astype(np.float64) - k_from["cy"]) * zz / k_from["fy"] + shift[1]
    q = zz + shift[2]
    ok = q > 0
    px = np.floor(k_to["fx"] * x[ok] / q[ok] + k_to["cx"] + 0.5)
    py = np.floor(k_to["fy"] * y[ok] / q[ok] + k_to["cy"] + 0.5)
    qz = q[ok].astype(np.float32)
    inside = (px >= 0) & (py >= 0) & (px < k_to["width"]) & (py < k_to["height"])
    for i, j, d in zip(py[inside].astype(int), px[inside].astype(int), qz[inside]):
        if out[i, j] == 0 or d < out[i, j]:
            out[i, j] = d
    return out


def rs_depth_frame(mm, scale, intr):
    """The depth camera's image (counts of RS_DEPTH_UNITS) of a frame
    whose depth is registered to the colour camera."""
    z = mm.astype(np.float32) * np.float32(scale)
    zd = splat(z, intr, rs_depth_intrinsics(intr), RS_COLOUR_IN_DEPTH)
    counts = np.round(zd.astype(np.float64) / RS_DEPTH_UNITS)
    counts[counts > 65535] = 0
    return counts.astype(np.uint16)


def rs_register(counts, intr):
    """The numpy reference of psg4d's registration: the depth camera's
    counts back into the colour camera, as metres (float32)."""
    z = counts.astype(np.float32) * np.float32(RS_DEPTH_UNITS)
    return splat(z, rs_depth_intrinsics(intr), intr, [-v for v in RS_COLOUR_IN_DEPTH])


def realsense_streams(store, intr, scale, fr):
    """RealSense Viewer's topics: colour and depth as separate streams of
    two sensors, each with its camera info and extrinsics (the depth
    stream is the reference), and the depth sensor's Depth Units."""
    F32 = store.types["std_msgs/msg/Float32"]
    Tr = store.types["geometry_msgs/msg/Transform"]
    V = store.types["geometry_msgs/msg/Vector3"]
    Q = store.types["geometry_msgs/msg/Quaternion"]
    h, w = fr[0][0].shape[:2]
    kd = rs_depth_intrinsics(intr)
    ns0 = stamp(None, 0)
    col, dep, cinf, dinf = [], [], [], []
    for i, (c, mm) in enumerate(fr):
        ns = stamp(None, i)
        col.append((ns, image(store, ns, "0", "rgb8", c)))
        dep.append((ns + 3_000_000, image(store, ns + 3_000_000, "0", "mono16", rs_depth_frame(mm, scale, intr))))
    cinf.append((ns0, camera_info(store, ns0, intr, w, h)))
    dinf.append((ns0, camera_info(store, ns0, kd, kd["width"], kd["height"])))
    ident = Tr(translation=V(x=0.0, y=0.0, z=0.0), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0))
    x, y, z = RS_COLOUR_IN_DEPTH
    shift = Tr(translation=V(x=x, y=y, z=z), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0))
    return [
        (RS_COLOUR + "/image/data", "sensor_msgs/msg/Image", col),
        (RS_DEPTH + "/image/data", "sensor_msgs/msg/Image", dep),
        (RS_COLOUR + "/info/camera_info", "sensor_msgs/msg/CameraInfo", cinf),
        (RS_DEPTH + "/info/camera_info", "sensor_msgs/msg/CameraInfo", dinf),
        (RS_DEPTH + "/tf/0", "geometry_msgs/msg/Transform", [(ns0, ident)]),
        (RS_COLOUR + "/tf/0", "geometry_msgs/msg/Transform", [(ns0, shift)]),
        ("/device_0/sensor_0/option/Depth Units/value", "std_msgs/msg/Float32", [(ns0, F32(data=RS_DEPTH_UNITS))]),
    ]


def unaligned_depth_mm(mm, scale, intr):
    """The depth camera's image (millimetres) of a frame whose depth is
    registered to the colour camera: the RealSense fixture's geometry."""
    z = mm.astype(np.float32) * np.float32(scale)
    zd = splat(z, intr, rs_depth_intrinsics(intr), RS_COLOUR_IN_DEPTH)
    out = np.round(zd.astype(np.float64) * 1000)
    out[out > 65535] = 0
    return out.astype(np.uint16)


def unaligned_register(mm_depth, intr):
    """The numpy reference of psg4d's registration of an unaligned ROS
    depth image (millimetres) into the colour camera, as metres."""
    z = mm_depth.astype(np.float32) * np.float32(0.001)
    return splat(z, rs_depth_intrinsics(intr), intr, [-v for v in RS_COLOUR_IN_DEPTH])


def unaligned_streams(spec, store, intr, scale, fr):
    """A ROS 2 camera driver's colour and unaligned depth, each in its own
    optical frame with its own camera info, and (with tf) the depth
    camera's pose in the colour camera on /tf_static."""
    h, w = fr[0][0].shape[:2]
    kd = rs_depth_intrinsics(intr)
    ns0 = stamp(None, 0)
    col, dep = [], []
    for i, (c, mm) in enumerate(fr):
        ns = stamp(None, i)
        col.append((ns, image(store, ns, "camera_color_optical_frame", "rgb8", c)))
        d = unaligned_depth_mm(mm, scale, intr)
        dep.append((ns + 3_000_000, image(store, ns + 3_000_000, "camera_depth_optical_frame", "16UC1", d)))
    streams = [
        ("/camera/color/image_raw", "sensor_msgs/msg/Image", col),
        ("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", dep),
        ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", [(ns0, camera_info(store, ns0, intr, w, h))]),
        ("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo",
         [(ns0, camera_info(store, ns0, kd, kd["width"], kd["height"]))]),
    ]
    if spec.get("tf"):
        TF = store.types["tf2_msgs/msg/TFMessage"]
        TS = store.types["geometry_msgs/msg/TransformStamped"]
        Tr = store.types["geometry_msgs/msg/Transform"]
        V = store.types["geometry_msgs/msg/Vector3"]
        Q = store.types["geometry_msgs/msg/Quaternion"]
        x, y, z = (-v for v in RS_COLOUR_IN_DEPTH)
        edge = TS(header=header(None, store, ns0, "camera_color_optical_frame"),
                  child_frame_id="camera_depth_optical_frame",
                  transform=Tr(translation=V(x=x, y=y, z=z), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0)))
        streams.append(("/tf_static", "tf2_msgs/msg/TFMessage", [(ns0, TF(transforms=[edge]))]))
    return streams


def messages(spec, store, intr, scale, fr, pose_list=None):
    """(topic, msgtype, [(ns, msg)]) of each stream."""
    if spec.get("realsense"):
        return realsense_streams(store, intr, scale, fr)
    if spec.get("unaligned"):
        return unaligned_streams(spec, store, intr, scale, fr)
    h, w = fr[0][0].shape[:2]
    col, dep, inf = [], [], []
    compressed_colour = spec["colour"] in ("png", "jpeg")
    order = list(range(len(fr)))
    if spec.get("shuffle"):
        # The second and third colour frames recorded in swapped order.
        order[1], order[2] = order[2], order[1]
    for i, (c, mm) in enumerate(fr):
        ns = stamp(None, i)
        cns = stamp(None, order[i])
        # Depth a few ms after colour, as two sensors would stamp them.
        dns = ns + 3_000_000
        if spec["colour"] == "png":
            col.append((ns, compressed(store, ns, "color", "rgb8; png compressed rgb8", png(c))))
        elif spec["colour"] == "jpeg":
            col.append((ns, compressed(store, ns, "color", "rgb8; jpeg compressed rgb8", jpeg(c))))
        elif spec["colour"] == "yuv422":
            col.append((ns, image(store, ns, "color", "yuv422", c[:, :, :2].copy())))
        else:
            cs = fr[order[i]][0]
            col.append((ns, image(store, cns, "color", spec["colour"], colour_of(spec["colour"], cs), pad=spec.get("pad", 0))))
        metres = mm.astype(np.float32) * np.float32(scale)
        if spec.get("depth_half"):
            mm = mm[::2, ::2].copy()
        d = spec["depth"]
        if d in ("16UC1", "mono16"):
            dep.append((dns, image(store, dns, "color", d, mm, bigendian=spec.get("bigendian", False))))
        elif d == "32FC1":
            m32 = metres.astype(np.float32)
            m32[mm == 0] = np.nan
            dep.append((dns, image(store, dns, "color", "32FC1", m32)))
        elif d == "cdepth16":
            dep.append((dns, compressed(store, dns, "color", "16UC1; compressedDepth png", compressed_depth_16(mm))))
        elif d == "cdepth32":
            data, _, _ = inverse_depth(metres.astype(np.float32))
            dep.append((dns, compressed(store, dns, "color", "32FC1; compressedDepth png", data)))
        inf.append((ns, camera_info(store, ns, intr, w, h, DISTORTION if spec.get("distorted") else None)))
    ctype = "sensor_msgs/msg/CompressedImage" if compressed_colour else "sensor_msgs/msg/Image"
    ctopic = COLOUR + ("/compressed" if compressed_colour else "")
    streams = [(ctopic, ctype, col)]
    if d is not None:
        dtype = "sensor_msgs/msg/CompressedImage" if d.startswith("cdepth") else "sensor_msgs/msg/Image"
        dtopic = DEPTH + ("/compressedDepth" if d.startswith("cdepth") else "")
        streams.append((dtopic, dtype, dep))
    streams.append((INFO, "sensor_msgs/msg/CameraInfo", inf))
    if spec.get("tf"):
        static, dynamic = tf_messages(store, [stamp(None, i) for i in range(len(fr))], pose_list)
        streams.append(("/tf_static", "tf2_msgs/msg/TFMessage", static))
        streams.append(("/tf", "tf2_msgs/msg/TFMessage", dynamic))
    return streams


def write(name, spec, intr, scale, fr, out: Path, pose_list=None):
    path = out / name
    if spec["kind"] == "ros2":
        store = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if spec["storage"] == "mcap" else StoragePlugin.SQLITE3
        w = Writer2(path, version=9, storage_plugin=plugin)
        if spec["compress"]:
            w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        ser = store.serialize_cdr
    else:
        store = get_typestore(Stores.ROS1_NOETIC)
        w = Writer1(path)
        if spec["compress"] != "none":
            w.set_compression(getattr(Writer1.CompressionFormat, spec["compress"].upper()))
        ser = store.serialize_ros1
    streams = messages(spec, store, intr, scale, fr, pose_list)
    with w:
        conns = []
        for topic, msgtype, _ in streams:
            conns.append(w.add_connection(topic, msgtype, typestore=store))
        events = []
        for k, (_, msgtype, msgs) in enumerate(streams):
            for ns, m in msgs:
                events.append((ns, k, msgtype, m))
        events.sort(key=lambda e: (e[0], e[1]))
        for ns, k, msgtype, m in events:
            w.write(conns[k], ns, ser(m, msgtype))
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--only", default="")
    a = ap.parse_args()
    intr, scale, fr = frames(a.video)
    pose_list = poses(a.video)
    a.out.mkdir(parents=True, exist_ok=True)
    only = [x for x in a.only.split(",") if x]
    for name, spec in SPECS.items():
        if only and name not in only:
            continue
        p = write(name, spec, intr, scale, fr, a.out, pose_list)
        print(p)


if __name__ == "__main__":
    sys.exit(main())
