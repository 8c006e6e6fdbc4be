"""Gradient steps per second of DEX against SB3 TD3 + HerReplayBuffer, measured side by side in one run.

All models get identical networks (3x256 ReLU, one critic), batch size (128), policy delay (1) and data (the same
number of warm-up transitions from the same env); DEX additionally samples its demo batch, runs the kNN estimator
and adds the two guidance terms (DDPGBC: a second, demo round per step). Each method runs twice: with its fast
update loop (the default) and with its reference loop (SB3's sampling and update calls, one minibatch at a time).
Rounds alternate between the models so that machine noise hits all alike; the medians and the ratios to TD3 + HER
are printed, and on the CPU the cost of the same step in a bare torch loop (``speed/update_floor.py``), the floor.

    python speed/dex_throughput.py --env NeedlePick-v0 --rounds 10 --steps 200
    python speed/dex_throughput.py --algos ddpgbc,ddpgbc_reference,ddpg_norm,ddpg_norm_reference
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
from update_floor import bare_step_time  # the sibling script

import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex.baselines import make_model


def build(algo: str, env_id: str, warmup: int, device: str, seed: int) -> TD3:
    """``td3_her``: SB3's TD3 + HerReplayBuffer; ``dex``, ``ddpgbc``, ``ddpg_norm``: sb3-dex's fast loop;
    ``<name>_reference``: the same method on its reference loop (SB3's calls, one minibatch at a time)."""
    env = gym.make(env_id)
    common = dict(
        learning_starts=warmup,
        batch_size=128,
        train_freq=warmup,
        gradient_steps=40,
        policy_kwargs=dict(net_arch=[256, 256, 256], n_critics=1),
        device=device,
        seed=seed,
    )
    if algo == "td3_her":
        ddpg_settings = dict(policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0)
        model: TD3 = TD3("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, **common, **ddpg_settings)
    else:
        name = algo.removesuffix("_reference")
        demos = {} if name in ("ddpg_norm", "td3_norm") else {"n_demos": 100}
        loop = "reference" if algo.endswith("_reference") else "fast"
        model = make_model(name, env, update_loop=loop, **common, **demos)  # type: ignore[assignment]
    model.learn(warmup)
    model.set_logger(configure(None, []))
    return model


def time_train(model: TD3, steps: int, per_call: int) -> tuple[float, float]:
    """Gradient steps per second of wall-clock time and of this process's CPU time (the latter is less affected by
    other load on a shared machine), in ``train()`` calls of ``per_call`` steps as ``learn()`` makes them."""
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps // per_call):
        model.train(gradient_steps=per_call, batch_size=128)
    if th.cuda.is_available():
        th.cuda.synchronize()
    return steps / (time.perf_counter() - wall), steps / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="NeedlePick-v0")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per round")
    parser.add_argument("--per-call", type=int, default=40, help="gradient steps per train() call (paper: 40)")
    parser.add_argument("--warmup", type=int, default=2000, help="env steps collected before timing")
    parser.add_argument("--algos", default="dex,dex_reference", help="compared with td3_her, e.g. ddpgbc,ddpgbc_reference")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = one core, as quoted in the docs)")
    parser.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    args = parser.parse_args()
    for module in args.gym_packages:
        importlib.import_module(module)
    th.set_num_threads(args.threads)

    names = ("td3_her", *args.algos.split(","))
    models = {algo: build(algo, args.env, args.warmup, args.device, seed=0) for algo in names}
    for model in models.values():
        time_train(model, args.per_call, args.per_call)  # warm the allocator and the kernels
    rates: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in models}
    floor: list[float] = []
    for _ in range(args.rounds):
        for name, model in models.items():
            wall, cpu = time_train(model, args.steps, args.per_call)
            rates[name]["wall"].append(wall)
            rates[name]["cpu"].append(cpu)
        if args.device == "cpu":
            floor.append(bare_step_time(args.steps))
    print(
        f"env {args.env}, device {args.device}, torch threads {args.threads}, "
        f"{args.rounds} rounds x {args.steps} steps in calls of {args.per_call}"
    )
    for clock in ("wall", "cpu"):
        for name in models:
            values = rates[name][clock]
            print(
                f"  {clock:4s} {name:14s} median {statistics.median(values):7.1f} grad steps/s "
                f"= {1e3 / statistics.median(values):5.2f} ms/step  (min {min(values):.1f}, max {max(values):.1f})"
            )
        for name in names[1:]:
            ratios = [t / d for t, d in zip(rates["td3_her"][clock], rates[name][clock], strict=True)]
            print(
                f"  {clock:4s} {name} cost per gradient step = {statistics.median(ratios):.3f} x TD3+HER "
                f"(median of per-round ratios; spread {np.min(ratios):.3f}-{np.max(ratios):.3f})"
            )
    if floor:
        cpu_floor = statistics.median(floor)
        td3 = 1 / statistics.median(rates["td3_her"]["cpu"])
        print(
            f"  cpu  floor: a bare torch loop of the same step (speed/update_floor.py) {1e3 * cpu_floor:5.2f} ms/step "
            f"= {cpu_floor / td3:.3f} x TD3+HER"
        )


if __name__ == "__main__":
    main()
