"""`psg4d run --source ros2` against an independent DDS implementation:
Cyclone DDS's Python binding publishes a simulated camera's
`sensor_msgs/Image` and `CameraInfo` under ROS 2's names on loopback and
subscribes to psg4d's `/psg4d/*` results. Each test is bounded (psg4d's
`--idle` ends the stream, a 60 s timeout ends the test) and uses its own
DDS domain.

    PSG4D_BIN=target/debug/psg4d python -m pytest tools/ros/test_live.py

Needs cyclonedds, numpy and pillow (CI installs them in its throw-away
venv and sets PSG4D_REQUIRE_ROSBAGS=1, so a missing package fails).
"""

import json
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))

try:
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    import numpy as np
    from PIL import Image as PILImage
    import ros2_types as T
except ImportError as e:  # pragma: no cover
    if os.environ.get("PSG4D_REQUIRE_ROSBAGS") == "1":
        raise
    pytest.skip(f"cyclonedds not installed ({e})", allow_module_level=True)

from test_bags import EXE, psg4d  # noqa: E402  (the binary, found the same way)

COLOUR = "/cam/color/image_raw"
DEPTH = "/cam/aligned_depth_to_color/image_raw"
INFO = "/cam/color/camera_info"
FRAME_ID = "cam_color_optical_frame"
STAMP0 = 1_700_000_000 * 10**9


def rt(topic):
    return "rt" + topic


SENSOR = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
RESULTS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000),
              Policy.Durability.Volatile)
LATCHED = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1),
              Policy.Durability.TransientLocal)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    root = tmp_path_factory.mktemp("live")
    psg4d("simulate", "--preset", "gta", "--scene", "drink-drop", "--videos", "1", "--frames", "30",
          "--size", "64x48", "--seed", "5", "--split", "test", "--out", root / "sim")
    v = root / "sim" / "gta_test_0000"
    cam = json.loads((v / "camera.json").read_text())
    frames = []
    for t in range(30):
        rgb = np.array(PILImage.open(v / "rgb" / f"{t:06d}.png").convert("RGB"))
        depth = np.array(PILImage.open(v / "depth" / f"{t:06d}.png")).astype("<u2")
        frames.append((rgb, depth))
    return cam["intrinsics"], frames


KINDS = {"/psg4d/panoptic": T.Image, "/psg4d/markers": T.MarkerArray,
         "/psg4d/scene_graph": T.String, "/psg4d/action": T.String}


class Camera:
    """A ROS 2 camera driver's three topics, and readers of psg4d's five."""

    def __init__(self, domain):
        self.dp = DomainParticipant(domain)
        self.rgb = DataWriter(self.dp, Topic(self.dp, rt(COLOUR), T.Image), qos=SENSOR)
        self.depth = DataWriter(self.dp, Topic(self.dp, rt(DEPTH), T.Image), qos=SENSOR)
        self.info = DataWriter(self.dp, Topic(self.dp, rt(INFO), T.CameraInfo), qos=SENSOR)
        self.readers = {
            "/psg4d/panoptic": DataReader(self.dp, Topic(self.dp, "rt/psg4d/panoptic", T.Image), qos=RESULTS),
            "/psg4d/markers": DataReader(self.dp, Topic(self.dp, "rt/psg4d/markers", T.MarkerArray), qos=RESULTS),
            "/psg4d/scene_graph": DataReader(self.dp, Topic(self.dp, "rt/psg4d/scene_graph", T.String), qos=RESULTS),
            "/psg4d/action": DataReader(self.dp, Topic(self.dp, "rt/psg4d/action", T.String), qos=RESULTS),
        }
        self.info_reader = DataReader(self.dp, Topic(self.dp, "rt/psg4d/panoptic_info", T.String), qos=LATCHED)
        self.got = {k: [] for k in self.readers}
        self.infos = []

    def matched(self):
        """psg4d's readers and writers have been discovered."""
        subs = all(len(w.get_matched_subscriptions()) > 0 for w in (self.rgb, self.depth, self.info))
        pubs = all(len(r.get_matched_publications()) > 0 for r in self.readers.values())
        return subs and pubs

    def poll(self):
        # take() also returns invalid samples (a writer gone): keep data only.
        for k, r in self.readers.items():
            self.got[k].extend(m for m in r.take(N=100) if isinstance(m, KINDS[k]))
        self.infos.extend(m for m in self.info_reader.take(N=100) if isinstance(m, T.String))

    def send(self, ns, rgb, depth, intr):
        h, w = depth.shape
        head = T.Header(T.stamp_of(ns), FRAME_ID)
        self.rgb.write(T.Image(head, h, w, "rgb8", 0, w * 3, rgb.tobytes()))
        self.depth.write(T.Image(head, h, w, "16UC1", 0, w * 2, depth.tobytes()))
        self.info.write(T.camera_info(ns, FRAME_ID, intr))


