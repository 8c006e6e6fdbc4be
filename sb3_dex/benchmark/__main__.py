"""``python -m sb3_dex.benchmark``: run sweeps of the paper's experiments and report them.

Examples::

    python -m sb3_dex.benchmark run --preset shard-a --jobs 2
    python -m sb3_dex.benchmark run --algos dex,ddpgbc,td3 --tasks psm --seeds 0-4 --steps 100000 --jobs 2
    python -m sb3_dex.benchmark status --preset shard-a
    python -m sb3_dex.benchmark report --results results --out docs/results
"""

from __future__ import annotations

import argparse
import ast
import shlex
import sys
from pathlib import Path

from sb3_dex.benchmark.cells import PRESETS, Cell, make_cells, parse_seeds, parse_tasks, preset_cells
from sb3_dex.benchmark.runner import cpu_count, run_sweep, status


def _cells(args: argparse.Namespace) -> list[Cell]:
    if args.preset:
        cells = preset_cells(args.preset, steps=args.steps)
        if args.algos:
            cells = [c for c in cells if c.algo in args.algos.split(",")]
        if args.tasks:
            cells = [c for c in cells if c.task in parse_tasks(args.tasks)]
        if args.seeds:
            cells = [c for c in cells if c.seed in parse_seeds(args.seeds)]
        return cells
    if not (args.algos and args.tasks and args.seeds):
        raise SystemExit("give --preset, or all of --algos, --tasks and --seeds")
    n_demos = [int(n) for n in args.n_demos.split(",")]
    overrides = dict(_parse_setting(text) for text in args.set)
    return make_cells(
        args.algos.split(","),
        parse_tasks(args.tasks),
        parse_seeds(args.seeds),
        steps=args.steps,
        n_demos=n_demos,
        overrides=[overrides],
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
    )


def _parse_setting(text: str) -> tuple[str, object]:
    """``key=value`` with a Python literal value (``alpha=1.0``, ``guidance='actor'``); other values stay strings."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise SystemExit(f"--set expects key=value, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_dex.benchmark", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "status"):
        cmd = sub.add_parser(name, help="run the cells that have no result yet" if name == "run" else "count cells done/left")
        cmd.add_argument("--preset", choices=sorted(PRESETS), help="a named sweep (Table I shards, table2, alpha, k)")
        cmd.add_argument("--algos", help="comma-separated algorithm presets, e.g. dex,ddpgbc,td3")
        cmd.add_argument("--tasks", help="psm, bipsm, ecm, all, or comma-separated env ids")
        cmd.add_argument("--seeds", help="e.g. 0-4 or 0,3")
        cmd.add_argument("--steps", type=int, default=100_000, help="env steps per run (default 100000)")
        cmd.add_argument("--n-demos", default="100", help="comma-separated demo counts (default 100)")
        cmd.add_argument("--eval-every", type=int, default=10_000)
        cmd.add_argument("--eval-episodes", type=int, default=20)
        cmd.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="constructor argument overriding the algorithm preset (repeatable), e.g. --set alpha=1.0",
        )
        cmd.add_argument("--results", type=Path, default=Path("results"), help="results folder (default results/)")
        if name == "run":
            cmd.add_argument("--jobs", type=int, default=min(2, cpu_count()), help="parallel worker processes")
            cmd.add_argument("--backend", choices=("local", "ray"), default="local")
            cmd.add_argument("--demo-cache", type=Path, default=None, help="demo cache folder (default <results>/demos)")
            cmd.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    report = sub.add_parser("report", help="aggregate result files into tables and plots")
    report.add_argument("--results", type=Path, nargs="+", default=[Path("results")])
    report.add_argument("--out", type=Path, default=Path("docs/results"), help="output stem: <out>.md, <out>_*.png")
    report.add_argument("--reps", type=int, default=20_000, help="bootstrap replications")
    report.add_argument("--notes", type=Path, help="markdown to append as the report's notes")
    args = parser.parse_args(argv)

    if args.command == "report":
        from sb3_dex.benchmark.report import write_report

        command = "python -m sb3_dex.benchmark " + " ".join(
            shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
        )
        notes = args.notes.read_text() if args.notes else None
        path = write_report(args.results, args.out, command, reps=args.reps, notes=notes)
        print(f"wrote {path}")
        return 0
    cells = _cells(args)
    if args.command == "status":
        state = status(cells, args.results)
        for key, names in state.items():
            print(f"{key:8s} {len(names)}")
        return 0
    try:
        run_sweep(
            cells,
            args.results,
            jobs=args.jobs,
            backend=args.backend,
            demo_cache=args.demo_cache,
            gym_packages=args.gym_packages,
        )
    except KeyboardInterrupt:
        print("interrupted: finished cells are kept, running ones resume from their last checkpoint on the next run")
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
