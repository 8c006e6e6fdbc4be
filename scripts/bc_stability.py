"""How steady a BC estimate's skill is as it trains: ProDEX's BC estimator, trained on the demonstrations alone, its
success as a policy evaluated every ``--every`` steps, next to Polyak averages (EMA) of its weights.

The normaliser is fitted to the demonstrations once and then held, so that only the BC training moves. Each
evaluation runs the same deterministic episodes (the benchmark's evaluation seeds for ``--seed``).

Usage::

    python scripts/bc_stability.py --env BiPegTransfer-v0 --seed 0 --steps 30000 --every 3000 --ema 0.01 0.001 \\
        --out results/diagnosis/bc_stability/BiPegTransfer-v0_seed0.json
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from diagnose_demo_guidance import PROBES, run_episode, summarise
from torch import nn

import surgical_envs  # noqa: F401  (registers the task ids)
from sb3_dex import ProDEX
from sb3_dex.fileio import atomic_write_json


def success(model: ProDEX, env: gym.Env, net: nn.Module, seeds: list[int], probe: Any) -> float:
    def policy(obs: dict[str, np.ndarray], expert_action: np.ndarray) -> np.ndarray:
        with th.no_grad():
            state = model.policy.state(model.policy.obs_to_tensor(obs)[0])
            return model.policy.unscale_action(net(state).cpu().numpy())[0]

    return summarise([run_episode(env, seed, probe, policy, None) for seed in seeds], probe)["success"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=sorted(PROBES), required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=30_000, help="BC gradient steps")
    parser.add_argument("--every", type=int, default=3000, help="evaluate every this many steps")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--ema", type=float, nargs="*", default=[0.01, 0.001], help="Polyak rates of the averages")
    parser.add_argument("--demo-cache", default="results/prodex/demos", help="folder of the cached demonstrations")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    th.set_num_threads(1)
    env = gym.make(args.env)
    model = ProDEX("MultiInputPolicy", gym.make(args.env), seed=args.seed, demo_cache_dir=args.demo_cache, device="cpu")
    model.learn(0)  # loads the demos into the buffer and fits the normaliser to them
    bc = model.expert
    averages = {rate: copy.deepcopy(bc.net) for rate in args.ema}
    probe, seeds = PROBES[args.env], [1_000_000 + 1000 * args.seed + i for i in range(args.episodes)]
    curves: dict[str, list[list[float]]] = {"bc": [], **{f"ema{rate:g}": [] for rate in args.ema}}
    for step in range(1, args.steps + 1):
        batch = model._bc_pretraining_batch()
        bc.train_step(batch.observations, batch.actions)
        with th.no_grad():
            for rate, average in averages.items():
                th._foreach_lerp_(list(average.parameters()), list(bc.net.parameters()), rate)
        if step % args.every == 0:
            curves["bc"].append([step, success(model, env, bc.net, seeds, probe)])
            for rate, average in averages.items():
                curves[f"ema{rate:g}"].append([step, success(model, env, average, seeds, probe)])
            print(step, {name: curve[-1][1] for name, curve in curves.items()}, flush=True)
    record = {"env": args.env, "seed": args.seed, "episodes": args.episodes, "curves": curves}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, record)


if __name__ == "__main__":
    main()
