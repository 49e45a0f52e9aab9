#!/usr/bin/env python3
"""Benchmarks of the psg4d Python module (run it from the repository root):

    python crates/psg4d-py/bench.py            # needs numpy and pycocotools
    RAYON_NUM_THREADS=1 python crates/psg4d-py/bench.py   # one core for psg4d

1. psg4d.mask against pycocotools.mask: iou of 200 x 200 pairs of 480 x 640
   object masks (unions of ellipses), and encode / decode / merge /
   frPyObjects on the same masks. Results are checked to be identical.
2. psg4d.eval against a straightforward numpy evaluator of the paper
   protocol (docs/formats.md 3.1; tubes decoded with numpy, volume IoUs
   cached per tube pair) and against the `psg4d eval` binary when it is
   built, on a simulated dataset with perturbed predictions. R@K is checked
   to agree.

Each time is the best of --repeat runs. Ratios > 1 mean psg4d is faster.
"""

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import psg4d
import psg4d.mask as pm

REPO = Path(__file__).resolve().parents[2]


def best(f, repeat):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def object_masks(rng, n, h=480, w=640):
    y, x = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w, n), np.uint8, order="F")
    for i in range(n):
        m = np.zeros((h, w), bool)
        cy, cx = rng.uniform(0.2 * h, 0.8 * h), rng.uniform(0.2 * w, 0.8 * w)
        for _ in range(rng.integers(1, 4)):
            ry, rx = rng.uniform(10, h / 4), rng.uniform(10, w / 4)
            oy, ox = rng.normal(0, 30, 2)
            m |= ((y - cy - oy) / ry) ** 2 + ((x - cx - ox) / rx) ** 2 <= 1
        out[:, :, i] = m
    return out


def line(what, ours, theirs, name="pycocotools"):
    print(f"  {what:<34} psg4d {ours * 1e3:9.2f} ms   {name} {theirs * 1e3:9.2f} ms   ratio {theirs / ours:6.2f}x")


def bench_mask(args):
    import pycocotools.mask as cm

    rng = np.random.default_rng(2026)
    n = args.pairs
    masks = object_masks(rng, 2 * n)
    dt_m, gt_m = np.asfortranarray(masks[:, :, :n]), np.asfortranarray(masks[:, :, n:])
    dt, gt = cm.encode(dt_m), cm.encode(gt_m)
    crowd = [0] * n
    runs = np.mean([len(r["counts"]) for r in dt])
    print(f"mask: {n} x {n} pairs of 480x640 masks (mean area {cm.area(dt).mean():.0f} px, "
          f"{runs:.0f} counts bytes per RLE), best of {args.repeat}")
    t_ours, a = best(lambda: pm.iou(dt, gt, crowd), args.repeat)
    t_them, b = best(lambda: cm.iou(dt, gt, crowd), args.repeat)
    assert np.array_equal(a, b), "iou differs from pycocotools"
    line(f"iou {n}x{n}", t_ours, t_them)
    print(f"    per pair: psg4d {t_ours / n / n * 1e6:.3f} us, pycocotools {t_them / n / n * 1e6:.3f} us; "
          f"{(a > 0).mean() * 100:.1f} % of pairs overlap")
    crowd1 = [1] * n
    t_ours, a = best(lambda: pm.iou(dt, gt, crowd1), args.repeat)
    t_them, b = best(lambda: cm.iou(dt, gt, crowd1), args.repeat)
    assert np.array_equal(a, b)
    line(f"iou {n}x{n}, iscrowd=1", t_ours, t_them)
    t_ours, a = best(lambda: pm.encode(dt_m), args.repeat)
    t_them, b = best(lambda: cm.encode(dt_m), args.repeat)
    assert a == b
    line(f"encode {n} masks", t_ours, t_them)
    t_ours, a = best(lambda: pm.decode(dt), args.repeat)
    t_them, b = best(lambda: cm.decode(dt), args.repeat)
    assert np.array_equal(a, b)
    line(f"decode {n} masks", t_ours, t_them)
    t_ours, a = best(lambda: pm.merge(dt), args.repeat)
    t_them, b = best(lambda: cm.merge(dt), args.repeat)
    assert a == b
    line(f"merge {n} masks", t_ours, t_them)
    t_ours, a = best(lambda: (pm.area(dt), pm.toBbox(dt)), args.repeat)
    t_them, b = best(lambda: (cm.area(dt), cm.toBbox(dt)), args.repeat)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    line(f"area + toBbox {n} masks", t_ours, t_them)
    polys = []
    for _ in range(n):
        k = int(rng.integers(6, 40))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(20, 200) * rng.uniform(0.5, 1, k)
        cx, cy = rng.uniform(0, 640), rng.uniform(0, 480)
        polys.append(np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], 1).ravel().tolist())
    t_ours, a = best(lambda: pm.frPyObjects(polys, 480, 640), args.repeat)
    t_them, b = best(lambda: cm.frPyObjects(polys, 480, 640), args.repeat)
    assert a == b
    line(f"frPyObjects {n} polygons", t_ours, t_them)


