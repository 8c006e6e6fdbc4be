"""Learning curves of DEX seeds trained as one vectorised lockstep group, beside the single runs of the same seeds.

The group trains the seeds with the benchmark's settings (the method's preset, 100 demos of each seed) and is
evaluated as a benchmark cell is (20 deterministic episodes every 10k env steps, the cell's evaluation seeds); the
single runs' curves are read from their result files.

    python speed/lockstep_learning.py --env NeedlePick-v0 --seeds 0,1,2 --steps 40000 --results results/table1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import torch as th

import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex.benchmark import Cell
from sb3_dex.benchmark.cells import result_path
from sb3_dex.benchmark.train import _Evaluation, build_model
from sb3_dex.lockstep import Lockstep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="dex")
    parser.add_argument("--env", default="NeedlePick-v0")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--results", type=Path, default=Path("results/table1"), help="where the single runs' files are")
    parser.add_argument("--demo-cache", type=Path, default=None, help="default: <results>/demos")
    args = parser.parse_args()
    th.set_num_threads(1)
    cells = [Cell(args.algo, args.env, int(seed)) for seed in args.seeds.split(",")]
    envs = [gym.make(cell.task) for cell in cells]
    demo_cache = args.demo_cache or args.results / "demos"
    group = Lockstep.build(lambda index, seed: build_model(cells[index], envs[index], demo_cache), [c.seed for c in cells])
    group = Lockstep(group.models, vectorize=True, streams=group.streams)
    curves: list[list[list[float]]] = [[] for _ in cells]
    callbacks = [
        _Evaluation(cell, gym.make(cell.task), curve, lambda model, points: None)
        for cell, curve in zip(cells, curves, strict=True)
    ]
    group.learn(args.steps, callbacks=callbacks)
    print(f"\n{args.algo} on {args.env}: success at each evaluation, vectorised lockstep group vs single runs")
    for cell, curve in zip(cells, curves, strict=True):
        single = (
            json.loads(result_path(args.results, cell).read_text())["curve"]
            if result_path(args.results, cell).exists()
            else []
        )
        alone = {int(step): score for step, score in single}
        row = "  ".join(f"{int(step) // 1000}k {score:.2f}/{alone.get(int(step), float('nan')):.2f}" for step, score in curve)
        print(f"seed {cell.seed}: {row}")


if __name__ == "__main__":
    main()
