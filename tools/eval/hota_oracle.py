"""Writes crates/psg4d-eval/tests/fixtures/hota_cases.json: random tracking
cases and their HOTA as the `trackeval` package computes it, the oracle of
psg4d-eval's HOTA test (`hota_oracle` in tests/it).

    python -m venv /tmp/tev && /tmp/tev/bin/pip install trackeval numpy scipy
    /tmp/tev/bin/python tools/eval/hota_oracle.py
"""
import json
import sys

import numpy as np
from trackeval.metrics import HOTA

FIELDS = ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]


def case(rng, n_frames, n_gt, n_pred, p_present):
    """Ground-truth tracks present at random, predictions that follow them
    with noise, switches and false positives; similarity in [0, 1]."""
    frames = []
    follow = rng.integers(0, n_pred, size=n_gt)
    for t in range(n_frames):
        gt = [i for i in range(n_gt) if rng.random() < p_present]
        if rng.random() < 0.15:  # an identity switch from here on
            i = rng.integers(0, n_gt)
            follow[i] = rng.integers(0, n_pred)
        pred = sorted({int(follow[i]) for i in gt if rng.random() < 0.85} |
                      {int(j) for j in range(n_pred) if rng.random() < 0.1})
        sim = np.zeros((len(gt), len(pred)))
        for a, i in enumerate(gt):
            for b, j in enumerate(pred):
                if follow[i] == j:
                    sim[a, b] = rng.uniform(0.3, 1.0)
                elif rng.random() < 0.2:
                    sim[a, b] = rng.uniform(0.0, 0.4)
        frames.append({"gt": gt, "pred": pred, "similarity": sim.round(6).flatten().tolist()})
    return frames


def score(frames, n_gt, n_pred):
    data = {
        "num_gt_ids": n_gt,
        "num_tracker_ids": n_pred,
        "num_gt_dets": sum(len(f["gt"]) for f in frames),
        "num_tracker_dets": sum(len(f["pred"]) for f in frames),
        "gt_ids": [np.array(f["gt"], dtype=int) for f in frames],
        "tracker_ids": [np.array(f["pred"], dtype=int) for f in frames],
        "similarity_scores": [
            np.array(f["similarity"]).reshape(len(f["gt"]), len(f["pred"])) for f in frames
        ],
    }
    return HOTA().eval_sequence(data)


def main():
    rng = np.random.default_rng(2026)
    videos = []
    for (n_frames, n_gt, n_pred) in [(12, 2, 3), (30, 4, 6), (20, 3, 3), (40, 5, 8)]:
        frames = case(rng, n_frames, n_gt, n_pred, 0.8)
        videos.append({"frames": frames, "n_gt": n_gt, "n_pred": n_pred})
    metric = HOTA()
    per = {str(k): score(v["frames"], v["n_gt"], v["n_pred"]) for k, v in enumerate(videos)}
    for k, v in enumerate(videos):
        v["expected"] = {f: float(np.mean(per[str(k)][f])) for f in FIELDS}
    combined = metric.combine_sequences(per)
    out = {
        "videos": videos,
        "combined": {f: float(np.mean(combined[f])) for f in FIELDS},
        "made_by": "tools/eval/hota_oracle.py with trackeval's HOTA",
    }
    path = "crates/psg4d-eval/tests/fixtures/hota_cases.json"
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
