"""Random-action speed of the surgical tasks, next to panda-gym's PandaPickAndPlace-v3 measured in the same run.

Usage::

    python speed/env_speed.py [--tasks NeedlePick-v0 PegTransfer-v0] [--seconds 5] [--repeats 3] [--bare-arms]

Every task (all of ``surgical_envs.TASKS`` by default; tasks whose module cannot be imported yet are skipped) steps
uniformly random actions for ``--seconds`` (resetting at episode ends; reset time is measured separately and not
counted in steps/s). Measurements run in rounds, each round measuring PandaPickAndPlace-v3 and then every task, so
that the ratio of a task to panda compares numbers taken minutes apart at most. Printed: medians over the rounds of
wall-clock steps/s, CPU steps/s (process time: less sensitive to other load on a shared machine), reset time, and the
median of the per-round CPU ratios to PandaPickAndPlace-v3 (skipped when panda-gym is not installed).

``--bare-arms`` adds two reference rows, one and two PSM arms alone in a world (no table, no objects) moving and
flipping their jaws at random with the tasks' physics (48 substeps per step): the floor under the one- and two-arm tasks.
"""

from __future__ import annotations

import argparse
import importlib
import math
import statistics
import time

import gymnasium as gym
import numpy as np

import surgical_envs
from surgical_envs.psm.arm import JAW_OPEN, Psm
from surgical_envs.psm.env import PSM1, PSM2_BASE, tool_down
from surgical_envs.sim import Simulation

REFERENCE = "PandaPickAndPlace-v3"
#: reference rows of ``--bare-arms``: name -> number of PSM arms
BARE_ARMS = {"bare PSM x1": 1, "bare PSM x2": 2}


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


class BareArms:
    """PSM arms alone in a world, stepped like a task: each step a random EEF move of up to 1 cm (real) per axis inside
    a box around the start, a random yaw, a random jaw command, then 48 physics steps.

    :param n_arms: 1 (PSM1) or 2 (PSM1 and PSM2 at the bimanual base poses)
    :param seed: seed of the random moves
    """

    def __init__(self, n_arms: int, seed: int):
        self.sim = Simulation()
        self.arms = [Psm(self.sim, 5.0, PSM1.position, PSM1.yaw)] + ([Psm(self.sim, 5.0, *PSM2_BASE)] if n_arms == 2 else [])
        starts = [np.array([2.5, 0.25, 3.776]), np.array([2.5, -0.25, 3.776])][:n_arms]
        # moves stay within the tasks' motion boxes (x forward of the start, y around it, z below it)
        self.boxes = [(start - np.array([0.0, 0.2, 0.3]), start + np.array([0.5, 0.2, 0.0])) for start in starts]
        for arm, start in zip(self.arms, starts, strict=True):
            q = arm.ik(start, tool_down(math.pi / 2))
            assert q is not None
            arm.reset_joints(q, JAW_OPEN)
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.wall = self.cpu = 0.0

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of wall-clock stepping time."""
        end = self.wall + seconds
        while self.wall < end:
            t0, c0 = time.perf_counter(), time.process_time()
            for arm, (low, high) in zip(self.arms, self.boxes, strict=True):
                arm.read()
                target = np.clip(arm.eef_pos + 0.05 * self.rng.uniform(-1, 1, 3), low, high)
                arm.move(target, tool_down(math.pi / 2 + 0.5 * self.rng.uniform(-1, 1)))
                arm.set_jaw(0.0 if self.rng.uniform() < 0.5 else JAW_OPEN)
            self.sim.step(48)
            self.wall += time.perf_counter() - t0
            self.cpu += time.process_time() - c0
            self.steps += 1

    def result(self) -> tuple[float, float, float]:
        """Wall-clock steps/s, CPU steps/s, reset time (none: 0)."""
        return self.steps / self.wall, self.steps / max(self.cpu, 1e-9), 0.0

    def close(self) -> None:
        """Release the world."""
        self.sim.close()


def measure_round(ids: list[str], seconds: float, seed: int, slice_s: float = 0.5) -> dict[str, tuple[float, float, float]]:
    """Measure all envs in one round, taking turns every ``slice_s`` seconds so that they share the machine's load."""
    runners = {env_id: BareArms(BARE_ARMS[env_id], seed) if env_id in BARE_ARMS else Runner(env_id, seed) for env_id in ids}
    for _ in range(max(1, round(seconds / slice_s))):
        for runner in runners.values():
            runner.run(slice_s)
    results = {env_id: runner.result() for env_id, runner in runners.items()}
    for runner in runners.values():
        if isinstance(runner, BareArms):
            runner.close()
        else:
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
    parser.add_argument("--bare-arms", action="store_true", help="add one and two PSM arms alone as reference rows")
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
    if args.bare_arms:
        ids += list(BARE_ARMS)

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