def start(domain, tmp_path, *extra):
    args = [str(EXE), "run", "--model", str(REPO / "models" / "demo"), "--source", "ros2",
            "--domain", str(domain), "--rgb-topic", COLOUR, "--depth-topic", DEPTH,
            "--idle", "5s", "--window", "1s", "--emit", str(tmp_path / "actions.jsonl"), *extra]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_matched(cam, proc, limit=20.0):
    t0 = time.time()
    while not cam.matched():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.time() - t0 < limit, "psg4d's DDS endpoints were not discovered"
        time.sleep(0.05)


def counts(stderr):
    m = re.search(r"ros2: (\d+) colour, (\d+) depth, (\d+) camera info received; (\d+) frames processed, "
                  r"(\d+) dropped .*?, (\d+) without depth within the tolerance, (\d+) before any CameraInfo, "
                  r"(\d+) out of order, (\d+) bad", stderr)
    assert m, stderr
    keys = ["colour", "depth", "info", "processed", "dropped", "unpaired", "no_info", "out_of_order", "bad"]
    return dict(zip(keys, map(int, m.groups())))


def finish(cam, proc):
    t0 = time.time()
    while proc.poll() is None:
        cam.poll()
        assert time.time() - t0 < 60, "psg4d did not stop"
        time.sleep(0.05)
    time.sleep(0.3)
    cam.poll()
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    return err


