#!/usr/bin/env bash
# End-to-end relation recall of a model on a dataset's test split:
#   tools/eval/rel_test.sh MODEL DATA OUT [SPLIT]
# runs `psg4d infer` on every video of SPLIT (default test), then scores
# the predictions against those videos' ground truth alone.
set -euo pipefail
model=$1 data=$2 out=$3 split=${4:-test}
bin=${PSG4D:-target/release/psg4d}
mkdir -p "$out/pred" "$out/gt"
ids=$(python3 -c "import json,sys; print(' '.join(json.load(open(sys.argv[1]+'/dataset.json'))['splits'][sys.argv[2]]))" "$data" "$split")
for id in $ids; do
  "$bin" infer --model "$model" --video "$data" --id "$id" --out "$out/pred/$id.json" > /dev/null
  cp "$data/$id/scene_graph.json" "$out/gt/$id.json"
done
"$bin" eval --gt "$out/gt" --pred "$out/pred" --json "$out/eval.json" | tee "$out/eval.txt"
