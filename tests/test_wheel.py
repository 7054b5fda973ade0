"""The wheel builds, installs into a new environment and trains there (benchmarks/wheel_check.sh).

About 2 minutes on the 2-core machine: a new venv, the CPU torch wheel, the wheel's dependencies,
then ``grimgep --version`` and ``grimgep train tiny`` from a folder outside the checkout.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

ROOT = pathlib.Path(__file__).resolve().parents[1]


def base_python() -> str:
    """The interpreter this test's environment was made from (a venv inside a venv works, but
    the new one should start from the same clean base as a user's)."""
    exe = pathlib.Path(sys.base_prefix) / "bin" / "python3"
    return str(exe) if exe.exists() else "python3"


def test_wheel_installs_and_trains_outside_the_checkout(tmp_path):
    env = {**os.environ, "PYTHON": base_python(), "TMPDIR": str(tmp_path)}
    env.pop("VIRTUAL_ENV", None)
    proc = subprocess.run(
        ["bash", str(ROOT / "benchmarks" / "wheel_check.sh")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "wheel check: passed" in proc.stdout, out[-4000:]
    assert "metrics.csv epochs 1, 2" in proc.stdout
