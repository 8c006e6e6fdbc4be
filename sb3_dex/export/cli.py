"""``python -m sb3_dex.export MODEL.zip --format torchscript|onnx -o OUT``: export a trained policy, optionally checked.

Exit status: 0 exported (and, with ``--check``, the check passed); 1 the check failed (an action differs by more
than ``--atol``); 2 anything else: a usage error (argparse's convention), a file that is not a model, an output
that cannot be written, an env that does not fit the model, nothing to check with. All of these are found before
the output is written.
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import sys
import zipfile
from pathlib import Path
from typing import Any

from gymnasium import spaces

from sb3_dex.common.checks import check_env_id, import_modules, int_arg, json_object_arg, real_arg
from sb3_dex.demos import DemoError
from sb3_dex.export.exporter import (
    FORMATS,
    ExportedPolicy,
    ExportError,
    check_export,
    export_policy,
    sample_observations,
)
from sb3_dex.fileio import check_writable


def load_algorithm(spec: str) -> Any:
    """An algorithm class from ``module:Class`` (e.g. ``sb3_dex:DEX``, ``stable_baselines3:TD3``)."""
    module_name, _, class_name = spec.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ExportError(f"--algo must name an importable algorithm class as module:Class, got {spec!r} ({exc})") from exc


def model_file(path: str) -> Path:
    """The zip ``model.save()`` wrote for ``path`` (SB3 adds ``.zip``), checked to be one.

    :param path: the path given on the command line
    :raises FileNotFoundError: no such file
    :raises ExportError: a file that is not a model saved with ``model.save()``
    """
    for candidate in (Path(path), Path(f"{path}.zip")):
        if candidate.is_file():
            break
    else:
        raise FileNotFoundError(f"no model file at {path}")
    try:
        with zipfile.ZipFile(candidate) as archive:
            json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ExportError(
            f"{candidate} is not a model saved with model.save() (a zip with SB3's 'data' record): {exc}"
        ) from exc
    return candidate


def check_policy_class(path: Path, algorithm: Any, spec: str) -> None:
    """Refuse, before loading, a model whose policy comes from another SB3 algorithm than ``--algo``'s.

    :param path: the model file
    :param algorithm: the ``--algo`` class
    :param spec: the ``--algo`` value, for the message
    """
    with zipfile.ZipFile(path) as archive:
        policy = json.loads(archive.read("data")).get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    aliases = getattr(algorithm, "policy_aliases", {})
    if not module.startswith("stable_baselines3.") or module in {cls.__module__ for cls in aliases.values()}:
        return
    found = re.match(r"stable_baselines3\.(\w+)\.policies", module)
    hint = f" (e.g. --algo stable_baselines3:{found.group(1).upper()})" if found else ""
    raise ExportError(
        f"{path} holds a policy of {module}, not one of {spec}: pass the algorithm that saved it with --algo{hint}"
    )


def check_env_fits(env: Any, model: Any, env_id: str) -> None:
    """The check's env must produce the observations and take the actions the model was trained on.

    :param env: the env made from ``--env``
    :param model: the loaded model
    :param env_id: the ``--env`` value, for the message
    """
    for what, ours, theirs in (
        ("observation", model.observation_space, env.observation_space),
        ("action", model.action_space, env.action_space),
    ):
        if _layout(ours) != _layout(theirs):
            raise ExportError(
                f"--env {env_id} does not fit the model: its {what} space is {_layout(theirs)}, the model was trained "
                f"on {_layout(ours)}; give the task the model was trained on"
            )


def _layout(space: spaces.Space) -> Any:
    if isinstance(space, spaces.Dict):
        return {key: tuple(sub.shape or ()) for key, sub in space.spaces.items()}
    return tuple(space.shape or ())


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 done, 1 the check failed, 2 error)."""
    parser = argparse.ArgumentParser(prog="python -m sb3_dex.export", description=__doc__)
    parser.add_argument("model", help="model file saved with model.save() (.zip)")
    parser.add_argument("--format", choices=FORMATS, default="torchscript", help="output format (default torchscript)")
    parser.add_argument("-o", "--output", required=True, help="output file (.pt for TorchScript, .onnx for ONNX)")
    parser.add_argument("--algo", default="sb3_dex:DEX", help="algorithm class as module:Class (default sb3_dex:DEX)")
    parser.add_argument("--check", action="store_true", help="check the export against model.predict(obs, deterministic=True)")
    parser.add_argument("--env", default=None, help="gymnasium id to sample the check's observations from")
    parser.add_argument("--env-kwargs", type=json_object_arg, default={}, help="JSON dict of gym.make keyword arguments")
    parser.add_argument(
        "--n-observations", type=int_arg(1), default=1000, help="observations the check compares (default 1000)"
    )
    parser.add_argument("--atol", type=real_arg(0.0), default=1e-5, help="tolerance of the check (default 1e-5)")
    parser.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    args = parser.parse_args(argv)
    try:
        path = model_file(args.model)
        algorithm = load_algorithm(args.algo)
        check_policy_class(path, algorithm, args.algo)
        check_writable(args.output)
        if args.env is not None:
            _import_env_packages(args.gym_packages)
            check_env_id("--env", args.env)
        try:
            model = algorithm.load(path, device="cpu")
        except Exception as exc:  # SB3 and torch raise whatever their readers meet in a damaged or foreign file
            raise ExportError(f"cannot load {path} as {args.algo}: {type(exc).__name__}: {exc}") from exc
        env: Any = None
        if args.check and args.env is not None:
            import gymnasium as gym

            env = gym.make(args.env, **args.env_kwargs)
        try:
            if env is not None:
                check_env_fits(env, model, args.env)
            elif args.check:
                sample_observations(model, 1)  # says what to pass when there is nothing to check with
            exported = export_policy(model, args.output, args.format)
            print(f"exported {path} to {exported} ({args.format}): {ExportedPolicy(exported).describe()}")
            if not args.check:
                return 0
            result = check_export(exported, model, env=env, n_observations=args.n_observations, atol=args.atol)
        finally:
            if env is not None:
                env.close()
        print(result)
        return 0 if result.passed else 1
    except (ExportError, DemoError, ImportError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _import_env_packages(modules: list[str]) -> None:
    """Register env ids: the project's tasks when installed, and any modules asked for."""
    try:
        import surgical_envs  # noqa: F401
    except ImportError:
        pass
    import_modules("--gym-packages", modules)
