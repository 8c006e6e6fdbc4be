#!/usr/bin/env bash
# Install sb3-dex with RL Zoo into .venv (CPU torch first) and train DEX on NeedlePick-v0 with auto-collected demos.
# Extra arguments go to rl_zoo3.train, e.g. `bash scripts/train.sh --env PegTransfer-v0 -n 20000 --seed 1`.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q "torch==2.13.0"
.venv/bin/pip install -q ".[zoo]"
.venv/bin/python -m rl_zoo3.train --algo dex --env NeedlePick-v0 --eval-freq 10000 --eval-episodes 20 --progress "$@"
