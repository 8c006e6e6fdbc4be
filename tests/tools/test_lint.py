"""The code is lint-clean and formatted: ``ruff check`` and ``ruff format --check`` with the configuration of
pyproject.toml (``[tool.ruff]``), at the ruff version the ``test`` extra pins (a newer release may add rules)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ruff")

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("command", [["check"], ["format", "--check"]], ids=["check", "format"])
def test_ruff_is_clean(command):
    result = subprocess.run(
        [sys.executable, "-m", "ruff", *command, "."], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, f"ruff {' '.join(command)} exited with {result.returncode}:\n{result.stdout}{result.stderr}"
