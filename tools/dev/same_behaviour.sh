#!/usr/bin/env bash
# Compares two psg4d binaries on the same jobs, for changes that must not
# change behaviour (restructuring): help texts, simulate, train seg,
# train rel, bench table and the demo. Wall-clock numbers are masked;
# everything else must be byte-identical.
#
#   tools/dev/same_behaviour.sh OLD_BINARY NEW_BINARY WORK_DIR [OLD_MODELS]
# (run from the repository root: the new binary uses ./models; the old one
# OLD_MODELS, the models/ folder of the old checkout, default ./models —
# give it when the change renamed model folders or their config fields)
set -euo pipefail
old="$1"; new="$2"; work="$3"
models_new="$(realpath models)"
models_old="$(realpath "${4:-models}")"
# The point-cloud model of each side (renamed hoi_points_dknet → hoi_cloud_160).
cloud_of() { if [ -d "$1/hoi_cloud_160" ]; then echo "$1/hoi_cloud_160"; else echo "$1/hoi_points_dknet"; fi; }
rm -rf "$work"; mkdir -p "$work"
fail=0
same() { # same WHAT A B
  if diff -r "$2" "$3" >"$work/diff.txt" 2>&1; then echo "same: $1"; else echo "DIFFERENT: $1"; head -20 "$work/diff.txt"; fail=1; fi
}
mask() { # wall-clock numbers in printed lines and metrics
  sed -E 's/[0-9]+\.[0-9]+ s\b/T s/g; s/\([0-9.]+ frames\/s\)/(F frames\/s)/g; s/in [0-9]+ s/in T s/g; s/took [0-9]+ s/took T s/g; s/\+[0-9]+ s/+T s/g; s/"(train_)?seconds":[0-9.e+-]+/"\1seconds":T/g; s/\| [0-9]+ s \|/| T s |/g; s/, [0-9]+ s$/, T s/' "$1"
}
mask_tree() { # copy a tree with metrics.jsonl and table files masked
  rm -rf "$2"; cp -r "$1" "$2"
  find "$2" \( -name metrics.jsonl -o -name table.md -o -name '*.log' \) -type f | while read -r f; do mask "$f" >"$f.m"; mv "$f.m" "$f"; done
  find "$2" -name table.json -type f | while read -r f; do python3 -c "
import json,sys
d=json.load(open('$f'))
for r in d['rows']: r['train_seconds']=0
json.dump(d,open('$f','w'),indent=1)"; done
}

# Help texts of every command.
for bin in old new; do
  b=${!bin}; mkdir -p "$work/help_$bin"
  for c in "" info validate convert eval "eval merge" simulate points agent viz demo infer run "bench table" "train seg" "train rel" "train pipeline" segment example-data doctor "prepare hoi"; do
    $b $c --help 2>&1 | sed "s#Usage: $(basename "$b")#Usage: psg4d#" >"$work/help_$bin/${c// /_}.txt" || true
  done
done
same "help texts" "$work/help_old" "$work/help_new"

# Data (simulate is one code path in both).
for bin in old new; do
  ${!bin} simulate --preset hoi --videos 8 --frames 12 --size 96x64 --seed 4 --out "$work/data_$bin" >/dev/null
done
same "simulate" "$work/data_old" "$work/data_new"
data="$work/data_old"

cat >"$work/seg.json" <<'JSON'
{"model": {"name": "tiny", "depth": "R18", "width": 0.125, "use_depth": true, "pixel_decoder": "fpn", "encoder_layers": 0,
           "hidden_dim": 32, "num_queries": 8, "decoder_layers": 2, "heads": 2, "ffn_dim": 32, "num_classes": 20,
           "input_size": [64, 96], "max_depth": 4.0},
 "train": {"epochs": 2, "batch_size": 2, "lr": 0.001, "weight_decay": 0.05, "warmup_steps": 2, "clip": 1.0, "seed": 3,
           "frame_stride": 2, "val_videos": 1, "panoptic": {"score": 0.5, "overlap": 0.8},
           "tracker": {"embed_weight": 0.5, "gate": 0.6, "start_score": 0.5, "max_age": 5, "momentum": 0.8}}}
JSON
for bin in old new; do
  b=${!bin}; o="$work/run_$bin"; mkdir -p "$o"
  $b train seg --data "$data" --out "$o/seg" --config "$work/seg.json" >"$o/seg.log"
  $b train rel --seg "$o/seg" --data "$data" --out "$o/rel" --epochs 2 >"$o/rel.log"
  $b train rel --seg "$o/seg" --data "$data" --out "$o/rel_gt" --epochs 2 --tubes ground-truth --variant sgg3d >"$o/rel_gt.log"
  $b bench table --data "$data" --seg "$o/seg" --epochs 2 --rows 4,5,7,7* --out "$o/table" >"$o/table.log"
  $b segment --model "$o/seg" --video "$data" --id hoi_test_0000 --out "$o/segment" >"$o/segment.log"
  $b infer --model "$o/rel" --video "$data" --id hoi_test_0000 --out "$o/infer.json" >"$o/infer.log"
  $b calibrate --model "$o/seg" --data "$data" --videos 1 --json "$o/calibrate.json" >"$o/calibrate.log"
  # The point-cloud stage 1 (shipped model): segment, a relation model on
  # its tubes, infer, and its validation scores.
  models="models_$bin"; cloud="$(cloud_of "${!models}")"
  $b segment --model "$cloud" --video "$data" --id hoi_test_0000 --out "$o/segment_cloud" >"$o/segment_cloud.log"
  $b train rel --seg "$cloud" --data "$data" --out "$o/rel_cloud" --epochs 1 >"$o/rel_cloud.log"
  $b infer --model "$o/rel_cloud" --video "$data" --id hoi_test_0000 --out "$o/infer_cloud.json" >"$o/infer_cloud.log"
  $b calibrate --model "$cloud" --data "$data" --videos 1 >"$o/calibrate_cloud.log"
  mask_tree "$o" "$work/masked_$bin"
done
# The logs name their own folder (and the shipped model's): compare with
# those replaced. The relation run on the cloud model records its stage 1's
# path and copies its config.json into seg/, whose name fields were renamed
# (model.name, format, mask_targets): compare the copied weights only.
for bin in old new; do
  models="models_$bin"
  find "$work/masked_$bin" -type f \( -name '*.log' -o -name '*.json' -o -name '*.md' \) -exec sed -i "s#run_$bin#run_X#g; s#$(cloud_of "${!models}")#CLOUD#g" {} +
  rm -f "$work/masked_$bin/rel_cloud/seg/config.json"
done
same "train seg, train rel, bench table, segment, infer, calibrate (RGB-D and cloud)" "$work/masked_old" "$work/masked_new"

# The demo.
for bin in old new; do
  models="models_$bin"
  (cd "$work" && ${!bin} demo --out "demo_$bin" --model "${!models}/demo" >"demo_$bin.log")
  mask "$work/demo_$bin.log" | sed "s#demo_$bin#demo_X#g; s#${!models}#MODELS#g" >"$work/demo_$bin.masked"
  rm -f "$work/demo_$bin.log"
done
same "demo output" "$work/demo_old.masked" "$work/demo_new.masked"
same "demo files" "$work/demo_old" "$work/demo_new"
exit $fail
