#!/usr/bin/env bash
# Stage-1 numbers of a segmenter on the test split of a native dataset:
# `psg4d segment` on every test video, then `psg4d eval` against the test
# videos' ground truth only (so no video is scored as missing).
#
#   tools/eval/stage1_test.sh MODEL DATA OUT
#
# Writes OUT/gt/<id>/scene_graph.json (copies), OUT/pred/<id>/..., and
# OUT/eval.json; prints the report (per-category table included).
set -euo pipefail
model=$1 data=$2 out=$3
psg4d=${PSG4D:-target/release/psg4d}
ids=$(python3 -c "import json,sys; print(' '.join(json.load(open(sys.argv[1]))['splits']['test']))" "$data/dataset.json")
mkdir -p "$out/gt" "$out/pred"
for id in $ids; do
  mkdir -p "$out/gt/$id"
  cp "$data/$id/scene_graph.json" "$out/gt/$id/scene_graph.json"
  "$psg4d" segment --model "$model" --video "$data" --id "$id" --out "$out/pred/$id" > /dev/null
done
"$psg4d" eval --gt "$out/gt" --pred "$out/pred" --json "$out/eval.json"