def perturb(graph, rng, extra):
    g = json.loads(json.dumps(graph))
    for i, e in enumerate(g["entities"]):
        e["score"] = 0.9
        if i % 3 == 1:
            masks = []
            for m in e["tube"]["masks"]:
                bits = np.roll(pm.decode(m), 4, axis=1)
                r = pm.encode(np.asfortranarray(bits))
                masks.append({"size": r["size"], "counts": r["counts"].decode()})
            e["tube"]["masks"] = masks
    preds, ids = g["vocabulary"]["predicates"], [e["id"] for e in g["entities"]]
    rels = [dict(r, score=float(rng.random())) for r in g["relations"] if rng.random() > 0.2]
    n = g["num_frames"]
    for _ in range(extra):
        s, o = rng.choice(ids, 2, replace=False)
        a = int(rng.integers(n))
        rels.append({"subject": int(s), "object": int(o), "predicate": preds[int(rng.integers(len(preds)))],
                     "score": float(rng.random()), "spans": [[a, int(min(n - 1, a + rng.integers(3, 30)))]]})
    rels.sort(key=lambda r: -r["score"])
    g["relations"] = rels
    return g


def numpy_recall(gt_graphs, pred_graphs, ks):
    """The paper protocol (docs/formats.md 3.1) in numpy: R@K in percent."""
    soft = {k: [] for k in ks}
    for vid, g in gt_graphs.items():
        p = pred_graphs.get(vid)
        if p is None:
            for k in ks:
                soft[k] += [0.0] * len(g["relations"])
            continue
        cache = {}

        def tube(graph, side, eid):
            key = (side, eid)
            if key not in cache:
                e = next(e for e in graph["entities"] if e["id"] == eid)
                t = e["tube"]
                cache[key] = (e["category"], {f: pm.decode(m).astype(bool) for f, m in zip(t["frames"], t["masks"])})
            return cache[key]

        viou = {}

        def vol_iou(ge, pe):
            if (ge, pe) not in viou:
                _, a = tube(g, "g", ge)
                _, b = tube(p, "p", pe)
                inter = sum(int(np.count_nonzero(a[f] & b[f])) for f in a.keys() & b.keys())
                union = sum(int(np.count_nonzero(m)) for m in a.values()) + \
                    sum(int(np.count_nonzero(m)) for m in b.values()) - inter
                viou[(ge, pe)] = inter / union if union else 0.0
            return viou[(ge, pe)]

        def frames(spans):
            out = set()
            for s, e in spans:
                out.update(range(s, e + 1))
            return out

        rels = p["relations"]
        if all("score" in r for r in rels):
            rels = sorted(rels, key=lambda r: -r["score"])  # stable: ties keep file order
        for gr in g["relations"]:
            gs, go = tube(g, "g", gr["subject"])[0], tube(g, "g", gr["object"])[0]
            fg = frames(gr["spans"])
            best_at = []
            best_so_far = 0.0
            for pr in rels:
                if (pr["predicate"] == gr["predicate"] and tube(p, "p", pr["subject"])[0] == gs
                        and tube(p, "p", pr["object"])[0] == go
                        and vol_iou(gr["subject"], pr["subject"]) > 0.5
                        and vol_iou(gr["object"], pr["object"]) > 0.5):
                    fp = frames(pr["spans"])
                    best_so_far = max(best_so_far, len(fg & fp) / len(fg | fp))
                best_at.append(best_so_far)
            for k in ks:
                soft[k].append(best_at[min(k, len(best_at)) - 1] if best_at else 0.0)
    return {k: 100.0 * float(np.mean(v)) if v else 0.0 for k, v in soft.items()}


