#!/usr/bin/env bash
# Install sb3-dex with its test extras into .venv (CPU torch first) and run the default test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q "torch==2.13.0"
.venv/bin/pip install -q ".[test]"
.venv/bin/python -m pytest "$@"
