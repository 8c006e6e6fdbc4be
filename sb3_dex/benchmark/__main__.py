"""``python -m sb3_dex.benchmark``: run sweeps of the paper's experiments and report them.

Examples::

    python -m sb3_dex.benchmark run --preset shard-a --jobs 2
    python -m sb3_dex.benchmark run --algos dex,ddpgbc,td3 --tasks psm --seeds 0-4 --steps 100000 --jobs 2
    python -m sb3_dex.benchmark run --preset shard-d --lockstep 2 --jobs 2
    python -m sb3_dex.benchmark status --preset shard-a
    python -m sb3_dex.benchmark report --results results --out docs/results

Exit status of ``run``: 0 when no cell failed (every cell has its result, or is being run by another runner); 1
when at least one cell failed (its error is in ``<results>/failures/``; the next run retries it); 2 for a usage
error, found before any worker starts (argparse's convention); 130 when interrupted.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib.util
import inspect
import json
import shlex
import sys
from pathlib import Path

from sb3_dex.benchmark.cells import (
    EVAL_EPISODES,
    EVAL_EVERY,
    SWEEPS,
    Cell,
    make_cells,
    parse_seeds,
    parse_tasks,
    preset_cells,
)
from sb3_dex.benchmark.runner import cpu_count, run_sweep, status
from sb3_dex.common.checks import check_env_id, check_int, import_modules, int_arg
from sb3_dex.fileio import check_writable_folder


def _cells(args: argparse.Namespace) -> list[Cell]:
    """The cells the arguments describe, every name and number checked (ValueError naming the argument).

    With ``--preset``, ``--algos``/``--tasks``/``--seeds`` select among the preset's cells and ``--set``,
    ``--eval-every`` and ``--eval-episodes`` apply on top of each of them (``--set`` over the preset's own settings);
    its demo counts are the preset's."""
    algos = _algos(args.algos) if args.algos else None
    tasks = _tasks(args.tasks, args.gym_packages) if args.tasks else None
    seeds = _seeds(args.seeds) if args.seeds else None
    given = dict(eval_every=args.eval_every, eval_episodes=args.eval_episodes)
    evaluation = {key: value for key, value in given.items() if value is not None}
    if args.preset:
        if args.n_demos is not None:
            raise ValueError(f"--n-demos cannot be combined with --preset: {args.preset} sets the demo counts itself")
        cells = [
            c
            for c in preset_cells(args.preset, steps=args.steps)
            if (algos is None or c.algo in algos) and (tasks is None or c.task in tasks) and (seeds is None or c.seed in seeds)
        ]
        overrides = _settings(args.set, sorted({c.algo for c in cells}))
        # a --set of a key the preset varies (alpha over --preset alpha) leaves one cell of each such group
        cells = list(
            dict.fromkeys(
                dataclasses.replace(c, overrides=tuple(sorted({**dict(c.overrides), **overrides}.items())), **evaluation)
                for c in cells
            )
        )
    elif not (algos and tasks and seeds):
        raise ValueError("give --preset, or all of --algos, --tasks and --seeds")
    else:
        n_demos = [check_int("--n-demos", _integer("--n-demos", n), minimum=1) for n in (args.n_demos or "100").split(",")]
        overrides = _settings(args.set, algos)
        cells = make_cells(algos, tasks, seeds, steps=args.steps, n_demos=n_demos, overrides=[overrides], **evaluation)
    if not cells:
        raise ValueError("no cell matches: --algos, --tasks and --seeds select nothing of the preset")
    return cells


def _algos(text: str) -> list[str]:
    from sb3_dex.baselines import PRESETS as ALGORITHM_PRESETS

    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in ALGORITHM_PRESETS]
    if unknown or not names:
        raise ValueError(
            f"--algos: unknown algorithm {', '.join(unknown) or repr(text)}; choose from {', '.join(ALGORITHM_PRESETS)}"
        )
    return names


def _tasks(text: str, gym_packages: list[str]) -> list[str]:
    importlib.import_module("surgical_envs")
    import_modules("--gym-packages", gym_packages)
    tasks = parse_tasks(text)
    if not tasks:
        raise ValueError(f"--tasks selects no task: {text!r}")
    return [check_env_id("--tasks", task) for task in tasks]


def _seeds(text: str) -> list[int]:
    try:
        seeds = parse_seeds(text)
    except ValueError:
        raise ValueError(f"--seeds must be seeds >= 0 as ranges and lists, e.g. 0-4 or 0,3, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds must select at least one seed >= 0 (e.g. 0-4 or 0,3), got {text!r}")
    return seeds


