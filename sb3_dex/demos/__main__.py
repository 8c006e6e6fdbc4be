"""``python -m sb3_dex.demos``: collect, convert and inspect demonstration files."""

from __future__ import annotations

import argparse
import json
import sys

from sb3_dex.common.checks import MAX_SEED, check_env_id, import_modules, int_arg, json_object_arg
from sb3_dex.demos.collect import CollectionError, collect_demonstrations
from sb3_dex.demos.dataset import DemoError, Demonstrations
from sb3_dex.demos.record import add_record_parser, run_record
from sb3_dex.fileio import check_writable


def _import_tasks() -> None:
    """Register the project's tasks so ids like NeedlePick-v0 resolve."""
    import surgical_envs  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_dex.demos", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    collect = sub.add_parser("collect", help="run an env's scripted expert and save the episodes")
    collect.add_argument("--env", required=True, help="gymnasium id, e.g. NeedlePick-v0")
    collect.add_argument("-n", "--n-episodes", type=int_arg(1), default=100, help="episodes to keep (default 100)")
    collect.add_argument("-o", "--output", required=True, help="output .npz file")
    collect.add_argument("--seed", type=int_arg(0, MAX_SEED), default=0, help="seed of the first episode (default 0)")
    collect.add_argument("--env-kwargs", type=json_object_arg, default={}, help="JSON dict of gym.make keyword arguments")
    collect.add_argument("--keep-failures", action="store_true", help="keep episodes in which the expert failed")
    collect.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")

    convert = sub.add_parser("convert", help="convert a SurRoL-style demo file (pickled) to the safe format")
    convert.add_argument("input")
    convert.add_argument("output")
    convert.add_argument("--trusted", action="store_true", help="confirm that you trust the input file (it is unpickled)")
    convert.add_argument("--env-id", default=None, help="record this env id in the metadata")

    info = sub.add_parser("info", help="print a summary of a demo file")
    info.add_argument("path")
    info.add_argument("--trusted", action="store_true", help="allow pickle (SurRoL-style files)")

    add_record_parser(sub)

    args = parser.parse_args(argv)
    if args.command == "record":
        return run_record(args)
    try:
        _check_usage(args)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        if args.command == "collect":
            demos = collect_demonstrations(
                args.env,
                args.n_episodes,
                seed=args.seed,
                require_success=False if args.keep_failures else None,
                env_kwargs=args.env_kwargs,
            )
            demos.save(args.output)
            print(f"saved {demos.describe()} to {args.output}")
        elif args.command == "convert":
            demos = Demonstrations.load(args.input, trusted=args.trusted)
            if args.env_id:
                demos.metadata["env_id"] = args.env_id
            demos.save(args.output)
            print(f"converted {demos.describe()} to {args.output}")
        else:
            demos = Demonstrations.load(args.path, trusted=args.trusted)
            print(demos.describe())
            print(json.dumps(demos.metadata, indent=2, sort_keys=True))
    except CollectionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except DemoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _check_usage(args: argparse.Namespace) -> None:
    """What can be known to fail before any episode is collected or file read: the env id, the output file."""
    if args.command == "collect":
        _import_tasks()
        import_modules("--gym-packages", args.gym_packages)
        check_env_id("--env", args.env)
        _check_env_kwargs(args.env, args.env_kwargs)
    if args.command in ("collect", "convert"):
        check_writable(args.output)


def _check_env_kwargs(env_id: str, env_kwargs: dict) -> None:
    """Make the env once with ``env_kwargs``: an argument it does not take fails here, not after the first episode."""
    if not env_kwargs:
        return
    import gymnasium as gym

    try:
        gym.make(env_id, **env_kwargs).close()
    except TypeError as exc:
        raise ValueError(f"--env-kwargs {json.dumps(env_kwargs)} are not arguments of {env_id}: {exc}") from exc


if __name__ == "__main__":
    sys.exit(main())
