"""Collecting demonstrations from a scripted expert, and the on-disk demo cache.

The expert protocol: the unwrapped env has a method ``expert_action(obs) -> action`` that returns the scripted
expert's action for the observation the env last returned (SurRoL's ``get_oracle_action(obs)`` is accepted too).
Experts may keep a per-episode plan made in ``reset``, so they are always queried with the env's latest
observation, in order.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_dex.common.checks import check_int, check_seed
from sb3_dex.demos.dataset import DemoError, DemoFileError, Demonstrations, Episode, space_description
from sb3_dex.fileio import file_lock
from sb3_dex.version import __version__

logger = logging.getLogger("sb3_dex.demos")

ExpertFn = Callable[[Any], np.ndarray]
EXPERT_METHODS = ("expert_action", "get_oracle_action")


class NoExpertError(DemoError):
    """The env exposes no scripted expert, so demonstrations cannot be collected automatically."""


class CollectionError(DemoError):
    """The scripted expert could not produce the episodes asked for (too few successes, or episodes without end)."""


def find_expert(env: gym.Env) -> ExpertFn:
    """Return the env's scripted expert (``expert_action`` or SurRoL's ``get_oracle_action``)."""
    for owner in (env, env.unwrapped):
        for name in EXPERT_METHODS:
            method = getattr(owner, name, None)
            if callable(method):
                return method
    raise NoExpertError(
        f"{_env_name(env)} has no scripted expert (no `expert_action(obs)` or `get_oracle_action(obs)` method), so "
        "demonstrations cannot be collected automatically. Pass them instead: DEX(..., demonstrations='demos.npz') "
        "with a file from `python -m sb3_dex.demos collect`, or a list of episode dicts "
        "(observations, actions, rewards, terminations, truncations)."
    )


def has_expert(env: gym.Env) -> bool:
    try:
        find_expert(env)
    except NoExpertError:
        return False
    return True


def collect_demonstrations(
    env: gym.Env | str,
    n_episodes: int,
    seed: int = 0,
    require_success: bool | None = None,
    max_attempts: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    progress_bar: bool = True,
) -> Demonstrations:
    """Run the env's scripted expert and keep ``n_episodes`` episodes.

    Every episode runs until the env terminates or truncates (the expert keeps holding after success, as SurRoL's
    demo generator does). Attempt ``i`` resets with ``seed + i``, so collection is reproducible.

    :param env: an env (with a time limit) or a gymnasium id
    :param n_episodes: number of episodes to keep
    :param seed: seed of the first attempt
    :param require_success: keep only episodes in which ``info["is_success"]`` was true at some step (SurRoL's rule).
        ``None``: decided by the env, True if it reports ``is_success``, else every episode is kept (fixed-length
        demos, e.g. ActiveTrack)
    :param max_attempts: give up after this many episodes (default ``10 * n_episodes``)
    :param env_kwargs: keyword arguments for ``gym.make`` when ``env`` is an id
    :param progress_bar: show a progress bar
    :return: the demonstrations, with metadata saying how they were produced
    """
    check_int("n_episodes", n_episodes, minimum=1)
    check_seed("seed", seed)
    if max_attempts is not None:
        check_int("max_attempts", max_attempts, minimum=1)
    owns_env = isinstance(env, str)
    env_obj = gym.make(env, **(env_kwargs or {})) if isinstance(env, str) else env
    try:
        expert = find_expert(env_obj)
        max_attempts = max_attempts or 10 * n_episodes
        episodes: list[Episode] = []
        attempts = 0
        bar = _progress(n_episodes, f"demos {_env_name(env_obj)}", progress_bar)
        while len(episodes) < n_episodes:
            if attempts >= max_attempts:
                raise CollectionError(
                    f"the scripted expert of {_env_name(env_obj)} succeeded in only {len(episodes)} of {attempts} "
                    f"episodes, fewer than the {n_episodes} asked for"
                )
            episode = _run_episode(env_obj, expert, seed + attempts)
            attempts += 1
            if require_success is None:
                require_success = episode.successes is not None
            if not require_success or episode.succeeded:
                episodes.append(episode)
                bar.update(1)
        bar.close()
        spec = env_obj.spec
        metadata = {
            "env_id": spec.id if spec is not None else None,
            "env_kwargs": _jsonable(spec.kwargs if spec is not None else env_kwargs or {}),
            "observation_space": space_description(env_obj.observation_space),
            "action_space": space_description(env_obj.action_space),
            "produced_by": {
                "source": "scripted expert",
                "seed": seed,
                "attempts": attempts,
                "require_success": bool(require_success),
            },
            "versions": _versions(),
        }
        return Demonstrations(episodes, metadata)
    finally:
        if owns_env:
            env_obj.close()


def _run_episode(env: gym.Env, expert: ExpertFn, seed: int, step_limit: int = 100_000) -> Episode:
    obs, info = env.reset(seed=seed)
    observations, actions, rewards, terms, truncs, successes = [obs], [], [], [], [], []
    reports_success = "is_success" in info
    for _ in range(step_limit):
        action = np.asarray(expert(obs), dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        terms.append(terminated)
        truncs.append(truncated)
        reports_success = reports_success or "is_success" in info
        successes.append(float(info.get("is_success", 0.0)))
        if terminated or truncated:
            break
    else:
        raise CollectionError(f"{_env_name(env)} did not end an episode within {step_limit} steps: wrap it in a TimeLimit")
    if isinstance(observations[0], dict):
        obs_arrays: Any = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    else:
        obs_arrays = np.stack(observations)
    return Episode(
        obs_arrays,
        np.stack(actions),
        np.array(rewards),
        np.array(terms),
        np.array(truncs),
        np.array(successes) if reports_success else None,
    )


# ------------------------------------------------------------------------------------------------ the cache
def default_cache_dir() -> Path:
    """``$SB3_DEX_CACHE_DIR``, else ``$XDG_CACHE_HOME/sb3_dex/demos``, else ``~/.cache/sb3_dex/demos``."""
    if os.environ.get("SB3_DEX_CACHE_DIR"):
        return Path(os.environ["SB3_DEX_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "sb3_dex" / "demos"


def cache_path(
    env_id: str,
    n_episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Where the cached demos for (env id, count, seed, env kwargs) live."""
    key = json.dumps({"env_kwargs": _jsonable(env_kwargs or {}), "format": 1}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:10]
    safe_id = "".join(c if c.isalnum() or c in "-_." else "_" for c in env_id)
    return Path(cache_dir or default_cache_dir()) / f"{safe_id}-n{n_episodes}-seed{seed}-{digest}.npz"


def cached_demonstrations(
    env_id: str,
    n_episodes: int,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    progress_bar: bool = True,
    env: gym.Env | None = None,
) -> tuple[Demonstrations, Path, bool]:
    """Load demos from the cache, or collect and cache them.

    Safe for concurrent processes: an inter-process lock makes sure one process collects while the others wait,
    and the file is written atomically, so a reader never sees a partial file. A cache file that fails to load
    (damaged, truncated, written by a crashed older version, or not a demo file at all) is collected again and
    replaced, with a warning in the log.

    :param env_id: gymnasium id of the env
    :param n_episodes: number of episodes
    :param seed: seed of the first collection attempt
    :param env_kwargs: keyword arguments of ``gym.make``
    :param cache_dir: cache folder (default :func:`default_cache_dir`)
    :param progress_bar: show a progress bar while collecting
    :param env: collect with this instance of ``env_id`` instead of making one (for envs that allow only one
        instance per process)
    :return: the demos, the cache file, and whether they were collected now (False: read from the cache)
    """
    path = cache_path(env_id, n_episodes, seed, env_kwargs, cache_dir)
    with file_lock(path):
        if path.exists():
            try:
                return Demonstrations.load(path), path, False
            except DemoFileError as exc:
                logger.warning("The demo cache %s is damaged (%s); collecting the demonstrations again.", path, exc)
        source = env if env is not None else env_id
        demos = collect_demonstrations(source, n_episodes, seed=seed, env_kwargs=env_kwargs, progress_bar=progress_bar)
        demos.save(path)
        return demos, path, True


# --------------------------------------------------------------------------------------------------- helpers
def _env_name(env: gym.Env) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else type(env.unwrapped).__name__


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=repr, sort_keys=True))


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"sb3_dex": __version__, "numpy": np.__version__, "gymnasium": gym.__version__}
    for name in ("stable-baselines3", "pybullet"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, desc: str, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="ep")
