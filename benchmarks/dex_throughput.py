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


def time_train(model: TD3, steps: int) -> tuple[float, float]:
    """Gradient steps per second of wall-clock time and of this process's CPU time (the latter is less affected by
    other load on a shared machine)."""
    wall, cpu = time.perf_counter(), time.process_time()
    model.train(gradient_steps=steps, batch_size=128)
    if th.cuda.is_available():
        th.cuda.synchronize()
    return steps / (time.perf_counter() - wall), steps / (time.process_time() - cpu)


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
    rates: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            wall, cpu = time_train(model, args.steps)
            rates[name]["wall"].append(wall)
            rates[name]["cpu"].append(cpu)
    print(f"env {args.env}, device {args.device}, torch threads {args.threads}, {args.rounds} rounds x {args.steps} steps")
    for clock in ("wall", "cpu"):
        for name in models:
            values = rates[name][clock]
            print(
                f"  {clock:4s} {name:8s} median {statistics.median(values):7.1f} grad steps/s  "
                f"(min {min(values):.1f}, max {max(values):.1f})"
            )
        ratios = [t / d for t, d in zip(rates["td3_her"][clock], rates["dex"][clock], strict=True)]
        print(
            f"  {clock:4s} DEX cost per gradient step = {statistics.median(ratios):.3f} x TD3+HER "
            f"(median of per-round ratios; spread {np.min(ratios):.3f}-{np.max(ratios):.3f})"
        )


if __name__ == "__main__":
    main()
