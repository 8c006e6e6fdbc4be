"""``python -m sb3_dex.export MODEL.zip --format torchscript|onnx -o OUT``: export a trained policy, optionally checked."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from sb3_dex.demos import DemoError
from sb3_dex.export.exporter import FORMATS, ExportedPolicy, ExportError, check_export, export_policy


def load_algorithm(spec: str) -> Any:
    """An algorithm class from ``module:Class`` (e.g. ``sb3_dex:DEX``, ``stable_baselines3:TD3``)."""
    module_name, _, class_name = spec.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ExportError(f"--algo must name an importable algorithm class as module:Class, got {spec!r} ({exc})") from exc


def _import_env_packages(modules: list[str]) -> None:
    """Register env ids: the project's tasks when installed, and any modules asked for."""
    try:
        import surgical_envs  # noqa: F401
    except ImportError:
        pass
    for module in modules:
        importlib.import_module(module)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 done, 1 the check failed, 2 error)."""
    parser = argparse.ArgumentParser(prog="python -m sb3_dex.export", description=__doc__)
    parser.add_argument("model", help="model file saved with model.save() (.zip)")
    parser.add_argument("--format", choices=FORMATS, default="torchscript", help="output format (default torchscript)")
    parser.add_argument("-o", "--output", required=True, help="output file (.pt for TorchScript, .onnx for ONNX)")
    parser.add_argument("--algo", default="sb3_dex:DEX", help="algorithm class as module:Class (default sb3_dex:DEX)")
    parser.add_argument("--check", action="store_true", help="check the export against model.predict(obs, deterministic=True)")
    parser.add_argument("--env", default=None, help="gymnasium id to sample the check's observations from")
    parser.add_argument("--env-kwargs", type=json.loads, default={}, help="JSON dict of gym.make keyword arguments")
    parser.add_argument("--n-observations", type=int, default=1000, help="observations the check compares (default 1000)")
    parser.add_argument("--atol", type=float, default=1e-5, help="tolerance of the check (default 1e-5)")
    parser.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    args = parser.parse_args(argv)
    try:
        if not (Path(args.model).is_file() or Path(f"{args.model}.zip").is_file()):
            raise FileNotFoundError(f"no model file at {args.model}")
        algorithm = load_algorithm(args.algo)
        model = algorithm.load(args.model, device="cpu")
        path = export_policy(model, args.output, args.format)
        print(f"exported {args.model} to {path} ({args.format}): {ExportedPolicy(path).describe()}")
        if not args.check:
            return 0
        env: Any = None
        if args.env is not None:
            _import_env_packages(args.gym_packages)
            import gymnasium as gym

            env = gym.make(args.env, **args.env_kwargs)
        try:
            result = check_export(path, model, env=env, n_observations=args.n_observations, atol=args.atol)
        finally:
            if env is not None:
                env.close()
        print(result)
        return 0 if result.passed else 1
    except (ExportError, DemoError, ImportError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
