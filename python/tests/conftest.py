"""Shared fixtures of the Python tests: the repository's rendered street views (assets/scene), the
`plumbline` binary they are compared with, and a runner for it."""

import csv
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENE = ROOT / "assets" / "scene"


@pytest.fixture(scope="session")
def plumbline_bin() -> pathlib.Path:
    """The command-line tool (PLUMBLINE_BIN, else target/release/plumbline, built by `cargo build
    --release`): the Python results must equal its output byte for byte."""
    path = pathlib.Path(os.environ.get("PLUMBLINE_BIN", ROOT / "target" / "release" / "plumbline"))
    if not path.is_file():
        pytest.fail(f"{path}: no plumbline binary (run `cargo build --release` first)")
    return path


@pytest.fixture(scope="session")
def run_cli(plumbline_bin):
    def run(*args, ok=True):
        done = subprocess.run(
            [str(plumbline_bin), *map(str, args)], capture_output=True, text=True
        )
        if ok and done.returncode != 0:
            raise AssertionError(f"plumbline {' '.join(map(str, args))}: {done.stderr}")
        return done

    return run


@pytest.fixture(scope="session")
def scene():
    """Camera file, calibration file (the scene's true R_ic) and the views with their readings."""
    with open(SCENE / "readings.csv", newline="") as f:
        views = [(SCENE / r["image"], float(r["theta"]), float(r["phi"])) for r in csv.DictReader(f)]
    return SCENE / "camera.json", SCENE / "truth.json", views
