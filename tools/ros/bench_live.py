#!/usr/bin/env python3
"""Live ROS 2 benchmark: Cyclone DDS (Python) publishes a simulated
camera at a fixed rate on loopback, `psg4d run --source ros2` processes it
with the shipped demo model and publishes its results; this prints the
share of frames dropped, psg4d's own receipt-to-publish latency, the
end-to-end latency (this script's send to its receipt of the panoptic
image) and psg4d's peak resident memory.

    python tools/ros/bench_live.py [--frames 1000] [--size 320x240] [--rate 15] [--bin target/release/psg4d]

The frames are those of one simulated drink-drop video (90 frames),
played over and over with increasing stamps. Needs cyclonedds, numpy and
pillow.
"""

import argparse
import json
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from PIL import Image as PILImage

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ros2_types as T  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SENSOR = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
RESULTS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000))


def hwm(pid):
    """(peak, current) resident memory of `pid` in MiB, or None."""
    try:
        vals = {}
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(("VmHWM:", "VmRSS:")):
                vals[line[:5]] = int(line.split()[1]) / 1024
        return vals["VmHWM"], vals["VmRSS"]
    except (OSError, KeyError):
        return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--rate", type=float, default=15.0)
    ap.add_argument("--window", default="5s")
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "psg4d"))
    ap.add_argument("--model", default=str(REPO / "models" / "demo"))
    ap.add_argument("--stderr", help="also write psg4d's stderr to this file")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="psg4d-bench-live-"))
    subprocess.run([a.bin, "simulate", "--preset", "gta", "--scene", "drink-drop", "--videos", "1",
                    "--frames", "90", "--size", a.size, "--seed", "77", "--split", "test",
                    "--out", str(tmp / "sim")], check=True, capture_output=True)
    v = tmp / "sim" / "gta_test_0000"
    intr = json.loads((v / "camera.json").read_text())["intrinsics"]
    frames = [(np.array(PILImage.open(v / "rgb" / f"{t:06d}.png").convert("RGB")).tobytes(),
               np.array(PILImage.open(v / "depth" / f"{t:06d}.png")).astype("<u2").tobytes())
              for t in range(90)]
    h, w = intr["height"], intr["width"]
    domain = random.randrange(100, 232)
    dp = DomainParticipant(domain)
    wr = DataWriter(dp, Topic(dp, "rt/cam/color/image_raw", T.Image), qos=SENSOR)
    wd = DataWriter(dp, Topic(dp, "rt/cam/aligned_depth_to_color/image_raw", T.Image), qos=SENSOR)
    wi = DataWriter(dp, Topic(dp, "rt/cam/color/camera_info", T.CameraInfo), qos=SENSOR)
    rp = DataReader(dp, Topic(dp, "rt/psg4d/panoptic", T.Image), qos=RESULTS)
    proc = subprocess.Popen([a.bin, "run", "--model", a.model, "--source", "ros2", "--domain", str(domain),
                             "--rgb-topic", "/cam/color/image_raw",
                             "--depth-topic", "/cam/aligned_depth_to_color/image_raw",
                             "--window", a.window, "--idle", "3s", "--emit", str(tmp / "actions.jsonl")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err_lines = []
    threading.Thread(target=lambda: err_lines.extend(proc.stderr), daemon=True).start()
    t0 = time.time()
    while not (wr.get_matched_subscriptions() and wd.get_matched_subscriptions()
               and rp.get_matched_publications()):
        if time.time() - t0 > 60 or proc.poll() is not None:
            sys.exit("psg4d's endpoints were not discovered:\n" + "".join(err_lines))
        time.sleep(0.05)
    sent_at, got_at = {}, {}
    peak = {}
    stamp0 = 1_700_000_000 * 10**9
    start = time.time()
    for t in range(a.frames):
        ns = stamp0 + round(t * 1e9 / a.rate)
        head = T.Header(T.stamp_of(ns), "cam_color_optical_frame")
        rgb, depth = frames[t % len(frames)]
        sent_at[ns] = time.time()
        wr.write(T.Image(head, h, w, "rgb8", 0, w * 3, rgb))
        wd.write(T.Image(head, h, w, "16UC1", 0, w * 2, depth))
        wi.write(T.camera_info(ns, "cam_color_optical_frame", intr))
        for m in rp.take(N=50):
            if isinstance(m, T.Image):
                got_at[T.ns_of(m.header)] = time.time()
        if t + 1 in (500, 1000, 2000, 5000, 10000, 20000):
            peak[t + 1] = hwm(proc.pid)
        late = start + (t + 1) / a.rate - time.time()
        if late > 0:
            time.sleep(late)
    behind = time.time() - (start + a.frames / a.rate)
    peak[a.frames] = hwm(proc.pid)
    while proc.poll() is None:
        for m in rp.take(N=50):
            if isinstance(m, T.Image):
                got_at[T.ns_of(m.header)] = time.time()
        time.sleep(0.02)
    if a.stderr:
        Path(a.stderr).write_text("".join(err_lines))
    if proc.returncode != 0:
        sys.exit("psg4d failed:\n" + "".join(err_lines[-20:]))
    e2e = sorted((got_at[s] - sent_at[s]) * 1e3 for s in got_at if s in sent_at)
    summary = [l.strip() for l in err_lines if l.startswith("ros2: ")]
    counts = [l for l in summary if "received" in l][-1]
    latency = [l for l in summary if "receipt to publish" in l][-1]
    processed = int(counts.split(" frames processed")[0].rsplit(" ", 1)[1])
    print(f"{a.frames} frames of {w}x{h} at {a.rate:g} Hz (the publisher ended {behind:+.2f} s from its schedule)")
    print(f"processed {processed} ({100 * processed / a.frames:.1f} %), dropped or lost {a.frames - processed} ({100 * (a.frames - processed) / a.frames:.1f} %)")
    print("psg4d: " + counts.removeprefix("ros2: "))
    print("psg4d: " + latency.removeprefix("ros2: "))
    if e2e:
        print(f"end to end (send -> panoptic received), {len(e2e)} frames: median {e2e[len(e2e) // 2]:.1f} ms, "
              f"p95 {e2e[int(len(e2e) * 0.95)]:.1f} ms")
    print("psg4d peak resident memory (VmHWM) after N frames sent: "
          + ", ".join(f"{n}: {m[0]:.0f} MiB" for n, m in sorted(peak.items()) if m is not None))
    print("psg4d resident memory now (VmRSS) after N frames sent: "
          + ", ".join(f"{n}: {m[1]:.0f} MiB" for n, m in sorted(peak.items()) if m is not None))


if __name__ == "__main__":
    main()
