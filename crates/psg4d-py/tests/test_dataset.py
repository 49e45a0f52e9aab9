"""psg4d.Dataset / psg4d.Video on every layout: lengths, ids, frames as
numpy arrays, scene graphs as dicts, consistency between the layouts."""

import json
import pickle

import numpy as np
import pytest

import psg4d
import psg4d.mask as pm
from conftest import SIM


def same_json(a, b):
    """Equal JSON values; floats to 1e-15 relative (the Rust side parses
    floats with serde_json's fast parser, which may be one ulp off)."""
    if isinstance(a, float) or isinstance(b, float):
        return a == pytest.approx(b, rel=1e-15, abs=1e-300)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_json(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same_json(x, y) for x, y in zip(a, b))
    return a == b


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    """The same gta simulation written in all three layouts."""
    root = tmp_path_factory.mktemp("layouts")
    out = {}
    for layout in ("native", "gta", "hoi"):
        out[layout] = root / layout
        psg4d.simulate("gta", out=str(out[layout]), layout=layout, **SIM)
    return out


def test_native_dataset_basics(hoi_native):
    ds = psg4d.Dataset(str(hoi_native))
    listing = json.loads((hoi_native / "dataset.json").read_text())
    assert len(ds) == SIM["videos"] and ds.layout == "native"
    assert ds.video_ids == [v if isinstance(v, str) else v["id"] for v in listing["videos"]]
    assert set(ds.splits) <= {"train", "val", "test"}
    assert sorted(sum(ds.splits.values(), [])) == sorted(ds.video_ids)
    assert "predicates" in ds.vocabulary and ds.video_ids[0] in ds
    v0, vl = ds[0], ds[-1]
    assert v0.id == ds.video_ids[0] and vl.id == ds.video_ids[-1]
    assert ds[ds.video_ids[1]].id == ds.video_ids[1] == ds.video(ds.video_ids[1]).id
    with pytest.raises(IndexError):
        ds[len(ds)]
    with pytest.raises(KeyError):
        ds["no_such_video"]
    assert [v.id for v in ds] == ds.video_ids  # iteration via __getitem__
    assert "psg4d.Dataset(" in repr(ds) and "psg4d.Video(" in repr(v0)


def test_frames_are_numpy_arrays_matching_the_scene_graph(hoi_native):
    ds = psg4d.Dataset(hoi_native)
    v = ds[0]
    w, h = map(int, SIM["size"].split("x"))
    assert (v.num_frames, len(v), v.height, v.width) == (SIM["frames"], SIM["frames"], h, w)
    assert v.fps == 15.0
    g = v.scene_graph
    assert g["video_id"] == v.id and g["num_frames"] == v.num_frames
    assert g == ds.scene_graph(v.id)
    assert same_json(g, json.loads((hoi_native / v.id / "scene_graph.json").read_text()))
    for t in (0, v.num_frames - 1):
        f = v.frame(t)
        assert set(f) == {"t", "rgb", "depth", "panoptic", "camera"} and f["t"] == t
        assert f["rgb"].dtype == np.uint8 and f["rgb"].shape == (h, w, 3)
        assert f["depth"].dtype == np.float32 and f["depth"].shape == (h, w)
        assert f["panoptic"].dtype == np.uint32 and f["panoptic"].shape == (h, w)
        assert f["camera"]["camera_to_world"].shape == (4, 4)
        assert f["camera"]["intrinsics"]["width"] == w
        assert (f["depth"] > 0).mean() > 0.9 and np.isfinite(f["depth"]).all()
        assert np.array_equal(f["rgb"], v.rgb(t)) and np.array_equal(f["panoptic"], v.panoptic(t))
        assert np.array_equal(f["depth"], v.depth(t))
        # Every entity's mask at t is exactly its panoptic pixels.
        seen = 0
        for e in g["entities"]:
            frames = e["tube"]["frames"]
            if t in frames:
                m = pm.decode(e["tube"]["masks"][frames.index(t)])
                assert np.array_equal(m.astype(bool), f["panoptic"] == e["id"]), e["id"]
                seen += 1
        assert seen > 0
    assert np.array_equal(v[-1]["rgb"], v.frame(v.num_frames - 1)["rgb"])
    with pytest.raises(IndexError):
        v.frame(v.num_frames)


def test_every_layout_reads_the_same_pixels(layouts):
    native = psg4d.Dataset(layouts["native"])
    gta = psg4d.Dataset(layouts["gta"])
    hoi = psg4d.Dataset(layouts["hoi"])
    assert (native.layout, gta.layout, hoi.layout) == ("native", "gta", "hoi")
    assert len(native) == len(gta) == len(hoi) == SIM["videos"]
    for i in range(len(native)):
        a, b, c = native[i], gta[i], hoi[i]
        assert a.num_frames == b.num_frames == c.num_frames
        for t in (0, a.num_frames // 2):
            fa, fb, fc = a.frame(t), b.frame(t), c.frame(t)
            # BMP and PNG are lossless; HOI's JPEG is not.
            assert np.array_equal(fa["rgb"], fb["rgb"])
            assert np.abs(fa["rgb"].astype(int) - fc["rgb"].astype(int)).mean() < 8
            for f in (fb, fc):
                # Same partition of the pixels into entities (ids may differ).
                pairs = set(zip(fa["panoptic"].ravel().tolist(), f["panoptic"].ravel().tolist()))
                assert len(pairs) == len({p for p, _ in pairs}) == len({q for _, q in pairs})
                assert f["depth"].dtype == np.float32
            # Native depth is 16-bit millimetres: 0 past 65.535 m.
            near = fa["depth"] > 0
            assert near.mean() > 0.5
            assert np.allclose(fa["depth"][near], fb["depth"][near], rtol=1e-3, atol=1e-3)
        assert len(b.scene_graph["relations"]) == len(a.scene_graph["relations"])


def test_pickles_for_dataloader_workers(hoi_native):
    ds = psg4d.Dataset(hoi_native)
    again = pickle.loads(pickle.dumps(ds))
    assert again.video_ids == ds.video_ids
    assert np.array_equal(again[0].frame(1)["rgb"], ds[0].frame(1)["rgb"])


def test_torch_style_dataset_wrapper(hoi_native):
    """What the README shows for torch.utils.data.Dataset, without torch."""

    class Frames:
        def __init__(self, root):
            self.ds = psg4d.Dataset(root)
            self.index = [(i, t) for i, v in enumerate(self.ds) for t in range(len(v))]

        def __len__(self):
            return len(self.index)

        def __getitem__(self, j):
            i, t = self.index[j]
            f = self.ds[i].frame(t)
            return np.dstack([f["rgb"] / 255.0, f["depth"]]).astype(np.float32), f["panoptic"].astype(np.int64)

    frames = Frames(hoi_native)
    assert len(frames) == SIM["videos"] * SIM["frames"]
    x, y = frames[5]
    assert x.shape[2] == 4 and y.shape == x.shape[:2]


def test_errors_carry_the_cli_messages(cli, tmp_path):
    r = cli("info", tmp_path, check=False)
    with pytest.raises(psg4d.Psg4dValueError) as e:
        psg4d.Dataset(tmp_path)
    assert str(e.value).startswith(f"{tmp_path}: not a dataset: expected dataset.json")
    assert f"error: {e.value}" in r.stderr
