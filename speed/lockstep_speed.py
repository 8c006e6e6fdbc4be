"""Wall time of K DEX runs trained in lockstep against the same K runs trained one after the other, in one process.

Every variant trains the same K runs (seeds 0..K-1, zoo settings, the same 100 demonstrations) for ``--steps`` env
steps each: ``separate`` calls ``learn()`` of each run in turn (what K single processes on one core cost),
``lockstep`` trains them as one :class:`~sb3_dex.lockstep.Lockstep` group run by run, ``vectorised`` as one group
with batched gradient steps. Rounds rotate the order of the variants; medians and the ratios to ``separate`` are
printed.

    python speed/lockstep_speed.py --runs 5 --steps 3000 --rounds 3
    python speed/lockstep_speed.py --runs 5,20 --device cuda
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import torch as th

import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex import DEX
from sb3_dex.lockstep import Lockstep


def make(env_id: str, seed: int, device: str) -> DEX:
    return DEX("MultiInputPolicy", gym.make(env_id), seed=seed, demo_seed=0, device=device)


def time_variant(variant: str, env_id: str, runs: int, steps: int, device: str) -> tuple[float, float]:
    """Wall and CPU seconds of training ``runs`` runs for ``steps`` env steps each."""
    wall, cpu = time.perf_counter(), time.process_time()
    if variant == "separate":
        for seed in range(runs):
            make(env_id, seed, device).learn(steps)
    else:
        group = Lockstep.build(lambda index, seed: make(env_id, seed, device), range(runs), vectorize=variant == "vectorised")
        group.learn(steps)
    if th.cuda.is_available():
        th.cuda.synchronize()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="NeedlePick-v0")
    parser.add_argument("--runs", default="5", help="comma-separated group sizes K")
    parser.add_argument("--steps", type=int, default=3000, help="env steps of each run (the first 1000 are warm-up)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--variants", default="separate,lockstep,vectorised")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = one core)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    make(args.env, 0, args.device).learn(1)  # collects (or loads) the demonstrations before any timing
    variants = args.variants.split(",")
    for runs in (int(value) for value in args.runs.split(",")):
        times: dict[str, list[tuple[float, float]]] = {variant: [] for variant in variants}
        for round_ in range(args.rounds):
            for variant in variants[round_ % len(variants) :] + variants[: round_ % len(variants)]:
                times[variant].append(time_variant(variant, args.env, runs, args.steps, args.device))
                print(f"K={runs} round {round_} {variant}: {times[variant][-1][0]:.1f} s wall", flush=True)
        base_wall = statistics.median(wall for wall, _ in times[variants[0]])
        base_cpu = statistics.median(cpu for _, cpu in times[variants[0]])
        print(f"\nK={runs} runs x {args.steps} env steps on {args.env}, device {args.device}, {args.threads} thread(s)")
        print(f"{'variant':12s} {'wall s':>8s} {'CPU s':>8s} {'wall ratio':>11s} {'CPU ratio':>10s}")
        for variant in variants:
            wall = statistics.median(value for value, _ in times[variant])
            cpu = statistics.median(value for _, value in times[variant])
            print(f"{variant:12s} {wall:8.1f} {cpu:8.1f} {wall / base_wall:11.2f} {cpu / base_cpu:10.2f}")


if __name__ == "__main__":
    main()
