"""Where the time of a whole DEX run goes: env stepping, action selection, minibatch drawing, updates, evaluation.

Trains DEX on a task with the packaged zoo settings (``zoo_hyperparams/dex.yml``: 100 auto-collected demos, α 5,
k 5, a 1e5 replay buffer) and the evaluation of ``scripts/train.sh`` (20 episodes every 10k steps), on one torch
thread, and prints the wall and CPU time of each part and the final success rate. The parts are timed by wrapping
the model's own methods, so the run is the one ``learn()`` makes.

    python speed/dex_run_time.py --env NeedlePick-v0 --steps 100000 [--update-loop fast|reference]

To compare against an earlier release, run this script with that release's source first on the path (a git
worktree of it, ``PYTHONPATH=<worktree>:<worktree>/envs``) and without ``--update-loop``; runs side by side on the two
cores of a machine compare best through their CPU times.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.monitor import Monitor

import sb3_dex
import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex import DEX

ZOO_FILE = Path(__file__).resolve().parent.parent / "zoo_hyperparams" / "dex.yml"


class Clock:
    """Wall and CPU seconds spent inside wrapped callables, per part (a part nested in another is not counted
    twice: the outer part gets only its own time)."""

    def __init__(self) -> None:
        self.wall: defaultdict[str, float] = defaultdict(float)
        self.cpu: defaultdict[str, float] = defaultdict(float)
        self._stack: list[str] = []

    def wrap(self, owner: Any, name: str, part: str) -> None:
        method: Callable[..., Any] = getattr(owner, name)

        @functools.wraps(method)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._stack:
                self._pause(self._stack[-1])
            self._stack.append(part)
            self._start = (time.perf_counter(), time.process_time())
            try:
                return method(*args, **kwargs)
            finally:
                self._pause(self._stack.pop())
                self._start = (time.perf_counter(), time.process_time())

        setattr(owner, name, timed)

    def _pause(self, part: str) -> None:
        wall, cpu = self._start
        self.wall[part] += time.perf_counter() - wall
        self.cpu[part] += time.process_time() - cpu


def zoo_settings(env_id: str) -> dict[str, Any]:
    with open(ZOO_FILE) as file:
        settings = dict(yaml.safe_load(file)[env_id])
    settings.pop("n_timesteps")
    settings.pop("monitor_kwargs", None)
    buffer_kwargs = settings.pop("replay_buffer_kwargs", None)
    if buffer_kwargs:
        settings["replay_buffer_kwargs"] = eval(buffer_kwargs, {"dict": dict})  # the zoo's own convention
    settings.pop("replay_buffer_class", None)
    return settings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="NeedlePick-v0")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--update-loop", choices=("fast", "reference"), help="DEX's update loop (releases that have it)")
    args = parser.parse_args()
    th.set_num_threads(1)

    settings = zoo_settings(args.env)
    if args.update_loop is not None:
        if "update_loop" not in inspect.signature(DEX).parameters:
            raise SystemExit("this release of sb3_dex has no update_loop option: leave --update-loop out")
        settings["update_loop"] = args.update_loop
    clock = Clock()
    start = time.perf_counter(), time.process_time()
    model = DEX(env=Monitor(gym.make(args.env), info_keywords=("is_success",)), seed=args.seed, **settings)
    eval_env = Monitor(gym.make(args.env))
    # SB3 keeps the success rates of its evaluations only when it writes them to a log folder
    log_folder = tempfile.mkdtemp(prefix="dex_run_time_")
    evaluation = EvalCallback(
        eval_env, n_eval_episodes=args.eval_episodes, eval_freq=args.eval_freq, log_path=log_folder, verbose=1
    )
    clock.wrap(model, "_ensure_demonstrations", "demo collection")
    clock.wrap(model.env, "step", "env stepping")
    clock.wrap(model, "_sample_action", "action selection")
    clock.wrap(model, "train", "updates")
    for draw in ("_draw_minibatches", "_sample_demos"):
        if hasattr(model, draw):
            clock.wrap(model, draw, "minibatch drawing")
    clock.wrap(evaluation, "_on_step", "evaluation")
    model.learn(args.steps, callback=evaluation)
    wall, cpu = time.perf_counter() - start[0], time.process_time() - start[1]

    loop = settings.get("update_loop", "(release without the option)")
    print(f"sb3_dex {sb3_dex.__version__} from {Path(sb3_dex.__file__).parent}, update loop {loop}")
    print(f"{args.env}, {args.steps} env steps, seed {args.seed}, torch threads 1")
    print(f"  {'part':20s} {'wall s':>8s} {'cpu s':>8s} {'cpu %':>6s}")
    for part in ("demo collection", "env stepping", "action selection", "minibatch drawing", "updates", "evaluation"):
        print(f"  {part:20s} {clock.wall[part]:8.1f} {clock.cpu[part]:8.1f} {100 * clock.cpu[part] / cpu:6.1f}")
    other_wall, other_cpu = wall - sum(clock.wall.values()), cpu - sum(clock.cpu.values())
    print(f"  {'other':20s} {other_wall:8.1f} {other_cpu:8.1f} {100 * other_cpu / cpu:6.1f}")
    print(f"  {'total':20s} {wall:8.1f} {cpu:8.1f}   ({wall / 60:.1f} min wall, {cpu / 60:.1f} min cpu)")
    successes = np.asarray(evaluation.evaluations_successes)
    if successes.size:
        steps, rates = evaluation.evaluations_timesteps, successes.mean(1)
        curve = ", ".join(f"{step // 1000}k {rate:.2f}" for step, rate in zip(steps, rates, strict=True))
        print(f"  success ({args.eval_episodes} episodes): {curve}")


if __name__ == "__main__":
    main()
