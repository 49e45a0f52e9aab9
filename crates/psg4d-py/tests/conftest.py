"""Shared fixtures: the repository, the `psg4d` binary, small simulated datasets."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

import psg4d

REPO = Path(__file__).resolve().parents[3]


def cli_binary():
    """The `psg4d` binary to cross-check against: $PSG4D_BIN, else the
    workspace's target/debug or target/release build (`cargo build -p psg4d-cli`)."""
    env = os.environ.get("PSG4D_BIN")
    if env:
        return Path(env)
    for profile in ("debug", "release"):
        p = REPO / "target" / profile / "psg4d"
        if p.is_file():
            return p
    found = shutil.which("psg4d")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def cli():
    """Runs the CLI; skips without a binary, unless PSG4D_REQUIRE_CLI=1 (CI)."""
    exe = cli_binary()
    if exe is None or not exe.is_file():
        if os.environ.get("PSG4D_REQUIRE_CLI") == "1":
            pytest.fail("PSG4D_REQUIRE_CLI=1 but no psg4d binary (cargo build -p psg4d-cli)")
        pytest.skip("no psg4d binary: cargo build -p psg4d-cli (or set PSG4D_BIN)")

    def run(*args, check=True):
        r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
        if check and r.returncode != 0:
            raise AssertionError(f"psg4d {' '.join(map(str, args))} failed:\n{r.stderr}")
        return r

    return run


# Small enough for a 2-core machine, big enough to have relations.
SIM = dict(videos=3, frames=12, size="96x72", seed=7)


@pytest.fixture(scope="session")
def hoi_native(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "hoi"
    psg4d.simulate("hoi", out=str(out), **SIM)
    return out


@pytest.fixture(scope="session")
def gta_native(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "gta"
    psg4d.simulate("gta", out=str(out), **SIM)
    return out
