"""Optuna search space of DEX (and of the project's other demo-guided algorithms) for rl-zoo3's ``-optimize``.

The sampler tunes the guidance weight α (log scale) and the kNN size k, the usual off-policy parameters
(learning rate, batch size, network width, Gaussian exploration noise) and, with a HER buffer, the number of
relabelled goals per transition. Parameters an algorithm's constructor does not take (e.g. ``k``) are not sampled.

The trial parameters are stored under names that :func:`convert_params` maps back to hyperparameters, so
``--storage S --study-name N --trial-id I`` rebuilds exactly what trial ``I`` trained with: both paths merge the
tuned ``policy_kwargs`` / ``replay_buffer_kwargs`` into the YAML entry's dicts (rl-zoo3's own converters replace
them), see :func:`merge_tuned`.
"""

from __future__ import annotations

import contextlib
import inspect
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise

#: search space (paper values: α 5, k 5, lr 1e-3, batch 128, 3x256, noise 0.1, 4 goals)
ALPHA_RANGE = (0.1, 20.0)
K_MAX = 16
LEARNING_RATE_RANGE = (1e-4, 3e-3)
BATCH_SIZES = (64, 128, 256, 512)
NET_ARCHS = ("64x3", "128x3", "256x3", "512x3")
NOISE_STD_RANGE = (0.0, 0.3)
N_SAMPLED_GOAL_RANGE = (1, 8)

#: hyperparameters holding dicts, which tuned values extend instead of replacing
NESTED = ("policy_kwargs", "replay_buffer_kwargs")
_HER_KEYS = ("n_sampled_goal", "goal_selection_strategy")

