"""psg4d.eval against `psg4d eval --json` on the same inputs: identical
reports (every number, every list), for folders, files and Python dicts."""

import json

import numpy as np
import pytest

import psg4d
import psg4d.mask as pm


def perturb(graph, rng):
    """A prediction from a ground truth: some tubes shifted, relations
    scored, some dropped, some with a wrong predicate."""
    g = json.loads(json.dumps(graph))
    for i, e in enumerate(g["entities"]):
        e["score"] = float(rng.uniform(0.5, 1.0))
        if i % 3 == 1:
            masks = []
            for m in e["tube"]["masks"]:
                bits = np.roll(pm.decode(m), int(rng.integers(1, 6)), axis=1)
                r = pm.encode(np.asfortranarray(bits))
                masks.append({"size": r["size"], "counts": r["counts"].decode()})
            e["tube"]["masks"] = masks
    preds = g["vocabulary"]["predicates"]
    rels = []
    for r in g["relations"]:
        if rng.random() < 0.25:
            continue
        r = dict(r, score=float(rng.random()))
        rels.append(r)
        if rng.random() < 0.3:
            rels.append(dict(r, predicate=preds[int(rng.integers(len(preds)))], score=float(rng.random())))
    rels.sort(key=lambda r: -r["score"])
    g["relations"] = rels
    return g


@pytest.fixture(scope="module")
def preds(hoi_native, tmp_path_factory):
    rng = np.random.default_rng(11)
    ds = psg4d.Dataset(hoi_native)
    out = tmp_path_factory.mktemp("pred")
    graphs = {}
    for vid in ds.video_ids:
        g = perturb(ds.scene_graph(vid), rng)
        graphs[vid] = g
        (out / f"{vid}.json").write_text(json.dumps(g))
    return out, graphs


def test_ground_truth_against_itself_scores_100(hoi_native):
    rep = psg4d.eval(str(hoi_native), str(hoi_native))
    assert rep["protocol"] == "psg4d" and rep["k"] == [20, 50, 100]
    assert rep["ground_truth_relations"] > 0
    for k in ("20", "50", "100"):
        assert rep["recall"][k]["R"] == pytest.approx(100.0)
    assert rep["inputs"] == {"ground_truth": str(hoi_native), "predictions": str(hoi_native)}


@pytest.mark.parametrize(
    "protocol,k",
    [("psg4d", None), ("pvsg", None), ("vidvrd", None), ("psg4d", (1, 5, 10)), ("pvsg", [3])],
)
def test_identical_to_the_cli(cli, hoi_native, preds, tmp_path, protocol, k):
    pred_dir, _ = preds
    out = tmp_path / "report.json"
    args = ["eval", "--gt", hoi_native, "--pred", pred_dir, "--protocol", protocol, "--json", out]
    if k is not None:
        args += ["--k", ",".join(map(str, k))]
    cli(*args)
    ours = psg4d.eval(str(hoi_native), str(pred_dir), protocol=protocol, k=k)
    theirs = json.loads(out.read_text())
    assert ours == theirs
    assert 0 < ours["recall"][str((k or [20])[0])]["R"] < 100


def test_single_files_identical_to_the_cli(cli, hoi_native, preds, tmp_path):
    pred_dir, _ = preds
    vid = psg4d.Dataset(hoi_native).video_ids[0]
    gt_file = hoi_native / vid / "scene_graph.json"
    pred_file = pred_dir / f"{vid}.json"
    out = tmp_path / "one.json"
    cli("eval", "--gt", gt_file, "--pred", pred_file, "--json", out)
    assert psg4d.eval(str(gt_file), str(pred_file)) == json.loads(out.read_text())


def test_dicts_and_lists_give_the_numbers_of_the_files(hoi_native, preds):
    pred_dir, graphs = preds
    from_files = psg4d.eval(hoi_native, pred_dir)  # os.PathLike works too
    gt_dicts = {vid: json.loads((hoi_native / vid / "scene_graph.json").read_text()) for vid in graphs}
    for gt, pred in [
        (gt_dicts, graphs),
        (list(gt_dicts.values()), list(graphs.values())),
        (str(hoi_native), graphs),
    ]:
        rep = psg4d.eval(gt, pred)
        assert {k: v for k, v in rep.items() if k != "inputs"} == {
            k: v for k, v in from_files.items() if k != "inputs"
        }
    vid = next(iter(graphs))
    one = psg4d.eval(gt_dicts[vid], graphs[vid], protocol="vidvrd", k="10,20")
    assert one["videos"] == 1 and one["k"] == [10, 20] and "vidvrd" in one
    assert one["inputs"] == {"ground_truth": "<dict>", "predictions": "<dict>"}


def test_missing_predictions_and_unknown_videos_are_listed(hoi_native, preds):
    _, graphs = preds
    ids = sorted(graphs)
    part = {vid: graphs[vid] for vid in ids[1:]}
    rep = psg4d.eval(str(hoi_native), part)
    assert rep["missing_predictions"] == ids[:1]
    gt_one = {ids[0]: json.loads((hoi_native / ids[0] / "scene_graph.json").read_text())}
    rep = psg4d.eval(gt_one, graphs)
    assert rep["unknown_predictions"] == ids[1:]


def test_errors_carry_the_cli_messages(cli, hoi_native, tmp_path):
    missing = tmp_path / "nowhere.json"
    r = cli("eval", "--gt", hoi_native, "--pred", missing, check=False)
    assert r.returncode != 0
    with pytest.raises(psg4d.Psg4dOSError) as e:
        psg4d.eval(str(hoi_native), str(missing))
    assert isinstance(e.value, OSError)
    assert f"error: {e.value}" in r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "psg4d-scene-graph", "version": 1}')
    r = cli("eval", "--gt", hoi_native, "--pred", bad, check=False)
    with pytest.raises(psg4d.Psg4dValueError) as e:
        psg4d.eval(str(hoi_native), str(bad))
    assert f"error: {e.value}" in r.stderr
    r = cli("eval", "--gt", hoi_native, "--pred", hoi_native, "--k", "0", check=False)
    with pytest.raises(ValueError) as e:
        psg4d.eval(str(hoi_native), str(hoi_native), k=[0])
    assert f"error: {e.value}" in r.stderr


def test_bad_arguments(hoi_native, preds):
    _, graphs = preds
    with pytest.raises(ValueError, match="protocol"):
        psg4d.eval(str(hoi_native), graphs, protocol="coco")
    vid = next(iter(graphs))
    with pytest.raises(ValueError, match="expected .* \\(from the key\\)"):
        psg4d.eval(str(hoi_native), {"other": graphs[vid]})
    with pytest.raises(psg4d.Psg4dValueError, match=r"^pred: at \$: missing field"):
        psg4d.eval(str(hoi_native), {"format": "psg4d-scene-graph"})
    with pytest.raises(TypeError):
        psg4d.eval(str(hoi_native), 42)