def cli_binary():
    env = os.environ.get("PSG4D_BIN")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        p = REPO / "target" / profile / "psg4d"
        if p.is_file():
            return p
    return None


def bench_eval(args):
    rng = np.random.default_rng(5)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        gt_root, pred_dir = tmp / "gt", tmp / "pred"
        pred_dir.mkdir()
        t0 = time.perf_counter()
        psg4d.simulate("hoi", videos=args.videos, frames=args.frames, size="320x240", seed=3, out=str(gt_root))
        t_sim = time.perf_counter() - t0
        ds = psg4d.Dataset(gt_root)
        gt_graphs, pred_graphs = {}, {}
        for vid in ds.video_ids:
            gt_graphs[vid] = ds.scene_graph(vid)
            pred_graphs[vid] = perturb(gt_graphs[vid], rng, extra=60)
            (pred_dir / f"{vid}.json").write_text(json.dumps(pred_graphs[vid]))
        n_rel = sum(len(g["relations"]) for g in gt_graphs.values())
        n_pred = sum(len(g["relations"]) for g in pred_graphs.values())
        size = sum(p.stat().st_size for p in pred_dir.iterdir()) + sum(
            p.stat().st_size for p in gt_root.rglob("scene_graph.json"))
        print(f"eval: {args.videos} hoi videos x {args.frames} frames at 320x240 (simulated in {t_sim:.1f} s), "
              f"{n_rel} ground-truth / {n_pred} predicted relations, {size / 2**20:.1f} MiB of JSON, "
              f"best of {args.repeat}")
        ks = [20, 50, 100]
        t_ours, rep = best(lambda: psg4d.eval(str(gt_root), str(pred_dir)), args.repeat)
        t_np, ref = best(lambda: numpy_recall(gt_graphs, pred_graphs, ks), max(1, args.repeat // 3))
        for k in ks:
            assert abs(rep["recall"][str(k)]["R"] - ref[k]) < 1e-9, (k, rep["recall"][str(k)]["R"], ref[k])
        print("  R@20/50/100 = " + " / ".join(f"{rep['recall'][str(k)]['R']:.2f}" for k in ks)
              + " (psg4d.eval and the numpy evaluator agree)")
        line("psg4d.eval (files) vs numpy", t_ours, t_np, "numpy")
        t_dict, rep2 = best(lambda: psg4d.eval(gt_graphs, pred_graphs), args.repeat)
        assert rep2["recall"] == rep["recall"]
        line("psg4d.eval (dicts) vs numpy", t_dict, t_np, "numpy")
        exe = cli_binary()
        if exe is None:
            print("  (no psg4d binary: cargo build --release -p psg4d-cli for the CLI comparison)")
            return
        out = tmp / "cli.json"
        t_cli, _ = best(lambda: subprocess.run([str(exe), "eval", "--gt", str(gt_root), "--pred", str(pred_dir),
                                                "--json", str(out)], check=True, capture_output=True), args.repeat)
        assert json.loads(out.read_text()) == rep, "psg4d.eval differs from the CLI"
        line(f"psg4d.eval vs CLI ({exe.parent.name})", t_ours, t_cli, "CLI  ")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--videos", type=int, default=6)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", choices=["mask", "eval"])
    args = ap.parse_args()
    print(f"psg4d {psg4d.__version__}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', '(all)')}")
    if args.only in (None, "mask"):
        bench_mask(args)
    if args.only in (None, "eval"):
        bench_eval(args)


if __name__ == "__main__":
    main()
