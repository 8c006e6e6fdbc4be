"""Gradient steps per second of DEX against SB3 TD3 + HerReplayBuffer, measured side by side in one run.

Both models get identical networks (3x256 ReLU, one critic), batch size (128), policy delay (1) and data (the same
number of warm-up transitions from the same env); DEX additionally samples its demo batch, runs the kNN estimator
and adds the two guidance terms. Rounds alternate between the two models so that machine noise hits both alike;
the medians and their ratio are printed.

    python benchmarks/dex_throughput.py --env NeedlePick-v0 --rounds 10 --steps 200
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.logger import configure

import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex import DEX


def build(algo: str, env_id: str, warmup: int, device: str, seed: int) -> TD3:
    env = gym.make(env_id)
    common = dict(
        learning_starts=warmup,
        batch_size=128,
        train_freq=warmup,
        gradient_steps=0,
        policy_delay=1,
        target_policy_noise=0.0,
        target_noise_clip=0.0,
        policy_kwargs=dict(net_arch=[256, 256, 256], n_critics=1),
        device=device,
        seed=seed,
    )
    if algo == "dex":
        model: TD3 = DEX("MultiInputPolicy", env, n_demos=100, **common)
    else:
        model = TD3("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, **common)
    model.learn(warmup)
    model.set_logger(configure(None, []))
    return model


def time_train(model: TD3, steps: int) -> float:
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=128)
    if th.cuda.is_available():
        th.cuda.synchronize()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="NeedlePick-v0")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per round")
    parser.add_argument("--warmup", type=int, default=2000, help="env steps collected before timing")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = one core, as quoted in the docs)")
    parser.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    args = parser.parse_args()
    for module in args.gym_packages:
        importlib.import_module(module)
    th.set_num_threads(args.threads)

    models = {algo: build(algo, args.env, args.warmup, args.device, seed=0) for algo in ("td3_her", "dex")}
    for model in models.values():
        time_train(model, 20)  # warm the allocator and the kernels
    rates: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            rates[name].append(time_train(model, args.steps))
    medians = {name: statistics.median(values) for name, values in rates.items()}
    print(f"env {args.env}, device {args.device}, torch threads {args.threads}, {args.rounds} rounds x {args.steps} steps")
    for name, values in rates.items():
        print(f"  {name:8s} median {medians[name]:7.1f} grad steps/s  (min {min(values):.1f}, max {max(values):.1f})")
    ratios = [t / d for t, d in zip(rates["td3_her"], rates["dex"], strict=True)]
    print(f"  DEX cost per gradient step = {medians['td3_her'] / medians['dex']:.3f} x TD3+HER "
          f"(median of per-round ratios {statistics.median(ratios):.3f}; spread {np.min(ratios):.3f}-{np.max(ratios):.3f})")


if __name__ == "__main__":
    main()
