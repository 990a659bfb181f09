"""Shared inputs: a synthetic scene written by the package's own `geoid synth`."""

import subprocess
import sys
from pathlib import Path

import pytest


def run_geoid(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """The installed `geoid` command (the wheel's console script)."""
    exe = Path(sys.executable).with_name("geoid")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, check=check)


@pytest.fixture(scope="session")
def scene(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("scene")
    run_geoid(
        "synth", "--out", str(d), "--views", "4",
        "--width", "64", "--height", "48", "--pred-width", "64", "--pred-height", "48",
    )
    return d