def test_live_frames_in_results_out(video, tmp_path):
    """30 frames at 15 Hz in; out: per processed frame a panoptic image
    (the colour's stamp and frame id) and a marker array, per window a
    scene graph and an action, the id table latched; the same bytes as
    the run's own MCAP recording, whose inputs are the frames sent."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    intr, frames = video
    domain = random.randrange(100, 200)
    rec = tmp_path / "live.mcap"
    cam = Camera(domain)
    proc = start(domain, tmp_path, "--record", rec)
    wait_matched(cam, proc)
    sent = []
    t0 = time.time()
    for t, (rgb, depth) in enumerate(frames):
        ns = STAMP0 + round(t * 1e9 / 15)
        cam.send(ns, rgb, depth, intr)
        sent.append(ns)
        cam.poll()
        time.sleep(max(0.0, t0 + (t + 1) / 15 - time.time()))
    err = finish(cam, proc)
    c = counts(err)
    assert c["colour"] == 30 and c["depth"] == 30, c
    assert c["bad"] == 0 and c["out_of_order"] == 0, c
    pending = c["colour"] - sum(c[k] for k in ("processed", "dropped", "unpaired", "no_info", "out_of_order", "bad"))
    assert pending == 0, c
    n = c["processed"]
    # How many frames a debug build keeps up with depends on the machine;
    # everything below follows from the count.
    assert n >= 3, c
    pan = cam.got["/psg4d/panoptic"]
    assert f"after {n} frames" in err, err
    assert len(pan) == n, ([T.ns_of(m.header) for m in pan], err[-3000:])
    assert len(cam.got["/psg4d/markers"]) == n
    stamps = [T.ns_of(m.header) for m in pan]
    assert stamps == sorted(stamps) and set(stamps) <= set(sent)
    assert all(m.header.frame_id == FRAME_ID and (m.encoding, m.width, m.height) == ("16UC1", 64, 48) for m in pan)
    for arr, p in zip(cam.got["/psg4d/markers"], pan):
        assert arr.markers[0].action == 3 and T.ns_of(arr.markers[0].header) == T.ns_of(p.header)
    graphs = [json.loads(m.data) for m in cam.got["/psg4d/scene_graph"]]
    actions = [json.loads(m.data) for m in cam.got["/psg4d/action"]]
    # 1 s windows at the stamps' 15 Hz close every 15 processed frames,
    # and the last, partial one when the stream ends.
    assert len(graphs) == len(actions) == -(-n // 15), (len(graphs), n)
    assert [a["window"] for a in actions] == list(range(len(actions)))
    emitted = [json.loads(l) for l in (tmp_path / "actions.jsonl").read_text().splitlines()]
    assert actions == emitted
    # The id table is latched and re-sent as entities appear; it drops
    # those not seen in the last closed window, so every id published is
    # in one of the tables received.
    ids = {e["id"] for m in cam.infos for e in json.loads(m.data)["entities"]}
    used = set()
    for m in pan:
        used |= set(np.frombuffer(bytes(m.data), dtype="<u2").tolist())
    assert used - {0} and used - {0} <= ids
    # The recording holds the same results and the frames as sent.
    store = get_typestore(Stores.ROS2_HUMBLE)
    rec_msgs = {}
    with Reader(rec) as r:
        for conn, _, raw in r.messages():
            rec_msgs.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert [bytes(m.data) for m in pan] == [m.data.tobytes() for m in rec_msgs["/psg4d/panoptic"]]
    assert [m.data for m in cam.got["/psg4d/action"]] == [m.data for m in rec_msgs["/psg4d/action"]]
    by_stamp = {ns: f for ns, f in zip(sent, frames)}
    for m in rec_msgs["/camera/color/image_raw"]:
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert m.data.tobytes() == by_stamp[ns][0].tobytes()
        assert m.header.frame_id == FRAME_ID


def test_live_camera_poses_come_from_tf(video, tmp_path):
    """With --world-frame and --camera-frame, each frame's camera pose is
    composed from /tf_static (world -> base, latched, sent once before
    psg4d starts) and /tf (base -> camera, one per frame at the frame's
    stamp), and the recording's /psg4d/camera_pose holds it. Values are
    exact in binary (half-turn about z, quarter-metre steps), so the poses
    are compared exactly."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    intr, frames = video
    domain = random.randrange(100, 200)
    rec = tmp_path / "posed.mcap"
    cam = Camera(domain)
    tf_qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100),
                 Policy.Durability.Volatile)
    tf = DataWriter(cam.dp, Topic(cam.dp, "rt/tf", T.TFMessage), qos=tf_qos)
    tf_static = DataWriter(cam.dp, Topic(cam.dp, "rt/tf_static", T.TFMessage), qos=LATCHED)

    def edge(ns, parent, child, xyz, q):
        return T.TransformStamped(T.Header(T.stamp_of(ns), parent), child,
                                  T.Transform(T.Vector3(*xyz), T.Quaternion(*q)))

    tf_static.write(T.TFMessage([edge(0, "world", "base", (1.0, 2.0, 0.5), (0.0, 0.0, 1.0, 0.0))]))
    proc = start(domain, tmp_path, "--record", rec, "--world-frame", "world", "--camera-frame", FRAME_ID)
    wait_matched(cam, proc)
    t0 = time.time()
    while len(tf.get_matched_subscriptions()) == 0 or len(tf_static.get_matched_subscriptions()) == 0:
        assert time.time() - t0 < 20, "psg4d's /tf readers were not discovered"
        time.sleep(0.05)
    want = {}
    t0 = time.time()
    for t, (rgb, depth) in enumerate(frames):
        ns = STAMP0 + round(t * 1e9 / 15)
        tf.write(T.TFMessage([edge(ns, "base", FRAME_ID, (0.25 * t, 0.0, 1.5), (0.0, 0.0, 0.0, 1.0))]))
        # world <- base is a half turn about z: (x, y, z) -> (-x, -y, z).
        want[ns] = (1.0 - 0.25 * t, 2.0, 2.0)
        cam.send(ns, rgb, depth, intr)
        cam.poll()
        time.sleep(max(0.0, t0 + (t + 1) / 15 - time.time()))
    err = finish(cam, proc)
    c = counts(err)
    n = c["processed"]
    assert n >= 3, c
    assert f", 0 without a camera pose in /tf ({len(frames) + 1} transform messages)" in err, err
    store = get_typestore(Stores.ROS2_HUMBLE)
    poses = []
    with Reader(rec) as r:
        for conn, _, raw in r.messages():
            if conn.topic == "/psg4d/camera_pose":
                assert conn.msgtype == "geometry_msgs/msg/PoseStamped"
                poses.append(store.deserialize_cdr(raw, conn.msgtype))
    assert len(poses) == n, (len(poses), n)
    for m in poses:
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        p, q = m.pose.position, m.pose.orientation
        assert m.header.frame_id == "world"
        assert (p.x, p.y, p.z) == want[ns], (ns, p)
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 1.0, 0.0), q


