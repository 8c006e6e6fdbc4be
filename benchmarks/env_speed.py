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


class Runner:
    """One env stepping random actions, with its own clocks (episode ends reset it; resets are timed apart).

    :param env_id: gymnasium id
    :param seed: seed of the env and of its action space
    """

    def __init__(self, env_id: str, seed: int):
        self.env = gym.make(env_id)
        self.env.action_space.seed(seed)
        self.env.reset(seed=seed)
        self.steps = self.resets = 0
        self.wall = self.cpu = self.reset_time = 0.0

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of wall-clock stepping time."""
        end = self.wall + seconds
        while self.wall < end:
            action = self.env.action_space.sample()
            t0, c0 = time.perf_counter(), time.process_time()
            _, _, terminated, truncated, _ = self.env.step(action)
            self.wall += time.perf_counter() - t0
            self.cpu += time.process_time() - c0
            self.steps += 1
            if terminated or truncated:
                t0 = time.perf_counter()
                self.env.reset()
                self.reset_time += time.perf_counter() - t0
                self.resets += 1

    def result(self) -> tuple[float, float, float]:
        """Wall-clock steps/s, CPU steps/s, mean reset time (ms)."""
        return self.steps / self.wall, self.steps / max(self.cpu, 1e-9), 1000.0 * self.reset_time / max(self.resets, 1)


def measure_round(ids: list[str], seconds: float, seed: int, slice_s: float = 0.5) -> dict[str, tuple[float, float, float]]:
    """Measure all envs in one round, taking turns every ``slice_s`` seconds so that they share the machine's load."""
    runners = {env_id: Runner(env_id, seed) for env_id in ids}
    for _ in range(max(1, round(seconds / slice_s))):
        for runner in runners.values():
            runner.run(slice_s)
    results = {env_id: runner.result() for env_id, runner in runners.items()}
    for runner in runners.values():
        runner.env.close()
    return results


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
        for env_id, result in measure_round(ids, args.seconds, seed=r).items():
            results[env_id].append(result)

    print(f"{'env':<22} {'steps/s':>8} {'CPU steps/s':>12} {'reset ms':>9}  ratio vs {REFERENCE}: wall-clock, CPU")
    for env_id in ids:
        runs = results[env_id]
        wall = statistics.median(x[0] for x in runs)
        cpu = statistics.median(x[1] for x in runs)
        reset_ms = statistics.median(x[2] for x in runs)
        ratio = ""
        if REFERENCE in results and env_id != REFERENCE:
            pairs = list(zip(runs, results[REFERENCE], strict=True))
            wall_ratio = statistics.median(x[0] / ref[0] for x, ref in pairs)
            cpu_ratios = [x[1] / ref[1] for x, ref in pairs]
            ratio = (
                f"{wall_ratio:5.2f}x, {statistics.median(cpu_ratios):5.2f}x"
                f"  (CPU rounds: {', '.join(f'{q:.2f}' for q in cpu_ratios)})"
            )
        print(f"{env_id:<22} {wall:8.0f} {cpu:12.0f} {reset_ms:9.1f}  {ratio}")


if __name__ == "__main__":
    main()
