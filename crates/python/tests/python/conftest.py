"""Fixtures of the Python package's tests: the real scans (BRICKCAST_DATA, ../shared/data by default) and the
command line built from the same tree (BRICKCAST_CLI). tests/pytest.rs sets both."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[4]


@pytest.fixture(scope="session")
def data() -> Path:
    d = Path(os.environ.get("BRICKCAST_DATA", ROOT.parent / "shared" / "data"))
    assert (d / "INDEX.md").is_file(), f"the real scans are missing: {d}"
    return d


@pytest.fixture(scope="session")
def cli() -> Path:
    p = Path(os.environ.get("BRICKCAST_CLI", ROOT / "target" / "release" / "brickcast"))
    assert p.is_file(), f"the command line is missing: {p} (cargo build --release)"
    return p


def run_cli(cli: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True, check=False)


def cli_info(cli: Path, *args: str) -> dict:
    r = run_cli(cli, "info", *args, "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def cli_png(cli: Path, tmp_path: Path, *args: str) -> np.ndarray:
    from PIL import Image as PILImage

    out = tmp_path / "cli.png"
    r = run_cli(cli, "render", *args, "-o", out)
    assert r.returncode == 0, r.stderr
    with PILImage.open(out) as im:
        return np.asarray(im.convert("RGB"))
