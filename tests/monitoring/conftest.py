"""promtool for the monitoring tests: skipped where it is missing, except in CI (which has it)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

MONITORING = Path(__file__).resolve().parents[2] / "configs" / "monitoring"


@pytest.fixture(scope="session")
def promtool():
    """``promtool(*args)``: runs it in configs/monitoring and fails with its output on exit != 0."""
    exe = shutil.which("promtool")
    if exe is None:
        message = "promtool not found: sudo apt-get install prometheus (it ships /usr/bin/promtool)"
        if os.environ.get("CI") == "true":
            pytest.fail(message + "; CI must install it")
        pytest.skip(message)

    def run(*args: str | Path) -> subprocess.CompletedProcess[str]:
        proc = subprocess.run(
            [exe, *map(str, args)],
            cwd=MONITORING,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        cmd = " ".join(["promtool", *map(str, args)])
        assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout}{proc.stderr}"
        return proc

    return run
