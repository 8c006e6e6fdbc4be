"""Random-action speed of the surgical tasks, next to panda-gym's PandaPickAndPlace-v3 measured in the same run.

Usage::

    python benchmarks/env_speed.py [--tasks NeedlePick-v0 PegTransfer-v0] [--seconds 5] [--repeats 3]

Every task (all of ``surgical_envs.TASKS`` by default; tasks whose module cannot be imported yet are skipped) steps
uniformly random actions for ``--seconds`` (resetting at episode ends; reset time is measured separately and not
counted in steps/s). Measurements run in rounds, each round measuring PandaPickAndPlace-v3 and then every task, so
that the ratio of a task to panda compares numbers taken minutes apart at most. Printed: medians over the rounds of
wall-clock steps/s, CPU steps/s (process time: less sensitive to other load on a shared machine), reset time, and the
median of the per-round CPU ratios to PandaPickAndPlace-v3 (skipped when panda-gym is not installed).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import time

import gymnasium as gym
import surgical_envs

REFERENCE = "PandaPickAndPlace-v3"


def measure(env_id: str, seconds: float, seed: int = 0) -> tuple[float, float, float]:
    """Random-action wall-clock steps/s, CPU steps/s and mean reset time (ms) of one env."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    steps, resets = 0, 0
    wall, cpu, reset_time = 0.0, 0.0, 0.0
    while wall < seconds:
        action = env.action_space.sample()
        t0, c0 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(action)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        steps += 1
        if terminated or truncated:
            t0 = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - t0
            resets += 1
    env.close()
    return steps / wall, steps / max(cpu, 1e-9), 1000.0 * reset_time / max(resets, 1)


def importable(env_id: str) -> bool:
    """Whether the module behind a task id can be imported."""
    module = surgical_envs.TASKS[env_id][0].split(":")[0]
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=list(surgical_envs.TASKS), help="gymnasium ids to measure")
    parser.add_argument("--seconds", type=float, default=5.0, help="stepping time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of measurements (medians are printed)")
    args = parser.parse_args()
    unknown = [t for t in args.tasks if t not in surgical_envs.TASKS]
    if unknown:
        parser.error(f"unknown task ids {unknown}; known: {list(surgical_envs.TASKS)}")
    tasks = []
    for env_id in args.tasks:
        if importable(env_id):
            tasks.append(env_id)
        else:
            print(f"{env_id:<22} skipped (module not importable yet)")
    try:
        import panda_gym  # noqa: F401

        ids = [REFERENCE, *tasks]
    except ImportError:
        print("panda-gym is not installed: no reference ratio")
        ids = tasks

    results: dict[str, list[tuple[float, float, float]]] = {env_id: [] for env_id in ids}
    for r in range(args.repeats):
        for env_id in ids:
            results[env_id].append(measure(env_id, args.seconds, seed=r))

    print(f"{'env':<22} {'steps/s':>8} {'CPU steps/s':>12} {'reset ms':>9}  ratio (CPU, vs {REFERENCE})")
    for env_id in ids:
        runs = results[env_id]
        wall = statistics.median(x[0] for x in runs)
        cpu = statistics.median(x[1] for x in runs)
        reset_ms = statistics.median(x[2] for x in runs)
        ratio = ""
        if REFERENCE in results and env_id != REFERENCE:
            ratios = [x[1] / ref[1] for x, ref in zip(runs, results[REFERENCE], strict=True)]
            ratio = f"{statistics.median(ratios):5.2f}x  (rounds: {', '.join(f'{q:.2f}' for q in ratios)})"
        print(f"{env_id:<22} {wall:8.0f} {cpu:12.0f} {reset_ms:9.1f}  {ratio}")


if __name__ == "__main__":
    main()
