"""The installed package's typing: the stubs of the compiled module match what it exports (mypy's
stubtest compares names, signatures and defaults with the runtime objects), the wrappers
type-check against them, and the extension is built for the stable ABI (one wheel serves
CPython 3.9 and later)."""

import subprocess
import sys
from pathlib import Path

from geoid import _native


def mypy(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """mypy on the installed package, from an empty folder (so that no file there shadows it)."""
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd)


def test_the_stubs_list_what_the_compiled_module_has(tmp_path):
    out = mypy(tmp_path, "mypy.stubtest", "geoid._native")
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_wrappers_type_check_against_the_stubs(tmp_path):
    out = mypy(tmp_path, "mypy", "--no-incremental", "-p", "geoid")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Success: no issues found" in out.stdout


def test_the_extension_is_built_for_the_stable_abi():
    assert Path(_native.__file__).name == "_native.abi3.so"
    assert Path(_native.__file__).with_name("_native.pyi").is_file()
