"""psg4d.mask against pycocotools.mask itself: the committed fixtures and
seeded random masks, polygons and boxes; results must be identical
(counts bytes, areas, boxes; IoUs equal or within one ulp)."""

import json

import numpy as np
import pytest

import psg4d
import psg4d.mask as pm
from conftest import REPO

cm = pytest.importorskip("pycocotools.mask")

FIXTURES = REPO / "crates/psg4d-core/tests/fixtures/rle_pycocotools.json"


def unpack(case):
    h, w = case["height"], case["width"]
    raw = bytes.fromhex(case["bits"])
    bits = np.unpackbits(np.frombuffer(raw, np.uint8))[: h * w]
    return np.asfortranarray(bits.reshape(h, w).astype(np.uint8))


def same_iou(a, b):
    """Equal, or within one ulp (pycocotools' compiled division)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape and a.dtype == b.dtype
    ulp = np.spacing(np.maximum(np.abs(a), np.abs(b)))
    assert np.all((a == b) | (np.abs(a - b) <= ulp)), (a, b)


def same_rles(ours, theirs):
    assert type(ours) is type(theirs)
    if isinstance(theirs, dict):
        ours, theirs = [ours], [theirs]
    assert len(ours) == len(theirs)
    for o, t in zip(ours, theirs):
        assert list(o.keys()) == ["size", "counts"]
        assert o["size"] == t["size"] and type(o["size"]) is list
        assert type(o["counts"]) is bytes
        assert o["counts"] == t["counts"]


@pytest.fixture(scope="module")
def fixtures():
    return json.loads(FIXTURES.read_text())


def test_fixture_cases_encode_decode_area_bbox(fixtures):
    assert len(fixtures["cases"]) >= 60
    for case in fixtures["cases"]:
        m = unpack(case)
        ours, theirs = pm.encode(m), cm.encode(m)
        same_rles(ours, theirs)
        assert ours["counts"] == case["counts"].encode(), case["name"]
        assert pm.area(ours) == case["area"] == cm.area(theirs)
        assert type(pm.area(ours)) is type(cm.area(theirs))
        bb = pm.toBbox(ours)
        assert bb.dtype == np.float64 and bb.shape == (4,)
        assert np.array_equal(bb, cm.toBbox(theirs))
        assert bb.tolist() == case["bbox"]
        d = pm.decode(ours)
        assert d.dtype == np.uint8 and d.flags.f_contiguous
        assert np.array_equal(d, m) and np.array_equal(d, cm.decode(theirs))
        # str counts are read too, as in pycocotools.
        as_str = {"size": ours["size"], "counts": ours["counts"].decode()}
        assert np.array_equal(pm.decode(as_str), m)


def test_fixture_pairs_merge_and_iou(fixtures):
    cases = fixtures["cases"]
    rles = [{"size": [c["height"], c["width"]], "counts": c["counts"].encode()} for c in cases]
    assert len(fixtures["pairs"]) >= 200
    for p in fixtures["pairs"]:
        a, b = rles[p["a"]], rles[p["b"]]
        u, i = pm.merge([a, b]), pm.merge([a, b], intersect=1)
        same_rles(u, cm.merge([a, b]))
        same_rles(i, cm.merge([a, b], intersect=1))
        assert u["counts"] == p["union"].encode()
        assert i["counts"] == p["intersection"].encode()
        ours = pm.iou([a], [b], [0])
        same_iou(ours, cm.iou([a], [b], [0]))
        same_iou(ours[0, 0], p["iou"])


def random_mask(rng, h, w):
    kind = rng.integers(5)
    if kind == 0:
        m = rng.random((h, w)) < rng.uniform(0.02, 0.98)
    elif kind == 1:
        y, x = np.mgrid[0:h, 0:w]
        m = np.zeros((h, w), bool)
        for _ in range(rng.integers(1, 4)):
            cy, cx = rng.uniform(0, h), rng.uniform(0, w)
            ry, rx = rng.uniform(1, h / 2 + 1), rng.uniform(1, w / 2 + 1)
            m |= ((y - cy) / ry) ** 2 + ((x - cx) / rx) ** 2 <= 1
    elif kind == 2:
        m = np.zeros((h, w), bool)
        y0, x0 = rng.integers(h), rng.integers(w)
        m[y0 : y0 + rng.integers(1, h + 1), x0 : x0 + rng.integers(1, w + 1)] = True
    elif kind == 3:
        m = np.zeros((h, w), bool)
    else:
        m = np.ones((h, w), bool)
    return np.asfortranarray(m.astype(np.uint8))


SHAPES = [(1, 1), (1, 9), (9, 1), (5, 7), (17, 3), (32, 32), (48, 64), (61, 47), (120, 160)]


def test_random_masks_encode_decode_area_bbox():
    rng = np.random.default_rng(1234)
    for h, w in SHAPES:
        for _ in range(12):
            m = random_mask(rng, h, w)
            same_rles(pm.encode(m), cm.encode(m))
        n = int(rng.integers(1, 6))
        batch = np.asfortranarray(np.stack([random_mask(rng, h, w) for _ in range(n)], axis=2))
        ours, theirs = pm.encode(batch), cm.encode(batch)
        same_rles(ours, theirs)
        d = pm.decode(ours)
        assert d.shape == (h, w, n) and d.flags.f_contiguous and d.dtype == np.uint8
        assert np.array_equal(d, cm.decode(theirs)) and np.array_equal(d, batch)
        a = pm.area(ours)
        assert a.dtype == np.uint32 and np.array_equal(a, cm.area(theirs))
        bb = pm.toBbox(ours)
        assert bb.shape == (n, 4) and np.array_equal(bb, cm.toBbox(theirs))


def test_random_merges():
    rng = np.random.default_rng(99)
    for h, w in SHAPES:
        for _ in range(10):
            k = int(rng.integers(1, 5))
            rles = [pm.encode(random_mask(rng, h, w)) for _ in range(k)]
            for inter in (0, 1):
                same_rles(pm.merge(rles, inter), cm.merge(rles, inter))


def test_random_iou_matrices_with_crowd():
    rng = np.random.default_rng(7)
    for h, w in [(48, 64), (120, 160), (31, 17)]:
        dt = [pm.encode(random_mask(rng, h, w)) for _ in range(23)]
        gt = [pm.encode(random_mask(rng, h, w)) for _ in range(17)]
        crowd = rng.integers(0, 2, size=len(gt))
        ours, theirs = pm.iou(dt, gt, crowd), cm.iou(dt, gt, crowd)
        assert ours.shape == (23, 17) and ours.flags.f_contiguous
        same_iou(ours, theirs)
        same_iou(pm.iou(dt, gt, [0] * 17), cm.iou(dt, gt, [0] * 17))


def test_large_iou_matrix_runs_in_parallel_and_matches():
    rng = np.random.default_rng(3)
    dt = [pm.encode(random_mask(rng, 240, 320)) for _ in range(60)]
    gt = [pm.encode(random_mask(rng, 240, 320)) for _ in range(50)]
    same_iou(pm.iou(dt, gt, [0] * 50), cm.iou(dt, gt, [0] * 50))


def test_iou_quirks_match_pycocotools():
    a = pm.encode(np.asfortranarray(np.ones((4, 5), np.uint8)))
    b = pm.encode(np.asfortranarray(np.ones((5, 4), np.uint8)))
    # Different sizes: -1 where the boxes overlap.
    same_iou(pm.iou([a], [b], [0]), cm.iou([a], [b], [0]))
    assert pm.iou([a], [b], [0])[0, 0] == -1.0
    assert pm.iou([], [a], [0]) == [] == cm.iou([], [a], [0])
    assert pm.iou([a], [], []) == []
    with pytest.raises(AssertionError, match="same length as gt"):
        pm.iou([a], [a], [])
    with pytest.raises(Exception, match="unrecognized type"):
        pm.iou(a, [a], [0])
    with pytest.raises(Exception, match="same data type"):
        pm.iou([[0, 0, 2, 2]], [a], [0])
    # Boxes, as lists and arrays, with crowd.
    boxes_d = [[0, 0, 2, 2], [1, 1, 3, 4.5]]
    boxes_g = np.array([[1, 1, 2, 2], [0.5, 0, 1, 1], [9, 9, 1, 1]])
    for crowd in ([0, 0, 0], [1, 0, 1]):
        same_iou(pm.iou(boxes_d, boxes_g, crowd), cm.iou(boxes_d, boxes_g, crowd))
        same_iou(pm.iou(np.array(boxes_d), boxes_g, crowd), cm.iou(np.array(boxes_d), boxes_g, crowd))


def test_single_vs_list_and_edge_cases():
    m = np.asfortranarray(np.array([[0, 1, 1], [1, 0, 1]], np.uint8))
    r = pm.encode(m)
    assert isinstance(r, dict) and isinstance(pm.encode(m[:, :, None]), list)
    assert pm.decode(r).shape == (2, 3) and pm.decode([r]).shape == (2, 3, 1)
    assert type(pm.area(r)) is np.uint32 and pm.area([r]).shape == (1,)
    assert pm.toBbox([]).shape == (0, 4) and pm.area([]).shape == (0,)
    # Non-binary values, 255, bool, empty sizes, like pycocotools.
    for arr in (
        np.array([[0, 1, 2], [2, 1, 0]], np.uint8),
        np.array([[0, 255], [255, 0]], np.uint8),
        np.array([[True, False], [True, True]]),
        np.zeros((0, 4), np.uint8),
        np.zeros((3, 4, 0), np.uint8),
    ):
        arr = np.asfortranarray(arr)
        ours, theirs = pm.encode(arr), cm.encode(arr)
        if isinstance(theirs, list) and not theirs:
            assert ours == []
        else:
            same_rles(ours, theirs)
    assert pm.encode(np.zeros(4, np.uint8)) is None is cm.encode(np.zeros(4, np.uint8))
    with pytest.raises(ValueError, match="not Fortran contiguous"):
        pm.encode(np.zeros((3, 4), np.uint8))
    with pytest.raises(ValueError, match="dtype mismatch"):
        pm.encode(np.zeros((3, 4), np.int64, order="F"))
    # merge of nothing or of masks of different sizes: the empty 0x0 RLE.
    other = pm.encode(np.asfortranarray(np.ones((3, 2), np.uint8)))
    same_rles(pm.merge([]), cm.merge([]))
    same_rles(pm.merge([r, other]), cm.merge([r, other]))
    same_rles(pm.merge([r]), cm.merge([r]))


def test_malformed_counts_raise_with_the_rust_message():
    with pytest.raises(psg4d.Psg4dValueError) as e:
        pm.area({"size": [2, 3], "counts": b"1;"})
    assert str(e.value) == "RLE counts: run lengths cover 12 pixels, expected 6 for a 2x3 mask"
    with pytest.raises(ValueError, match="invalid character ' ' at offset 1"):
        pm.decode({"size": [2, 3], "counts": "1 5"})
    with pytest.raises(TypeError, match="Expected bytes, got list"):
        pm.area({"size": [2, 2], "counts": [1, 3]})
    assert issubclass(psg4d.Psg4dValueError, psg4d.Psg4dError)


def random_polygon(rng, h, w):
    n = int(rng.integers(3, 12))
    cx, cy = rng.uniform(-5, w + 5), rng.uniform(-5, h + 5)
    r = rng.uniform(0.5, max(h, w) / 2)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = r * rng.uniform(0.3, 1.0, n)
    xy = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1)
    if rng.random() < 0.3:
        xy = np.round(xy)  # integer corners
    if rng.random() < 0.2:
        xy = np.concatenate([xy, xy[:1]])  # a repeated point
    return xy.ravel().tolist()


def test_fr_py_objects_polygons_boxes_uncompressed():
    rng = np.random.default_rng(2024)
    for h, w in [(32, 48), (100, 80), (7, 5), (480, 640)]:
        polys = [random_polygon(rng, h, w) for _ in range(25)]
        same_rles(pm.frPyObjects(polys, h, w), cm.frPyObjects(polys, h, w))
        boxes = np.column_stack(
            [rng.uniform(-3, w, 20), rng.uniform(-3, h, 20), rng.uniform(0, w / 2, 20), rng.uniform(0, h / 2, 20)]
        )
        boxes[:5] = np.round(boxes[:5])
        same_rles(pm.frPyObjects(boxes, h, w), cm.frPyObjects(boxes, h, w))
        # Lists of boxes are accepted too (pycocotools wants an array).
        same_rles(pm.frPyObjects(boxes.tolist(), h, w), cm.frPyObjects(boxes, h, w))
    unc = {"size": [4, 3], "counts": [2, 5, 1, 4]}
    same_rles(pm.frPyObjects(unc, 9, 9), cm.frPyObjects(unc, 9, 9))
    same_rles(pm.frPyObjects([unc, unc], 9, 9), cm.frPyObjects([unc, unc], 9, 9))
    with pytest.raises(TypeError):
        pm.frPyObjects([1, 1, 5, 1, 5, 5], 8, 8)  # len() of an int, as in pycocotools
    with pytest.raises(Exception, match="input type is not supported"):
        pm.frPyObjects("nope", 8, 8)


def test_coco_polygon_annotation_round_trip():
    """The usual COCO recipe: polygons -> frPyObjects -> merge -> area / bbox."""
    h, w = 427, 640
    seg = [[100.5, 120.2, 300.1, 110.0, 320.7, 300.3, 90.0, 280.9], [400, 50, 450, 50, 450, 90]]
    ours = pm.merge(pm.frPyObjects(seg, h, w))
    theirs = cm.merge(cm.frPyObjects(seg, h, w))
    same_rles(ours, theirs)
    assert pm.area(ours) == cm.area(theirs)
    assert np.array_equal(pm.toBbox(ours), cm.toBbox(theirs))