def test_live_without_a_path_in_tf_is_an_error(video, tmp_path):
    """Frames arrive, /tf never connects the frames asked for: psg4d counts
    the frames and, after --idle (5 s), stops with an error naming the
    frames it has."""
    intr, frames = video
    domain = random.randrange(100, 200)
    cam = Camera(domain)
    tf_static = DataWriter(cam.dp, Topic(cam.dp, "rt/tf_static", T.TFMessage), qos=LATCHED)
    tf_static.write(T.TFMessage([T.TransformStamped(
        T.Header(T.stamp_of(0), "map"), "odom",
        T.Transform(T.Vector3(0.0, 0.0, 0.0), T.Quaternion(0.0, 0.0, 0.0, 1.0)))]))
    proc = start(domain, tmp_path, "--world-frame", "map", "--camera-frame", FRAME_ID)
    wait_matched(cam, proc)
    t0 = time.time()
    t = 0
    while proc.poll() is None and time.time() - t0 < 60:
        rgb, depth = frames[t % len(frames)]
        cam.send(STAMP0 + round(t * 1e9 / 15), rgb, depth, intr)
        t += 1
        time.sleep(max(0.0, t0 + t / 15 - time.time()))
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 2, err  # psg4d's exit status for an error
    assert ('error: --world-frame map --camera-frame cam_color_optical_frame: no path from "map" to '
            '"cam_color_optical_frame" in /tf and /tf_static; the frames there are: map, odom '
            '(after 5.0 s of frames; 1 transform messages received)') in err, err


def test_live_garbage_and_floods_are_counted_not_fatal(video, tmp_path):
    """Messages that are not Images under Image's type name are counted
    as bad; a flood of 150 frames as fast as possible is bounded: the
    newest frame wins, the rest are counted as dropped, nothing is lost
    from the accounting, and psg4d ends by itself."""
    intr, frames = video
    domain = random.randrange(200, 232)
    cam = Camera(domain)
    junk = DataWriter(cam.dp, Topic(cam.dp, rt(COLOUR), T.NotAnImage), qos=SENSOR)
    proc = start(domain, tmp_path, "--queue", "2")
    wait_matched(cam, proc)
    for t in range(3):
        junk.write(T.NotAnImage(7, t))
        time.sleep(0.05)
    for t in range(150):
        rgb, depth = frames[t % len(frames)]
        cam.send(STAMP0 + 10**9 + t * 10**6, rgb, depth, intr)
        if t % 10 == 0:
            cam.poll()
    err = finish(cam, proc)
    c = counts(err)
    assert c["bad"] >= 1, c
    assert "/cam/color/image_raw: a 8-byte message without a readable std_msgs/Header" in err, err
    accounted = sum(c[k] for k in ("processed", "dropped", "unpaired", "no_info", "out_of_order", "bad"))
    assert accounted == c["colour"], c
    assert c["processed"] >= 1 and c["dropped"] >= 1, c
    assert len(cam.got["/psg4d/panoptic"]) == c["processed"]


def test_live_without_camera_info_says_what_to_give(video, tmp_path):
    """No CameraInfo and no --intrinsics: an error naming the topic and
    the remedy, after --idle."""
    intr, frames = video
    domain = random.randrange(100, 232)
    cam = Camera(domain)
    args = [str(EXE), "run", "--model", str(REPO / "models" / "demo"), "--source", "ros2",
            "--domain", str(domain), "--rgb-topic", COLOUR, "--depth-topic", DEPTH,
            "--info-topic", "/cam/nothing/camera_info", "--idle", "2s", "--emit", str(tmp_path / "a.jsonl")]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not all(len(w.get_matched_subscriptions()) > 0 for w in (cam.rgb, cam.depth)):
        assert time.time() - t0 < 20 and proc.poll() is None
        time.sleep(0.05)
    t = 0
    while proc.poll() is None and time.time() - t0 < 60:
        rgb, depth = frames[t % len(frames)]
        h, w = depth.shape
        head = T.Header(T.stamp_of(STAMP0 + t * 66_666_667), FRAME_ID)
        cam.rgb.write(T.Image(head, h, w, "rgb8", 0, w * 3, rgb.tobytes()))
        cam.depth.write(T.Image(head, h, w, "16UC1", 0, w * 2, depth.tobytes()))
        t += 1
        time.sleep(1 / 15)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 2, err  # psg4d's exit status for an error
    assert ("no sensor_msgs/CameraInfo on /cam/nothing/camera_info within 2.0 s while colour frames arrive: "
            "give the colour camera's intrinsics with --intrinsics fx,fy,cx,cy, or its topic with --info-topic") in err, err