Sampler = Callable[[optuna.Trial, int, int, dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class TuningBase:
    """What the trial being sampled starts from.

    :param hyperparams: the YAML entry as rl-zoo3 passes it to the algorithm (strings already evaluated)
    :param her: whether the replay buffer relabels goals (a HER buffer, named or picked for a goal env)
    """

    hyperparams: dict[str, Any]
    her: bool


_context = threading.local()


@contextlib.contextmanager
def tuning(base: TuningBase) -> Iterator[None]:
    """Within this block (in this thread), the sampler and the trial callback work for an sb3-dex trial from ``base``.

    rl-zoo3 runs one trial per thread (``--n-jobs``), so a thread-local context is exact.

    :param base: the trial's starting point
    """
    previous = getattr(_context, "base", None)
    _context.base = base
    try:
        yield
    finally:
        _context.base = previous


def current_base() -> TuningBase | None:
    """The :class:`TuningBase` of the sb3-dex trial running in this thread, if any."""
    return getattr(_context, "base", None)


def parse_net_arch(value: str) -> list[int]:
    """``"256x3"`` -> ``[256, 256, 256]``."""
    width, _, depth = value.partition("x")
    return [int(width)] * int(depth)


def convert_params(params: dict[str, Any]) -> dict[str, Any]:
    """rl-zoo3 converter: trial parameters -> hyperparameters (exploration noise as ``noise_type``/``noise_std``).

    :param params: ``trial.params`` of a trial sampled by :func:`make_sampler`'s sampler
    :return: hyperparameters in the form of a YAML entry
    """
    hyperparams: dict[str, Any] = {key: params[key] for key in ("learning_rate", "batch_size", "alpha", "k") if key in params}
    if "net_arch" in params:
        hyperparams["policy_kwargs"] = {"net_arch": parse_net_arch(params["net_arch"])}
    if "noise_std" in params:
        hyperparams["noise_type"] = "normal"
        hyperparams["noise_std"] = params["noise_std"]
    if "n_sampled_goal" in params:
        hyperparams["replay_buffer_kwargs"] = {"n_sampled_goal": params["n_sampled_goal"]}
    return hyperparams


def merge_tuned(base: dict[str, Any], tuned: dict[str, Any], namespace: dict[str, Any] | None = None) -> dict[str, Any]:
    """``base`` updated with ``tuned``, where the dicts in :data:`NESTED` are merged key by key.

    :param base: a YAML entry (its dict values may still be strings, evaluated in ``namespace`` like rl-zoo3 does)
    :param tuned: the tuned hyperparameters
    :param namespace: globals for evaluating string values (rl-zoo3's ``exp_manager`` module namespace)
    """
    merged = {**base, **tuned}
    for key in NESTED:
        if key in tuned and base.get(key) is not None:
            value = base[key]
            if isinstance(value, str):
                value = eval(value, dict(namespace or {}))
            merged[key] = {**value, **tuned[key]}
    return merged


def is_goal_space(space: spaces.Space) -> bool:
    """Whether ``space`` is a goal dict, for which the project's algorithms pick a HER buffer."""
    return isinstance(space, spaces.Dict) and "desired_goal" in space.spaces


def _her_from_args(additional_args: dict[str, Any]) -> bool:
    # rl-zoo3 tests `replay_buffer_class == HerReplayBuffer`, False for the demo buffers: the HER kwargs tell too
    her_kwargs = additional_args.get("her_kwargs") or {}
    return bool(additional_args.get("using_her_replay_buffer")) or any(key in her_kwargs for key in _HER_KEYS)


def sample_params(
    trial: optuna.Trial,
    n_actions: int,
    additional_args: dict[str, Any],
    algorithm: type[BaseAlgorithm],
) -> dict[str, Any]:
    """Sample one trial's hyperparameters for ``algorithm``.

    :param trial: the Optuna trial
    :param n_actions: action dimension (for the exploration noise)
    :param additional_args: rl-zoo3's ``using_her_replay_buffer`` / ``her_kwargs``, used outside an sb3-dex objective
    :param algorithm: the algorithm class (parameters its constructor does not take are not sampled)
    :return: hyperparameters to update the YAML entry with
    """
    base = current_base()
    if base is None:
        base = TuningBase(
            {"replay_buffer_kwargs": dict(additional_args.get("her_kwargs") or {})}, _her_from_args(additional_args)
        )
    accepted = inspect.signature(algorithm.__init__).parameters
    params: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", *LEARNING_RATE_RANGE, log=True),
        "batch_size": trial.suggest_categorical("batch_size", BATCH_SIZES),
        "net_arch": trial.suggest_categorical("net_arch", NET_ARCHS),
    }
    if "action_noise" in accepted:
        params["noise_std"] = trial.suggest_float("noise_std", *NOISE_STD_RANGE)
    if "alpha" in accepted:
        params["alpha"] = trial.suggest_float("alpha", *ALPHA_RANGE, log=True)
    if "k" in accepted:
        default_support = accepted["demo_batch_size"].default if "demo_batch_size" in accepted else K_MAX
        support = int(base.hyperparams.get("demo_batch_size", default_support))
        params["k"] = trial.suggest_int("k", 1, min(K_MAX, support))
    if base.her:
        params["n_sampled_goal"] = trial.suggest_int("n_sampled_goal", *N_SAMPLED_GOAL_RANGE)
    hyperparams = convert_params(params)
    if "noise_std" in params:
        del hyperparams["noise_type"], hyperparams["noise_std"]
        std = params["noise_std"]
        hyperparams["action_noise"] = NormalActionNoise(np.zeros(n_actions), std * np.ones(n_actions))
    merged = merge_tuned(base.hyperparams, hyperparams)
    return {key: merged[key] for key in hyperparams}


def make_sampler(algorithm: type[BaseAlgorithm]) -> Sampler:
    """rl-zoo3 sampler (``HYPERPARAMS_SAMPLER`` entry) for ``algorithm``.

    :param algorithm: the algorithm class
    """

    def sampler(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
        return sample_params(trial, n_actions, additional_args, algorithm)

    sampler.__name__ = sampler.__qualname__ = f"sample_{algorithm.__name__.lower()}_params"
    sampler.__doc__ = f"rl-zoo3 sampler of {algorithm.__name__}: see :func:`sb3_dex.zoo.tuning.sample_params`."
    return sampler
