"""Random-action speed of the surgical tasks, next to panda-gym's PandaPickAndPlace-v3 measured in the same run.

Usage::

    python benchmarks/env_speed.py [--tasks NeedlePick-v0 PegTransfer-v0] [--seconds 5] [--repeats 3]

For every task (all of ``surgical_envs.TASKS`` by default; tasks whose module cannot be imported yet are skipped) it
steps random actions for ``--seconds`` (resetting at episode ends), ``--repeats`` times, and prints the median
steps/s, the median reset time and the ratio to PandaPickAndPlace-v3's median steps/s (skipped without panda-gym).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import time

import gymnasium as gym
import numpy as np

import surgical_envs


def measure(env_id: str, seconds: float, seed: int = 0) -> tuple[float, float]:
    """Random-action steps per second and mean reset time (ms) of one env over ``seconds`` of stepping."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    steps, reset_time, resets = 0, 0.0, 0
    step_time = 0.0
    while step_time < seconds:
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        step_time += time.perf_counter() - t0
        steps += 1
        if terminated or truncated:
            t0 = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - t0
            resets += 1
    env.close()
    return steps / step_time, 1000.0 * reset_time / max(resets, 1)


def importable(env_id: str) -> bool:
    """Whether the module behind a task id can be imported."""
    module = surgical_envs.TASKS[env_id][0].split(":")[0]
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=list(surgical_envs.TASKS), help="gymnasium ids to measure")
    parser.add_argument("--seconds", type=float, default=5.0, help="stepping time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="measurements per env (the median is printed)")
    args = parser.parse_args()
    unknown = [t for t in args.tasks if t not in surgical_envs.TASKS]
    if unknown:
        parser.error(f"unknown task ids {unknown}; known: {list(surgical_envs.TASKS)}")

    reference = None
    try:
        import panda_gym  # noqa: F401

        ref = [measure("PandaPickAndPlace-v3", args.seconds, seed=r)[0] for r in range(args.repeats)]
        reference = statistics.median(ref)
        print(f"{'PandaPickAndPlace-v3':<20} {reference:8.0f} steps/s  (runs: {', '.join(f'{x:.0f}' for x in ref)})")
    except ImportError:
        print("panda-gym is not installed: no reference ratio")

    for env_id in args.tasks:
        if not importable(env_id):
            print(f"{env_id:<20} skipped (module not importable yet)")
            continue
        runs = [measure(env_id, args.seconds, seed=r) for r in range(args.repeats)]
        speed = statistics.median(r[0] for r in runs)
        reset_ms = statistics.median(r[1] for r in runs)
        ratio = f"{speed / reference:5.2f}x panda" if reference else ""
        print(
            f"{env_id:<20} {speed:8.0f} steps/s  reset {reset_ms:6.1f} ms  {ratio}"
            f"  (runs: {', '.join(f'{r[0]:.0f}' for r in runs)})"
        )
    np.set_printoptions()


if __name__ == "__main__":
    main()
