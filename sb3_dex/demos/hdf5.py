"""robomimic-style HDF5 demonstration files (robosuite, MimicGen, ...) as demonstrations (``pip install 'sb3-dex[hdf5]'``).

The layout read, one group per demonstration::

    data/                      attrs: env_args (JSON, optional)
      demo_0/
        obs/<key>              (T, ...) the observation before each action
        next_obs/<key>         (T, ...) the observation after each action (optional)
        actions                (T, A)
        rewards                (T,)
        dones                  (T,)    optional
        is_success             (T,)    optional, not robomimic's: per-step success flags
      demo_1/ ...
    mask/<filter key>          names of the demos in a subset (optional)

**Observation mapping.** robomimic files store many named observation arrays (``robot0_eef_pos``, ``object``, ...);
DEX needs the env's layout. ``obs_keys`` says which file keys make which part:

* a dict ``{"observation": [...], "achieved_goal": ..., "desired_goal": ...}`` for goal envs (``Dict``
  observations), each value one file key or a list of keys concatenated in order;
* a list of file keys, concatenated, for ``Box`` observations.

A file key may carry a slice, ``"object[0:3]"``, to take part of its last axis. Without ``obs_keys`` the mapping is
inferred only where it is unambiguous: the file's keys are the env's ``Dict`` keys (or exactly ``observation``,
``achieved_goal``, ``desired_goal``), or the file has a single observation key. Anything else is a
:class:`~sb3_dex.demos.DemoError` that lists the file's keys.

**Steps.** With ``next_obs`` an episode has the ``T + 1`` observations ``obs[0..T-1]`` and ``next_obs[T-1]``.
Without it the outcome of the last action is not in the file, so that action is dropped (``T - 1`` steps).
``dones`` become ``terminations`` (robomimic's meaning: no bootstrapping past them) or, with
``dones="truncations"``, truncations (for tasks that never terminate, such as the surgical tasks). The last step of
every episode is marked truncated unless it terminated: the episode ends there.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_dex.demos.dataset import DemoError, Demonstrations, Episode, space_description

ObsKeys = Mapping[str, str | Sequence[str]] | Sequence[str]

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
_KEY_PATTERN = re.compile(r"^(?P<name>[^\[\]]+?)(?:\[(?P<start>-?\d*):(?P<stop>-?\d*)\])?$")


def _import_h5py() -> Any:
    try:
        import h5py
    except ImportError as exc:
        raise ImportError("HDF5 demonstration files need the h5py package: pip install 'sb3-dex[hdf5]'") from exc
    return h5py


def load_robomimic(
    path: str | os.PathLike[str],
    obs_keys: ObsKeys | None = None,
    *,
    env: gym.Env | None = None,
    filter_key: str | None = None,
    dones: Literal["terminations", "truncations"] = "terminations",
    reward_offset: float = 0.0,
) -> Demonstrations:
    """Read a robomimic-style HDF5 file (layout and observation mapping: see the module docstring).

    :param path: the ``.hdf5`` file
    :param obs_keys: which file observation keys make the env's observation (inferred where unambiguous)
    :param env: the env the demos are for: its observation space guides the inference and checks the shapes, its
        observation dtypes are used, and its id is recorded
    :param filter_key: read only the demos listed in ``mask/<filter_key>``
    :param dones: whether the file's ``dones`` are ``"terminations"`` or ``"truncations"``
    :param reward_offset: added to every reward: robomimic's sparse rewards are 1 on success, SurRoL's (and the
        surgical tasks') are ``success - 1``, so ``-1.0`` converts the former to the latter
    :return: the demonstrations
    """
    if dones not in ("terminations", "truncations"):
        raise ValueError(f"dones must be 'terminations' or 'truncations', got {dones!r}")
    h5py = _import_h5py()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise DemoError(f"demo file not found: {path}")
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise DemoError(f"cannot read {path} as HDF5: {exc}") from exc
    with handle:
        if "data" not in handle:
            raise DemoError(f"{path} is not a robomimic-style file: no 'data' group (top-level keys {sorted(handle)})")
        data = handle["data"]
        names = _demo_names(handle, data, filter_key, path)
        first_obs = data[names[0]].get("obs")
        if first_obs is None:
            raise DemoError(f"{path}: {names[0]} has no 'obs' group (it has {sorted(data[names[0]])})")
        mapping = _mapping(obs_keys, sorted(first_obs), env.observation_space if env is not None else None, path)
        episodes = [_episode(data[name], mapping, env, dones, reward_offset, f"{path}: {name}") for name in names]
        env_args = _env_args(data)
    spec = env.spec if env is not None else None
    metadata: dict[str, Any] = {
        "env_id": spec.id if spec is not None else None,
        "produced_by": {
            "source": "robomimic HDF5",
            "file": os.path.basename(path),
            "obs_keys": mapping,
            "filter_key": filter_key,
            **({"env_args": env_args} if env_args is not None else {}),
        },
    }
    if env is not None:
        metadata["observation_space"] = space_description(env.observation_space)
        metadata["action_space"] = space_description(env.action_space)
    return Demonstrations(episodes, metadata)


# -------------------------------------------------------------------------------------------------- helpers
def _demo_names(handle: Any, data: Any, filter_key: str | None, path: str) -> list[str]:
    names = sorted((k for k in data if k.startswith("demo_")), key=lambda k: (len(k), k))
    if not names:
        raise DemoError(f"{path}: the 'data' group holds no demo_* groups (it has {sorted(data)})")
    if filter_key is None:
        return names
    masks = handle.get("mask")
    if masks is None or filter_key not in masks:
        available = sorted(masks) if masks is not None else []
        raise DemoError(f"{path}: no filter key {filter_key!r} under 'mask' (available: {available or 'none'})")
    chosen = [n.decode() if isinstance(n, bytes) else str(n) for n in masks[filter_key][()]]
    missing = sorted(set(chosen) - set(names))
    if missing:
        raise DemoError(f"{path}: mask/{filter_key} names demos that are not in 'data': {missing}")
    return chosen


def _mapping(
    obs_keys: ObsKeys | None, file_keys: list[str], space: spaces.Space | None, path: str
) -> dict[str, list[str]] | list[str]:
    """The mapping as ``{env key: [file keys]}`` (Dict observations) or ``[file keys]`` (Box observations)."""
    if obs_keys is None:
        obs_keys = _infer(file_keys, space, path)
    if isinstance(obs_keys, Mapping):
        mapping = {str(k): [v] if isinstance(v, str) else list(v) for k, v in obs_keys.items()}
        if isinstance(space, spaces.Dict) and set(mapping) != set(space.spaces):
            raise DemoError(
                f"{path}: obs_keys maps to {sorted(mapping)}, the env's observation keys are {sorted(space.spaces)}"
            )
        if space is not None and not isinstance(space, spaces.Dict):
            raise DemoError(f"{path}: obs_keys is a dict, but the env has Box observations: pass a list of file keys")
        parts = [key for keys in mapping.values() for key in keys]
    else:
        if isinstance(obs_keys, str):
            obs_keys = [obs_keys]
        mapping = list(obs_keys)  # type: ignore[assignment]
        if isinstance(space, spaces.Dict):
            raise DemoError(f"{path}: obs_keys is a list, but the env has Dict observations {sorted(space.spaces)}")
        parts = list(mapping)
    for part in parts:
        match = _KEY_PATTERN.match(part)
        if match is None:
            raise DemoError(f"{path}: cannot parse observation key {part!r} (a name, optionally with a slice: 'object[0:3]')")
        if match["name"] not in file_keys:
            raise DemoError(f"{path}: observation key {match['name']!r} is not in the file; its keys are {file_keys}")
    return mapping


def _infer(file_keys: list[str], space: spaces.Space | None, path: str) -> ObsKeys:
    if isinstance(space, spaces.Dict) and set(space.spaces) <= set(file_keys):
        return {key: key for key in space.spaces}
    if space is None and set(GOAL_KEYS) <= set(file_keys):
        return {key: key for key in GOAL_KEYS}
    if not isinstance(space, spaces.Dict) and len(file_keys) == 1:
        return file_keys
    wanted = sorted(space.spaces) if isinstance(space, spaces.Dict) else ["observation"] if space is not None else GOAL_KEYS
    raise DemoError(
        f"{path}: cannot infer which of the file's observation keys {file_keys} make the env's observation "
        f"{list(wanted)}: pass obs_keys, e.g. {{'observation': ['robot0_eef_pos', 'object'], "
        "'achieved_goal': 'object[0:3]', 'desired_goal': 'goal'}} (or a list of keys for Box observations)"
    )


def _read_part(group: Any, part: str, n_rows: int, where: str) -> np.ndarray:
    match = _KEY_PATTERN.match(part)
    assert match is not None  # checked by _mapping
    name = match["name"]
    if name not in group:
        raise DemoError(f"{where}: observation key {name!r} is missing (it has {sorted(group)})")
    arr = np.asarray(group[name][()])
    if arr.ndim == 1:
        arr = arr[:, None]
    if len(arr) != n_rows:
        raise DemoError(f"{where}: observation key {name!r} has {len(arr)} rows, the demo has {n_rows} actions")
    if match["start"] is not None or match["stop"] is not None:
        start = int(match["start"]) if match["start"] else None
        stop = int(match["stop"]) if match["stop"] else None
        arr = arr[..., start:stop]
        if arr.shape[-1] == 0:
            raise DemoError(f"{where}: the slice {part!r} is empty")
    return arr


def _observation(group: Any, parts: list[str], n_rows: int, where: str) -> np.ndarray:
    arrays = [_read_part(group, part, n_rows, where) for part in parts]
    if len(arrays) == 1:
        return arrays[0]
    flat = [a for a in arrays if a.ndim != 2]
    if flat:
        raise DemoError(f"{where}: only vector observations can be concatenated; {parts} include shape {flat[0].shape[1:]}")
    return np.concatenate(arrays, axis=1)


def _episode(
    demo: Any,
    mapping: dict[str, list[str]] | list[str],
    env: gym.Env | None,
    dones: str,
    reward_offset: float,
    where: str,
) -> Episode:
    for name in ("obs", "actions", "rewards"):
        if name not in demo:
            raise DemoError(f"{where} has no '{name}' (it has {sorted(demo)})")
    actions = np.asarray(demo["actions"][()], dtype=np.float32)
    if actions.ndim != 2:
        raise DemoError(f"{where}: actions must have shape (T, action_dim), got {actions.shape}")
    n = len(actions)
    per_step = {}
    for name in ("rewards", "dones", "is_success"):
        if name in demo:
            values = np.asarray(demo[name][()]).reshape(-1)
            if len(values) != n:
                raise DemoError(f"{where}: '{name}' has {len(values)} entries, the demo has {n} actions")
            per_step[name] = values
    has_next = "next_obs" in demo

    def observations(parts: list[str]) -> np.ndarray:
        obs = _observation(demo["obs"], parts, n, f"{where}/obs")
        if has_next:
            last = _observation(demo["next_obs"], parts, n, f"{where}/next_obs")[-1:]
            return np.concatenate([obs, last])
        return obs

    if isinstance(mapping, dict):
        obs: Any = {key: observations(parts) for key, parts in mapping.items()}
    else:
        obs = observations(mapping)
    n_steps = n if has_next else n - 1
    if n_steps < 1:
        raise DemoError(f"{where}: one action and no 'next_obs' leave no complete step")
    obs = _cast(obs, env.observation_space if env is not None else None, mapping, where)
    flags = per_step.get("dones", np.zeros(n)).astype(bool)[:n_steps]
    terminations = flags if dones == "terminations" else np.zeros(n_steps, dtype=bool)
    truncations = flags.copy() if dones == "truncations" else np.zeros(n_steps, dtype=bool)
    truncations[-1] = truncations[-1] or not terminations[-1]
    successes = per_step.get("is_success")
    return Episode(
        observations=obs,
        actions=actions[:n_steps],
        rewards=per_step["rewards"][:n_steps].astype(np.float32) + np.float32(reward_offset),
        terminations=terminations,
        truncations=truncations,
        successes=None if successes is None else successes[:n_steps],
    )


def _cast(obs: Any, space: spaces.Space | None, mapping: dict[str, list[str]] | list[str], where: str) -> Any:
    """Check the shapes against the env and use its dtypes (robomimic files often store float64)."""
    if space is None:
        return obs
    if isinstance(space, spaces.Dict):
        return {key: _cast_one(obs[key], space.spaces[key], f"'{key}' (from {mapping[key]})", where) for key in obs}  # type: ignore[index]
    return _cast_one(obs, space, f"(from {mapping})", where)


def _cast_one(arr: np.ndarray, space: spaces.Space, what: str, where: str) -> np.ndarray:
    if arr.shape[1:] != space.shape:
        raise DemoError(f"{where}: observation {what} has shape {arr.shape[1:]}, the env expects {space.shape}")
    return arr.astype(space.dtype, copy=False)


def _env_args(data: Any) -> Any:
    raw = data.attrs.get("env_args")
    if raw is None:
        return None
    if isinstance(raw, bytes):
        raw = raw.decode()
    try:
        return json.loads(raw)
    except (TypeError, ValueError):
        return str(raw)