def _integer(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{name} must be comma-separated integers, got {text!r}") from None


def _parse_setting(text: str) -> tuple[str, object]:
    """``key=value`` with a Python literal value (``alpha=1.0``, ``guidance='actor'``) or a JSON one (``false``,
    ``null``, as a shell user may write them); other values stay strings."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise ValueError(f"--set expects key=value, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        pass
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def _settings(texts: list[str], algos: list[str]) -> dict[str, object]:
    """The ``--set`` values; every key must be a constructor argument of every algorithm of the sweep."""
    from sb3_dex.baselines import PRESETS as ALGORITHM_PRESETS

    overrides = dict(_parse_setting(text) for text in texts)
    for algo in algos:
        accepted = inspect.signature(ALGORITHM_PRESETS[algo][0].__init__).parameters
        if any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in accepted.values()):
            continue
        unknown = sorted(set(overrides) - set(accepted))
        if unknown:
            raise ValueError(f"--set {', '.join(unknown)}: not an argument of {algo} ({ALGORITHM_PRESETS[algo][0].__name__})")
    return overrides


def _check_report(args: argparse.Namespace) -> None:
    """A report needs result files to read and a folder to write to."""
    from sb3_dex.benchmark.report import load_records

    missing = [str(folder) for folder in args.results if not folder.is_dir()]
    if missing:
        raise ValueError(f"--results: no such folder {', '.join(missing)}")
    if not load_records(args.results):
        raise ValueError(f"--results: no result files in {', '.join(map(str, args.results))}; run the sweep first")
    check_writable_folder(args.out.parent)


def _check_run(args: argparse.Namespace) -> None:
    """What would only fail once workers run: the folders to write, the backend."""
    check_writable_folder(args.results)
    if args.demo_cache is not None:
        check_writable_folder(args.demo_cache)
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ValueError("--backend ray needs Ray: pip install 'ray[default]' (and `ray start` on every machine)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_dex.benchmark", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "status"):
        cmd = sub.add_parser(name, help="run the cells that have no result yet" if name == "run" else "count cells done/left")
        cmd.add_argument("--preset", choices=sorted(SWEEPS), help="a named sweep (Table I shards, table2, alpha, k, ProDEX)")
        cmd.add_argument("--algos", help="comma-separated algorithm presets, e.g. dex,ddpgbc,td3")
        cmd.add_argument("--tasks", help="psm, bipsm, ecm, all, or comma-separated env ids")
        cmd.add_argument("--seeds", help="e.g. 0-4 or 0,3")
        cmd.add_argument("--steps", type=int_arg(1), default=100_000, help="env steps per run (default 100000)")
        cmd.add_argument("--n-demos", help="comma-separated demo counts (default 100; a preset sets its own)")
        cmd.add_argument("--eval-every", type=int_arg(1), help=f"env steps between evaluations (default {EVAL_EVERY})")
        cmd.add_argument("--eval-episodes", type=int_arg(1), help=f"episodes per evaluation (default {EVAL_EPISODES})")
        cmd.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="constructor argument overriding the algorithm preset, and a sweep preset's own settings "
            "(repeatable), e.g. --set alpha=1.0",
        )
        cmd.add_argument("--results", type=Path, default=Path("results"), help="results folder (default results/)")
        cmd.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
        if name == "run":
            cmd.add_argument("--jobs", type=int_arg(1), default=min(2, cpu_count()), help="parallel worker processes")
            cmd.add_argument("--backend", choices=("local", "ray"), default="local")
            cmd.add_argument("--demo-cache", type=Path, default=None, help="demo cache folder (default <results>/demos)")
            cmd.add_argument(
                "--lockstep",
                type=int_arg(1),
                default=1,
                metavar="K",
                help="train up to K cells that differ only by seed as one lockstep group in one worker (DDPG-family "
                "methods; see docs/benchmark.md); default 1: every cell alone",
            )
    report = sub.add_parser("report", help="aggregate result files into tables and plots")
    report.add_argument("--results", type=Path, nargs="+", default=[Path("results")])
    report.add_argument("--out", type=Path, default=Path("docs/results"), help="output stem: <out>.md, <out>_*.png")
    report.add_argument("--reps", type=int_arg(1), default=20_000, help="bootstrap replications")
    report.add_argument("--notes", type=Path, help="markdown to append as the report's notes")
    args = parser.parse_args(argv)

    if args.command == "report":
        from sb3_dex.benchmark.report import write_report

        command = "python -m sb3_dex.benchmark " + " ".join(
            shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
        )
        try:
            _check_report(args)
            notes = args.notes.read_text() if args.notes else None
        except (ValueError, OSError) as exc:
            parser.error(str(exc))
        path = write_report(args.results, args.out, command, reps=args.reps, notes=notes)
        print(f"wrote {path}")
        return 0
    try:
        cells = _cells(args)
        if args.command == "run":
            _check_run(args)
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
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
            lockstep=args.lockstep,
        )
    except KeyboardInterrupt:
        print("interrupted: finished cells are kept, running ones resume from their last checkpoint on the next run")
        return 130
    return 1 if status(cells, args.results)["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
