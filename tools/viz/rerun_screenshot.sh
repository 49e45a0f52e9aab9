#!/usr/bin/env bash
# A screenshot of psg4d's Rerun recording as a user sees it: the real
# viewer, opened on the recording with the layout the recording carries,
# rendered off screen (Xvfb, Mesa's software Vulkan driver).
#
#   tools/viz/rerun_screenshot.sh OUT.png [PSG4D]
#
# PSG4D is a psg4d binary built with `--features rerun` (default:
# target/release/psg4d). Needs the viewer of the same Rerun version as the
# SDK psg4d is built with (pip install rerun-sdk==0.36.3, `rerun` on PATH)
# and, from Debian, xvfb and mesa-vulkan-drivers.
set -euo pipefail
out=$1
psg4d=${2:-target/release/psg4d}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$psg4d" simulate --preset gta --scene drink-drop --videos 1 --frames 150 --size 320x240 --seed 77 --split test --out "$tmp/sim" > /dev/null
"$psg4d" infer --model models/demo --video "$tmp/sim/gta_test_0000" --out "$tmp/graph.json" > /dev/null
# Every 10th frame: the viewer takes its screenshot about a second after
# it starts, and a 150-frame recording (185 MiB of point clouds) has not
# loaded by then; 15 frames (12 MB) have, relations and tracks included.
"$psg4d" viz --video "$tmp/sim/gta_test_0000" --graph "$tmp/graph.json" --every 10 --rerun "$tmp/demo.rrd" > /dev/null
rm -f "$out"
# The viewer saves the screenshot, then may panic on its way out
# (rerun 0.36.3: "Failed to take store hub from the Viewer"): the PNG is
# what counts.
xvfb-run -a -s "-screen 0 1600x1000x24" env WGPU_BACKEND=vulkan \
  rerun "$tmp/demo.rrd" --window-size 1600x1000 --screenshot-to "$out" > "$tmp/viewer.log" 2>&1 || true
if [ ! -s "$out" ]; then
  cat "$tmp/viewer.log" >&2
  echo "no screenshot written to $out" >&2
  exit 1
fi
echo "screenshot: $out"
