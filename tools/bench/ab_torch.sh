#!/usr/bin/env bash
# Back-to-back rounds against PyTorch (issue 13's comparison): each round
# runs tools/bench/torch_cpu_small.py, then our kernels bench's profile
# modes for the same rows (the step as two halves on two threads, one
# inference frame). Run by hand, never by CI: it needs torch and scipy in
# a throw-away venv (TORCH_PY, default /tmp/torchvenv/bin/python).
#
#   tools/bench/ab_torch.sh [ROUNDS]        # default 3
#   INFERENCE_ONLY=1 tools/bench/ab_torch.sh 8   # short rounds, frames only
#
# The machine's speed drifts from minute to minute, so compare within a
# round and take medians over rounds.
set -euo pipefail
rounds=${1:-3}
py=${TORCH_PY:-/tmp/torchvenv/bin/python}
cd "$(dirname "$0")/../.."
bin=$(cargo bench -p psg4d-model --bench kernels --no-run --message-format=json 2>/dev/null |
  python3 -c "import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get('reason') == 'compiler-artifact' and m['target']['name'] == 'kernels' and m.get('executable'):
        print(m['executable'])")
only=${INFERENCE_ONLY:+--inference-only}
torch_reps=${INFERENCE_ONLY:+20}
for i in $(seq "$rounds"); do
  echo "== round $i: PyTorch"
  "$py" tools/bench/torch_cpu_small.py --threads 2 --reps "${torch_reps:-5}" $only 2>&1 | grep -E "^\| (128x160|240x320|256x320)"
  echo "== round $i: psg4d"
  if [ -z "$only" ]; then
    for m in split:128x160 split:240x320; do echo -n "$m "; PSG4D_BENCH_REPS=5 PSG4D_BENCH_PROFILE=$m "$bin"; done
  fi
  for m in infer:128x160 infer:240x320; do echo -n "$m "; PSG4D_BENCH_REPS=5 PSG4D_BENCH_PROFILE=$m "$bin"; done
done
