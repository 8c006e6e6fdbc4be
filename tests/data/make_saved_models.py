"""Write the model files that ``tests/algorithms/test_saved_models.py`` loads: a tiny DEX and a tiny DDPGBC.

They are made once with an earlier release and committed, so that the test shows that a model saved by that release
still loads, predicts and learns on with the current code. The files here were made with the release at commit
72e7697, checked out as a git worktree (``git worktree add /tmp/sb3dex-prev 72e7697``)::

    PYTHONPATH=/tmp/sb3dex-prev:/tmp/sb3dex-prev/envs:tests .venv/bin/python tests/data/make_saved_models.py

Each model has 16x16 nets, trains for 300 env steps on the toy task ``PointPickPlace-v0`` (``tests/toy_envs.py``)
and collects its 5 demonstrations itself with the task's scripted expert (seed 0), so a loaded model collects the
same ones again. ``saved_models.json`` records the release and the predictions the test compares against.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import toy_envs  # noqa: F401  (registers PointPickPlace-v0)

import sb3_dex
from sb3_dex.baselines import DDPGBC
from sb3_dex.dex import DEX

HERE = Path(__file__).resolve().parent
ENV_ID = "PointPickPlace-v0"
#: constructor arguments of both models
SETTINGS = dict(
    n_demos=5,
    demo_seed=0,
    buffer_size=1000,
    learning_starts=100,
    batch_size=32,
    gradient_steps=4,
    train_freq=20,
    policy_kwargs=dict(net_arch=[16, 16]),
    seed=0,
    device="cpu",
)
STEPS = 300
#: observations whose deterministic actions are recorded, by seed of the env's reset
PROBE_SEEDS = (0, 1, 2)


def probe_observations() -> dict[str, np.ndarray]:
    """A batch of reset observations of the toy task (the test builds the same batch)."""
    env = gym.make(ENV_ID)
    observations = [env.reset(seed=seed)[0] for seed in PROBE_SEEDS]
    return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}


def main() -> None:
    revision = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=Path(sb3_dex.__file__).parent, capture_output=True, text=True, check=True
    ).stdout.strip()
    record: dict[str, object] = {"revision": revision, "version": sb3_dex.__version__, "env_id": ENV_ID, "models": {}}
    with tempfile.TemporaryDirectory() as cache:
        for name, cls in (("dex", DEX), ("ddpgbc", DDPGBC)):
            model = cls("MultiInputPolicy", gym.make(ENV_ID), demo_cache_dir=cache, **SETTINGS)  # type: ignore[arg-type]
            model.learn(STEPS)
            path = HERE / f"{name}_{revision[:7]}.zip"
            model.save(path)
            actions, _ = model.predict(probe_observations(), deterministic=True)
            record["models"][name] = {"file": path.name, "actions": actions.tolist()}  # type: ignore[index]
            print(f"{path.name}: {path.stat().st_size / 1024:.0f} KB")
    (HERE / "saved_models.json").write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
