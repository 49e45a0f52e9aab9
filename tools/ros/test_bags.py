"""psg4d's bag readers against recordings written by `rosbags`, an
independent implementation of rosbag2 (MCAP, SQLite3) and ROS 1 bags.

    PSG4D_BIN=target/debug/psg4d python -m pytest tools/ros

Needs rosbags, numpy, pillow and opencv-python-headless (CI installs them in its throw-away venv
and sets PSG4D_REQUIRE_ROSBAGS=1, so a missing package fails instead of
skipping).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))

try:
    import make_bags  # noqa: E402  (needs rosbags)
except ImportError as e:  # pragma: no cover
    if os.environ.get("PSG4D_REQUIRE_ROSBAGS") == "1":
        raise
    pytest.skip(f"rosbags not installed ({e})", allow_module_level=True)


def binary():
    env = os.environ.get("PSG4D_BIN")
    if env:
        return Path(env)
    for profile in ("debug", "release"):
        p = REPO / "target" / profile / "psg4d"
        if p.is_file():
            return p
    found = shutil.which("psg4d")
    return Path(found) if found else None


EXE = binary()
if EXE is None or not EXE.is_file():
    if os.environ.get("PSG4D_REQUIRE_ROSBAGS") == "1":
        raise RuntimeError("no psg4d binary: cargo build -p psg4d-cli, or set PSG4D_BIN")
    pytest.skip("no psg4d binary", allow_module_level=True)


def psg4d(*args, check=True):
    r = subprocess.run([str(EXE), *map(str, args)], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(f"psg4d {' '.join(map(str, args))} failed:\n{r.stderr}")
    return r


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """One simulated gta video (the demo model's world) and every
    recording make_bags writes of it."""
    root = tmp_path_factory.mktemp("bags")
    psg4d(
        "simulate", "--preset", "gta", "--videos", "1", "--frames", "6", "--size", "64x48",
        "--seed", "3", "--split", "test", "--out", root / "sim",
    )
    video = root / "sim" / "gta_test_0000"
    intr, scale, fr = make_bags.frames(video)
    bags = {}
    pose_list = make_bags.poses(video)
    for name, spec in make_bags.SPECS.items():
        bags[name] = make_bags.write(name, spec, intr, scale, fr, root, pose_list)
    return video, bags, root


RAW = ["mcap_raw", "mcap_zstd", "sqlite_raw", "ros1_bz2.bag", "ros1_lz4.bag"]


def topics_of_info(out):
    """(topic, type, count) of each line of `psg4d info BAG`'s table."""
    rows = []
    lines = out.splitlines()
    start = next(i for i, l in enumerate(lines) if l.strip().startswith("topic "))
    for l in lines[start + 1:]:
        if not l.startswith("  "):
            break
        parts = l.split()
        rows.append((parts[0], parts[1], int(parts[2])))
    return rows


@pytest.mark.parametrize("name", RAW + ["mcap_jpeg"])
def test_info_lists_exactly_the_topics_and_counts_written(world, name):
    _, bags, _ = world
    spec = make_bags.SPECS[name]
    out = psg4d("info", bags[name]).stdout
    compressed = spec["colour"] in ("png", "jpeg")
    cdepth = spec["depth"].startswith("cdepth")
    want = [
        (make_bags.COLOUR + ("/compressed" if compressed else ""),
         "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image", 6),
        (make_bags.DEPTH + ("/compressedDepth" if cdepth else ""),
         "sensor_msgs/msg/CompressedImage" if cdepth else "sensor_msgs/msg/Image", 6),
        (make_bags.INFO, "sensor_msgs/msg/CameraInfo", 6),
    ]
    assert topics_of_info(out) == want, out
    assert "psg4d would read:" in out


def graph_without_id(path):
    g = json.loads(Path(path).read_text())
    g.pop("video_id", None)
    return g


@pytest.mark.parametrize("name", ["mcap_raw", "sqlite_raw", "ros1_bz2.bag"])
def test_infer_on_a_raw_bag_gives_the_graph_of_the_folder(world, tmp_path, name):
    video, bags, _ = world
    model = REPO / "models" / "demo"
    psg4d("infer", "--model", model, "--video", video, "--out", tmp_path / "folder.json")
    psg4d("infer", "--model", model, "--video", bags[name], "--out", tmp_path / "bag.json")
    a, b = graph_without_id(tmp_path / "folder.json"), graph_without_id(tmp_path / "bag.json")
    assert a == b


def test_a_multi_chunk_recording_cut_in_half_keeps_its_first_chunks(tmp_path):
    """rosbags closes an MCAP chunk past 1 MiB: 24 frames of 320x240 make
    several. Cut in half, psg4d keeps the messages of the complete chunks
    and says where the file stopped."""
    psg4d(
        "simulate", "--preset", "hoi", "--videos", "1", "--frames", "24", "--size", "320x240",
        "--seed", "4", "--split", "test", "--out", tmp_path / "sim",
    )
    intr, scale, fr = make_bags.frames(tmp_path / "sim" / "hoi_test_0000")
    path = make_bags.write("big", make_bags.SPECS["mcap_raw"], intr, scale, fr, tmp_path)
    mcap = path / "big.mcap"
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    whole = topics_of_info(psg4d("info", path).stdout)
    half_out = psg4d("info", cut).stdout
    half = topics_of_info(half_out)
    assert [c for _, _, c in whole] == [24, 24, 24]
    kept = [c for _, _, c in half]
    assert all(0 < k < 24 for k in kept), half_out
    assert "note: cut short at byte " in half_out, half_out
    assert "every complete message before it was read" in half_out


def test_infer_writes_an_mcap_that_rosbags_reads(world, tmp_path):
    """psg4d's results as a ROS 2 recording, read back by rosbags: every
    topic with its type and count, the input stamps, the colour frames
    byte for byte, panoptic ids that are the graph's entity ids, and the
    graph itself."""
    import numpy as np
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    _, bags, _ = world
    out = tmp_path / "out.mcap"
    psg4d("infer", "--model", REPO / "models" / "demo", "--video", bags["mcap_raw"],
          "--out", tmp_path / "g.json", "--mcap", out)
    graph = json.loads((tmp_path / "g.json").read_text())
    store = get_typestore(Stores.ROS2_HUMBLE)
    inputs = {}
    with Reader(bags["mcap_raw"]) as r:
        for c, t, raw in r.messages():
            if c.topic == make_bags.COLOUR:
                m = store.deserialize_cdr(raw, c.msgtype)
                inputs[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m.data.tobytes()
    seen = {}
    with Reader(out) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {
            "/camera/color/image_raw": "sensor_msgs/msg/Image",
            "/camera/depth/image_raw": "sensor_msgs/msg/Image",
            "/camera/color/camera_info": "sensor_msgs/msg/CameraInfo",
            "/psg4d/panoptic": "sensor_msgs/msg/Image",
            "/psg4d/panoptic_info": "std_msgs/msg/String",
            "/psg4d/markers": "visualization_msgs/msg/MarkerArray",
            "/psg4d/scene_graph": "std_msgs/msg/String",
            "/psg4d/action": "std_msgs/msg/String",
            "/psg4d/camera_pose": "geometry_msgs/msg/PoseStamped",
        }
        for c, t, raw in r.messages():
            m = store.deserialize_cdr(raw, c.msgtype)
            seen.setdefault(c.topic, []).append(m)
    assert {k: len(v) for k, v in seen.items()} == {
        "/camera/color/image_raw": 6, "/camera/depth/image_raw": 6,
        "/camera/color/camera_info": 6, "/psg4d/panoptic": 6,
        "/psg4d/panoptic_info": 1, "/psg4d/scene_graph": 1, "/psg4d/markers": 6,
    }
    stamp = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    colour = seen["/camera/color/image_raw"]
    assert [stamp(m) for m in colour] == sorted(inputs)
    for m in colour:
        assert m.encoding == "rgb8" and m.data.tobytes() == inputs[stamp(m)]
    pan = seen["/psg4d/panoptic"]
    assert [stamp(m) for m in pan] == sorted(inputs)
    ids = {e["id"] for e in graph["entities"]}
    used = set()
    for m in pan:
        assert (m.encoding, m.width, m.height, m.step) == ("16UC1", 64, 48, 128)
        used |= set(np.frombuffer(m.data.tobytes(), dtype="<u2").tolist())
    assert used - {0} <= ids and used - {0}, used
    info = json.loads(seen["/psg4d/panoptic_info"][0].data)
    assert sorted(e["id"] for e in info["entities"]) == sorted(ids)
    g = json.loads(seen["/psg4d/scene_graph"][0].data)
    assert len(g["relations"]) == len(graph["relations"])
    assert [e["category"] for e in g["entities"]] == [e["category"] for e in graph["entities"]]
    k = seen["/camera/color/camera_info"][0].k
    cam = json.loads((world[0] / "camera.json").read_text())["intrinsics"]
    assert list(k) == [cam["fx"], 0, cam["cx"], 0, cam["fy"], cam["cy"], 0, 0, 1]
    # Markers: a DELETEALL, then per entity with depth a sphere at the mean
    # of its back-projected pixels (numpy, from the panoptic and depth
    # images) and its label.
    category = {e["id"]: e["category"] for e in graph["entities"]}
    placed = 0
    for arr, p, d in zip(seen["/psg4d/markers"], pan, seen["/camera/depth/image_raw"]):
        ms = arr.markers
        assert (ms[0].action, stamp(ms[0])) == (3, stamp(p))
        assert all(m.header.frame_id == p.header.frame_id for m in ms)
        pid = np.frombuffer(p.data.tobytes(), dtype="<u2").reshape(48, 64)
        z = np.frombuffer(d.data.tobytes(), dtype="<u2").reshape(48, 64) / 1000.0
        vs, us = np.mgrid[0:48, 0:64]
        want = {}
        for i in set(pid.ravel().tolist()) - {0}:
            sel = (pid == i) & (z > 0)
            if sel.any():
                zz = z[sel]
                want[i] = ((((us[sel] - cam["cx"]) / cam["fx"]) * zz).mean(),
                           (((vs[sel] - cam["cy"]) / cam["fy"]) * zz).mean(), zz.mean())
        spheres = {m.id: m for m in ms[1:] if m.ns == "entities"}
        labels = {m.id: m for m in ms[1:] if m.ns == "labels"}
        assert sorted(spheres) == sorted(want) == sorted(labels)
        for i, m in spheres.items():
            assert m.type == 2 and m.action == 0
            got = (m.pose.position.x, m.pose.position.y, m.pose.position.z)
            # psg4d's depth is the recording's millimetres in metres (f32).
            assert np.allclose(got, want[i], atol=1e-5), (i, got, want[i])
            assert labels[i].type == 9 and labels[i].text == f"{category[i]}-{i}"
            placed += 1
    assert placed > 0


def test_plumb_bob_frames_are_undistorted_as_opencv_does(world, tmp_path):
    """OpenCV's initUndistortRectifyMap (same K out) gives each output
    pixel's source; psg4d's depth is the nearest source pixel (exact,
    away from half-pixel ties) and its colour the bilinear sample (within
    1 level of a float bilinear on OpenCV's maps, 2 of cv2.remap's
    5-bit weights)."""
    cv2 = pytest.importorskip("cv2") if os.environ.get("PSG4D_REQUIRE_ROSBAGS") != "1" else __import__("cv2")
    import numpy as np
    from PIL import Image as PILImage

    video, bags, _ = world
    out = tmp_path / "conv"
    r = psg4d("convert", "--from", "rosbag", bags["mcap_distorted"], "--out", out)
    assert "frames are undistorted" in r.stderr, r.stderr
    cam = json.loads((video / "camera.json").read_text())
    i = cam["intrinsics"]
    K = np.array([[i["fx"], 0, i["cx"]], [0, i["fy"], i["cy"]], [0, 0, 1]])
    w, h = i["width"], i["height"]
    mx, my = cv2.initUndistortRectifyMap(K, np.array(make_bags.DISTORTION), None, K, (w, h), cv2.CV_32FC1)
    for t in range(6):
        name = f"{t:06}.png"
        src_d = np.asarray(PILImage.open(video / "depth" / name), dtype=np.uint16)
        got_d = np.asarray(PILImage.open(out / "depth" / name), dtype=np.uint16)
        px, py = np.rint(mx).astype(int), np.rint(my).astype(int)
        inside = (px >= 0) & (py >= 0) & (px < w) & (py < h)
        ref = np.zeros_like(src_d)
        ref[inside] = src_d[py[inside], px[inside]]
        tie = (np.abs(mx - np.floor(mx) - 0.5) < 1e-3) | (np.abs(my - np.floor(my) - 0.5) < 1e-3)
        assert (got_d[~tie] == ref[~tie]).all(), t
        src = np.asarray(PILImage.open(video / "rgb" / name).convert("RGB"), dtype=np.float64)
        got = np.asarray(PILImage.open(out / "rgb" / name).convert("RGB"), dtype=np.float64)
        cvr = cv2.remap(src.astype(np.uint8), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        x0, y0 = np.floor(mx).astype(int), np.floor(my).astype(int)
        fx, fy = (mx - x0)[..., None], (my - y0)[..., None]
        acc = np.zeros((h, w, 3))
        for dx, dy, wt in [(0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)]:
            xx, yy = x0 + dx, y0 + dy
            ok = (xx >= 0) & (yy >= 0) & (xx < w) & (yy < h)
            v = np.zeros((h, w, 3))
            v[ok] = src[yy[ok], xx[ok]]
            acc += wt * v
        ref_c = np.clip(np.rint(acc), 0, 255)
        assert np.abs(got - ref_c).max() <= 1, t
        assert np.abs(got - cvr).max() <= 2, t


def test_realsense_depth_is_registered_as_numpy_does(world, tmp_path):
    """A RealSense Viewer recording: unaligned depth of a smaller depth
    camera, 0.5 mm per count. psg4d reads the Depth Units and registers
    every frame to the colour camera; each pixel equals the numpy
    reference (back-project, move, project, nearest depth wins)."""
    import numpy as np
    from PIL import Image as PILImage

    video, bags, _ = world
    out = tmp_path / "conv"
    r = psg4d("convert", "--from", "rosbag", bags["realsense.bag"], "--out", out)
    assert "Depth Units 0.0005 m per count, as recorded on /device_0/sensor_0/option/Depth Units/value" in r.stderr, r.stderr
    assert ("depth (/device_0/sensor_0/Depth_0, 56x42) registered to the colour camera "
            "(/device_0/sensor_1/Color_0, 64x48) with the recorded extrinsics") in r.stderr, r.stderr
    intr, scale, fr = make_bags.frames(video)
    for t, (_, mm) in enumerate(fr):
        counts = make_bags.rs_depth_frame(mm, scale, intr)
        want = np.round(make_bags.rs_register(counts, intr).astype(np.float64) * 1000).astype(np.uint16)
        got = np.array(PILImage.open(out / "depth" / f"{t:06d}.png"))
        assert got.shape == (48, 64)
        assert (want > 0).sum() > 0.5 * (mm > 0).sum()
        assert np.array_equal(got, want), (t, np.argwhere(got != want)[:5])


def test_unaligned_ros_depth_is_registered_with_its_camera_info_and_tf(world, tmp_path):
    """A driver's depth/image_rect_raw in its own optical frame, with its
    own camera info and /tf_static: registered to the colour camera like
    a RealSense recording, equal to the numpy reference at every pixel.
    Without /tf_static, the depth (a different size) is refused with the
    reason and the remedy."""
    import numpy as np
    from PIL import Image as PILImage

    video, bags, _ = world
    out = tmp_path / "conv"
    r = psg4d("convert", "--from", "rosbag", bags["mcap_unaligned"], "--out", out)
    assert ("depth (/camera/depth/image_rect_raw, frame camera_depth_optical_frame, 56x42) registered to the colour "
            "camera (/camera/color/image_raw, frame camera_color_optical_frame, 64x48) with /camera/depth/camera_info "
            "and /tf: nearest depth per colour pixel") in r.stderr, r.stderr
    intr, scale, fr = make_bags.frames(video)
    for t, (_, mm) in enumerate(fr):
        d = make_bags.unaligned_depth_mm(mm, scale, intr)
        want = np.round(make_bags.unaligned_register(d, intr).astype(np.float64) * 1000).astype(np.uint16)
        got = np.array(PILImage.open(out / "depth" / f"{t:06d}.png"))
        assert (want > 0).sum() > 0.5 * (mm > 0).sum()
        assert np.array_equal(got, want), (t, np.argwhere(got != want)[:5])
    r = psg4d("convert", "--from", "rosbag", bags["mcap_unaligned_no_tf"], "--out", tmp_path / "bad", check=False)
    assert r.returncode != 0
    assert ("colour (/camera/color/image_raw, frame camera_color_optical_frame) is 64x48 but depth "
            "(/camera/depth/image_rect_raw, frame camera_depth_optical_frame) is 56x42, and it cannot be registered: "
            "the recording has no /tf or /tf_static to place the depth camera in the colour camera's frame; record the registered "
            "stream (for example aligned_depth_to_color) or give it with --depth-topic") in r.stderr, r.stderr


def test_camera_poses_come_from_tf(world, tmp_path):
    """/tf_static world -> base_link, /tf base_link -> camera per frame:
    the composed poses are the simulator's camera_to_world."""
    import numpy as np

    video, bags, _ = world
    out = tmp_path / "conv"
    psg4d("convert", "--from", "rosbag", bags["mcap_tf"], "--out", out,
          "--world-frame", "world", "--camera-frame", "camera_color_optical_frame")
    want = make_bags.poses(video)
    got = [np.array(m) for m in json.loads((out / "camera.json").read_text())["camera_to_world"]]
    assert len(got) == len(want) == 6
    for g, w in zip(got, want):
        assert np.abs(g - w).max() < 1e-9
    r = psg4d("convert", "--from", "rosbag", bags["mcap_tf"], "--out", tmp_path / "bad",
              "--world-frame", "map", "--camera-frame", "camera_color_optical_frame", check=False)
    assert r.returncode != 0
    assert ('--world-frame/--camera-frame: no path from "map" to "camera_color_optical_frame" in /tf and /tf_static; '
            "the frames there are: base_link, camera_color_optical_frame, world") in r.stderr, r.stderr
    # infer --mcap writes the poses it used on /psg4d/camera_pose: the same
    # matrices, the rotation as numpy's quaternion (up to its sign).
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    psg4d("infer", "--model", REPO / "models" / "demo", "--video", bags["mcap_tf"], "--out", tmp_path / "g.json",
          "--world-frame", "world", "--camera-frame", "camera_color_optical_frame", "--mcap", tmp_path / "p.mcap")
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(tmp_path / "p.mcap") as r:
        poses = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/psg4d/camera_pose"]
    assert len(poses) == 6
    for m, w in zip(poses, want):
        assert m.header.frame_id == "world"
        p, q = m.pose.position, m.pose.orientation
        assert np.abs(np.array([p.x, p.y, p.z]) - w[:3, 3]).max() < 1e-9
        qw = np.array(make_bags.quaternion(w[:3, :3]))
        qw = qw if qw[3] >= 0 else -qw
        assert np.abs(np.array([q.x, q.y, q.z, q.w]) - qw).max() < 1e-9, (q, qw)
