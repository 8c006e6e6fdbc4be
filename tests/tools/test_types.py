"""The package type-checks: ``mypy`` with the configuration of pyproject.toml (``[tool.mypy]``) reports no error.

mypy runs from the repository root on the files the configuration names, with its incremental cache in
``.mypy_cache`` (git-ignored; mypy checks each cached module against its source, so a stale cache gives the same
answer): a few seconds with a warm cache, about a minute without one.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy")

ROOT = Path(__file__).resolve().parents[2]


def test_mypy_reports_no_errors():
    result = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", "pyproject.toml"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f"mypy exited with {result.returncode}:\n{result.stdout}{result.stderr}"
