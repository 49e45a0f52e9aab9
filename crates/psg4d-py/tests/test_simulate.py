"""psg4d.simulate against `psg4d simulate`: the same options give the
same bytes; options are checked with the CLI's messages."""

import json

import pytest

import psg4d


def tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("preset,layout", [("hoi", "native"), ("gta", "gta"), ("hoi", "hoi")])
def test_byte_identical_to_the_cli(cli, tmp_path, preset, layout):
    ours, theirs = tmp_path / "py", tmp_path / "cli"
    rep = psg4d.simulate(preset, 2, 6, "64x48", 5, str(ours), layout=layout)
    assert rep["generated"] == 2 and rep["skipped"] == 0 and rep["out"] == str(ours)
    cli("simulate", "--preset", preset, "--videos", 2, "--frames", 6, "--size", "64x48",
        "--seed", 5, "--layout", layout, "--out", theirs)
    a, b = tree(ours), tree(theirs)
    assert a.keys() == b.keys() and len(a) > 10
    assert [k for k in a if a[k] != b[k]] == []


def test_options_and_resume(tmp_path):
    out = tmp_path / "sim"
    rep = psg4d.simulate("gta", videos=1, frames=4, size=(48, 32), seed=1, out=out,
                         split="test", scene="drink-drop", sensor_noise=True)
    assert rep["generated"] == 1
    cfg = json.loads((out / "simulate.json").read_text())["config"]
    assert (cfg["width"], cfg["height"], cfg["splits"]) == (48, 32, [["test", 1.0]])
    assert cfg["scene"] == "drink-drop" and "sensor" in cfg
    again = psg4d.simulate("gta", videos=1, frames=4, size="48x32", seed=1, out=out,
                           split="test", scene="drink-drop", sensor_noise=True)
    assert (again["generated"], again["skipped"]) == (0, 1)
    with pytest.raises(psg4d.Psg4dValueError, match="different options"):
        psg4d.simulate("gta", videos=1, frames=5, size="48x32", seed=1, out=out, split="test")


def test_bad_options_carry_the_cli_messages(cli, tmp_path):
    for kwargs, args in [
        (dict(size="big"), ["--size", "big"]),
        (dict(frames=1), ["--frames", 1]),
        (dict(videos=0), ["--videos", 0]),
        (dict(size="8x8"), ["--size", "8x8"]),
        (dict(scene="drink-drop"), ["--scene", "drink-drop"]),
    ]:
        r = cli("simulate", "--preset", "hoi", *args, "--out", tmp_path / "x", check=False)
        assert r.returncode != 0
        with pytest.raises(psg4d.Psg4dValueError) as e:
            psg4d.simulate("hoi", out=str(tmp_path / "x"), **kwargs)
        assert f"error: {e.value}" in r.stderr, (kwargs, r.stderr)
    with pytest.raises(ValueError, match="preset"):
        psg4d.simulate("city", out=str(tmp_path / "y"))
    with pytest.raises(ValueError, match="layout"):
        psg4d.simulate("hoi", out=str(tmp_path / "y"), layout="coco")
    with pytest.raises(ValueError, match="out"):
        psg4d.simulate("hoi")


@pytest.mark.parametrize("preset,sensor", [("hoi", "structured-light"), ("gta", "tof")])
def test_v2_scenes_and_sensor_kinds_byte_identical_to_the_cli(cli, tmp_path, preset, sensor):
    ours, theirs = tmp_path / "py", tmp_path / "cli"
    psg4d.simulate(preset, 3, 6, "64x48", 7, str(ours), scenes="v2", sensor=sensor)
    cli("simulate", "--preset", preset, "--videos", 3, "--frames", 6, "--size", "64x48",
        "--seed", 7, "--scenes", "v2", "--sensor", sensor, "--out", theirs)
    a, b = tree(ours), tree(theirs)
    assert a.keys() == b.keys() and len(a) > 10
    assert [k for k in a if a[k] != b[k]] == []
    cfg = json.loads((ours / "simulate.json").read_text())["config"]
    assert cfg["scenes"] == "v2" and cfg["sensor"]["colour"]["jpeg_quality"] == 85
    with pytest.raises(psg4d.Psg4dValueError, match="not both"):
        psg4d.simulate(preset, out=str(tmp_path / "z"), sensor="tof", sensor_noise=True)
    with pytest.raises(psg4d.Psg4dValueError, match="scenes"):
        psg4d.simulate(preset, out=str(tmp_path / "z"), scenes="v3")


@pytest.mark.parametrize("scenes,sensor,kinds", [("v2-compositions", "mixed", 3),
                                                ("v2-appearance", "ideal,mixed", 4)])
def test_mixed_sensor_and_half_v2_byte_identical_to_the_cli(cli, tmp_path, scenes, sensor, kinds):
    ours, theirs = tmp_path / "py", tmp_path / "cli"
    psg4d.simulate("hoi", 4, 4, "64x48", 9, str(ours), scenes=scenes, sensor=sensor)
    cli("simulate", "--preset", "hoi", "--videos", 4, "--frames", 4, "--size", "64x48",
        "--seed", 9, "--scenes", scenes, "--sensor", sensor, "--out", theirs)
    a, b = tree(ours), tree(theirs)
    assert a.keys() == b.keys() and len(a) > 10
    assert [k for k in a if a[k] != b[k]] == []
    cfg = json.loads((ours / "simulate.json").read_text())["config"]
    assert cfg["scenes"] == scenes and len(cfg["sensors"]) == kinds and "sensor" not in cfg
    assert (cfg["sensors"][0] is None) == (kinds == 4)
    with pytest.raises(psg4d.Psg4dValueError, match="not both"):
        psg4d.simulate("hoi", out=str(tmp_path / "z"), sensor=sensor, sensor_noise=True)
    with pytest.raises(psg4d.Psg4dValueError, match='sensor: expected .* got "lidar"'):
        psg4d.simulate("hoi", out=str(tmp_path / "z"), sensor="ideal,lidar")


def test_shutter_blurs_byte_identical_to_the_cli(cli, tmp_path):
    ours, theirs = tmp_path / "py", tmp_path / "cli"
    psg4d.simulate("gta", 1, 6, "64x48", 3, str(ours), scene="drink-drop", sensor="stereo",
                   shutter=0.03)
    cli("simulate", "--preset", "gta", "--videos", 1, "--frames", 6, "--size", "64x48",
        "--seed", 3, "--scene", "drink-drop", "--sensor", "stereo", "--shutter", 0.03,
        "--out", theirs)
    a, b = tree(ours), tree(theirs)
    assert a.keys() == b.keys() and len(a) > 10
    assert [k for k in a if a[k] != b[k]] == []
    cfg = json.loads((ours / "simulate.json").read_text())["config"]
    assert cfg["sensor"]["colour"]["shutter"] == 0.03
    with pytest.raises(psg4d.Psg4dValueError, match="needs a sensor with a colour camera"):
        psg4d.simulate("gta", out=str(tmp_path / "z"), sensor="ideal", shutter=0.03)
    with pytest.raises(psg4d.Psg4dValueError, match="one frame interval"):
        psg4d.simulate("gta", out=str(tmp_path / "z"), sensor="tof", shutter=0.5)
