"""Demonstration episodes in memory and on disk.

File format (``.npz``, version 1): numeric arrays only, so loading never needs pickle.

=====================  ==========================  ============================================================
key                    dtype / shape               meaning
=====================  ==========================  ============================================================
``meta``               0-d unicode string          JSON record, see below
``episode_lengths``    int64 ``(N,)``              T_i, the number of actions of episode i
``obs.<key>``          ``(sum(T_i + 1), ...)``     observations per dict key, episode after episode (T_i + 1 each:
                                                   the reset observation, then one per step); ``obs`` for Box spaces
``actions``            float32 ``(sum T_i, A)``    actions in env units
``rewards``            float32 ``(sum T_i,)``      rewards
``terminations``       bool ``(sum T_i,)``         ``terminated`` flags
``truncations``        bool ``(sum T_i,)``         ``truncated`` flags
``successes``          float32 ``(sum T_i,)``      ``info["is_success"]`` per step (only when the env reports it)
=====================  ==========================  ============================================================

The JSON ``meta`` record holds ``format`` ("sb3_dex.demos"), ``version``, ``env_id``, ``observation_space`` and
``action_space`` descriptions (keys, shapes, dtypes; action bounds), ``n_episodes``, ``produced_by`` (how the
episodes were made, e.g. the scripted expert and seed) and ``versions`` (package versions).

SurRoL's own demo files (``obs`` and ``info`` stored as object arrays) need pickle, which can run arbitrary code:
:meth:`Demonstrations.load` reads them only with ``trusted=True``, and :meth:`Demonstrations.save` converts them to
the safe format above.
"""

from __future__ import annotations

import json
import os
import re
import struct
import warnings
import zipfile
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_dex.fileio import atomic_save

FORMAT_NAME = "sb3_dex.demos"
FORMAT_VERSION = 1

Observation = np.ndarray | dict[str, np.ndarray]


class DemoError(ValueError):
    """Demonstrations that cannot be used: malformed, corrupt, empty, or made for another env."""


class DemoFileError(DemoError):
    """A demo file that cannot be read; the subclasses say what kind of damage (one type per kind)."""


class DemoFileAccessError(DemoFileError):
    """No file at the path, a folder instead of a file, or a file this process may not read."""


class DemoFileCorruptError(DemoFileError):
    """The archive itself is damaged (truncated, overwritten, flipped bytes): collect the demos again."""


class DemoFormatError(DemoFileError):
    """A readable archive whose content is not valid demonstrations: metadata, arrays, dtypes or values."""


class UntrustedDemoFileError(DemoFileError):
    """The file needs pickle (a SurRoL-style file) and was not marked as trusted."""


class DemoEnvMismatchError(DemoError):
    """Demonstrations recorded on another env than the one they are used with."""


@dataclass
class Episode:
    """One demonstration episode.

    :param observations: ``T + 1`` observations (reset observation first): an array, or a dict of arrays for
        ``Dict`` observation spaces
    :param actions: ``(T, action_dim)`` actions in env units
    :param rewards: ``(T,)`` rewards
    :param terminations: ``(T,)`` ``terminated`` flags (all False if omitted)
    :param truncations: ``(T,)`` ``truncated`` flags (all False if omitted)
    :param successes: ``(T,)`` ``info["is_success"]`` per step, if the env reports it
    """

    observations: Observation
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    truncations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    successes: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=np.float32)
        if self.actions.ndim == 1:
            self.actions = self.actions[:, None]
        if self.actions.ndim != 2:
            raise DemoError(f"episode actions must have shape (T, action_dim), got {self.actions.shape}")
        n_steps = len(self.actions)
        if n_steps == 0:
            raise DemoError("an episode must contain at least one action")
        self.observations = _as_observations(self.observations)
        self.rewards = _per_step(self.rewards, n_steps, "rewards", np.float32)
        self.terminations = _per_step(self.terminations, n_steps, "terminations", bool, default=False)
        self.truncations = _per_step(self.truncations, n_steps, "truncations", bool, default=False)
        if self.successes is not None:
            self.successes = _per_step(self.successes, n_steps, "successes", np.float32)
        for key, obs in _items(self.observations):
            if len(obs) != n_steps + 1:
                raise DemoError(
                    f"episode has {n_steps} actions, so it needs {n_steps + 1} observations, but {_name(key)} has {len(obs)}"
                )

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def succeeded(self) -> bool:
        """Whether the env reported success at any step (SurRoL's rule for keeping a demo)."""
        return self.successes is not None and bool(np.any(self.successes > 0))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> Episode:
        """Build from a Minari-style dict (``observations``, ``actions``, ``rewards``, ``terminations``, ``truncations``,
        optional ``infos`` with ``is_success``) or from :class:`Episode` field names."""
        if "observations" not in data or "actions" not in data:
            raise DemoError(f"an episode dict needs 'observations' and 'actions', got keys {sorted(data)}")
        successes = data.get("successes")
        infos = data.get("infos")
        if successes is None and infos is not None:
            successes = _successes_from_infos(infos, len(np.asarray(data["actions"])))
        rewards = data.get("rewards")
        if rewards is None:
            if successes is None:
                raise DemoError("an episode dict needs 'rewards' (or per-step 'is_success' infos to derive sparse rewards)")
            rewards = np.asarray(successes, dtype=np.float32) - 1.0
        return cls(
            observations=data["observations"],
            actions=data["actions"],
            rewards=rewards,
            terminations=data.get("terminations", np.zeros(0, dtype=bool)),
            truncations=data.get("truncations", np.zeros(0, dtype=bool)),
            successes=successes,
        )


class Demonstrations(Sequence[Episode]):
    """An ordered collection of :class:`Episode` plus a metadata record.

    :param episodes: the episodes (Episode objects or Minari-style dicts)
    :param metadata: free-form JSON-serialisable record (``env_id``, ``produced_by``, space descriptions, ...)
    :param any_env: allow them to be used with an env other than ``metadata["env_id"]`` (see :meth:`check_spaces`)
    """

    def __init__(
        self,
        episodes: Iterable[Episode | Mapping[str, Any]],
        metadata: dict[str, Any] | None = None,
        any_env: bool = False,
    ):
        self.any_env = any_env
        self.episodes = [ep if isinstance(ep, Episode) else Episode.from_mapping(ep) for ep in episodes]
        if not self.episodes:
            raise DemoError("no demonstration episodes were given")
        self.metadata = dict(metadata or {})
        first = self.episodes[0].observations
        for i, ep in enumerate(self.episodes):
            mismatch = _layout_mismatch(first, ep.observations)
            if mismatch or ep.actions.shape[1:] != self.episodes[0].actions.shape[1:]:
                raise DemoError(f"episode {i} does not match episode 0: {mismatch or 'action dimension differs'}")
            _check_finite(ep, i)
        self.metadata.setdefault("n_episodes", len(self.episodes))

    # ---------------------------------------------------------------------------------------------- sequence
    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, index):  # type: ignore[no-untyped-def,override]
        if isinstance(index, slice):
            metadata = {**self.metadata, "n_episodes": len(self.episodes[index])}
            return Demonstrations(self.episodes[index], metadata, any_env=self.any_env)
        return self.episodes[index]

    @property
    def n_transitions(self) -> int:
        return sum(len(ep) for ep in self.episodes)

    @property
    def observation_keys(self) -> list[str] | None:
        """Dict keys of the observations, or None for array observations."""
        first = self.episodes[0].observations
        return list(first) if isinstance(first, dict) else None

    @property
    def action_dim(self) -> int:
        return int(self.episodes[0].actions.shape[1])

    # --------------------------------------------------------------------------------------------- checking
    def check_spaces(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        tolerance: float = 1e-5,
        env_id: str | None = None,
    ) -> None:
        """Raise :class:`DemoError` naming the first difference between these demos and the env's spaces.

        :param observation_space: the env's observation space
        :param action_space: the env's action space
        :param tolerance: how far actions may lie outside the action bounds
        :param env_id: the env's gymnasium id: demos recorded on another task (``metadata["env_id"]``; the same task
            in another namespace, e.g. ``SurRoL/NeedlePick-v0`` for ``NeedlePick-v0``, counts as the same) raise
            :class:`DemoEnvMismatchError` unless :attr:`any_env` is set
        """
        first = self.episodes[0].observations
        if isinstance(observation_space, spaces.Dict):
            if not isinstance(first, dict):
                raise DemoError(f"the env has Dict observations {list(observation_space.spaces)}, the demos have arrays")
            env_keys, demo_keys = set(observation_space.spaces), set(first)
            if env_keys != demo_keys:
                raise DemoError(
                    f"observation keys differ: env has {sorted(env_keys)}, demos have {sorted(demo_keys)}"
                    f" (missing {sorted(env_keys - demo_keys)}, extra {sorted(demo_keys - env_keys)})"
                )
            for key, subspace in observation_space.spaces.items():
                _check_shape(f"observation '{key}'", subspace.shape, first[key].shape[1:])
        else:
            if isinstance(first, dict):
                raise DemoError(f"the env has array observations, the demos have Dict observations {list(first)}")
            _check_shape("observation", observation_space.shape, first.shape[1:])
        if not isinstance(action_space, spaces.Box):
            raise DemoError(f"demonstrations need a Box action space, the env has {action_space}")
        _check_shape("action", action_space.shape, self.episodes[0].actions.shape[1:])
        low, high = action_space.low - tolerance, action_space.high + tolerance
        for i, ep in enumerate(self.episodes):
            outside = np.any((ep.actions < low) | (ep.actions > high), axis=1)
            if outside.any():
                t = int(np.argmax(outside))
                raise DemoError(
                    f"episode {i} step {t}: action {ep.actions[t]} lies outside the env's action bounds "
                    f"[{action_space.low}, {action_space.high}]"
                )
        recorded = self.metadata.get("action_space")
        if isinstance(recorded, Mapping) and "low" in recorded:
            for bound in ("low", "high"):
                value = recorded.get(bound)
                # a missing bound has the shape () (what np.shape(None) gives)
                shape = () if value is None else np.shape(value)
                if shape != action_space.shape:
                    raise DemoError(
                        f"the metadata's action_space.{bound} has shape {shape}, the env's "
                        f"actions have shape {action_space.shape}: the metadata does not describe these demos"
                    )
            if not (np.allclose(recorded["low"], action_space.low) and np.allclose(recorded["high"], action_space.high)):
                raise DemoError(
                    f"action bounds differ: demos were recorded with [{recorded['low']}, {recorded['high']}], "
                    f"the env has [{action_space.low.tolist()}, {action_space.high.tolist()}]"
                )
        # last: a difference of shapes or bounds names the problem more precisely than the env id
        self._check_env_id(env_id)

    def _check_env_id(self, env_id: str | None) -> None:
        recorded = self.metadata.get("env_id")
        if self.any_env or env_id is None or not isinstance(recorded, str) or _task_name(recorded) == _task_name(env_id):
            return
        raise DemoEnvMismatchError(
            f"these demonstrations were recorded on {recorded}, the env is {env_id}: use demos of {env_id} "
            f"(python -m sb3_dex.demos collect --env {env_id} ...), or, if they are meant for it, load them with "
            "Demonstrations.load(path, any_env=True) or record the new env id in the file: "
            f"python -m sb3_dex.demos convert --env-id {env_id} IN.npz OUT.npz"
        )

    # ----------------------------------------------------------------------------------------------- saving
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the pickle-free ``.npz`` format, atomically (a crash leaves the old file or the new one)."""
        arrays: dict[str, np.ndarray] = {
            "episode_lengths": np.array([len(ep) for ep in self.episodes], dtype=np.int64),
            "actions": np.concatenate([ep.actions for ep in self.episodes]).astype(np.float32),
            "rewards": np.concatenate([ep.rewards for ep in self.episodes]).astype(np.float32),
            "terminations": np.concatenate([ep.terminations for ep in self.episodes]),
            "truncations": np.concatenate([ep.truncations for ep in self.episodes]),
        }
        if all(ep.successes is not None for ep in self.episodes):
            arrays["successes"] = np.concatenate([ep.successes for ep in self.episodes])  # type: ignore[misc]
        for key, _ in _items(self.episodes[0].observations):
            arrays[_npz_obs_key(key)] = np.concatenate([_get(ep.observations, key) for ep in self.episodes])
        meta = {**self.metadata, "format": FORMAT_NAME, "version": FORMAT_VERSION, "n_episodes": len(self.episodes)}
        meta.setdefault("observation_keys", self.observation_keys)
        arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
        atomic_save(path, lambda handle: np.savez_compressed(handle, **arrays))  # type: ignore[arg-type]

    # ---------------------------------------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | os.PathLike[str], trusted: bool = False, any_env: bool = False) -> Demonstrations:
        """Read a demo file.

        Every kind of damage has its own :class:`DemoFileError` subclass: :class:`DemoFileAccessError` (missing, a
        folder, not readable), :class:`DemoFileCorruptError` (truncated or damaged archive),
        :class:`DemoFormatError` (invalid metadata, arrays, dtypes or values), :class:`UntrustedDemoFileError`
        (needs pickle).

        :param path: a file in the format above, or a SurRoL-style ``.npz`` (``obs``/``acs``/``info``)
        :param trusted: allow pickle, which SurRoL-style files need. Pickle can execute code hidden in the file:
            only set this for files whose origin you trust (and convert them once with :meth:`save`).
        :param any_env: allow the demos to be used with an env other than the one recorded in the file (see
            :meth:`check_spaces`)
        """
        path = os.fspath(path)
        arrays, pickled = _read_npz(path, allow_pickle=False)
        if "meta" in arrays or "meta" in pickled:
            demos = _as_format_error(path, lambda: cls._from_npz(arrays, pickled, path))
        elif {"obs", "acs"} <= set(arrays) | pickled:
            if not trusted:
                raise UntrustedDemoFileError(
                    f"{path} is a SurRoL-style demo file: its 'obs'/'info' entries are pickled objects, and "
                    "unpickling can execute code hidden in the file. If you trust the file, load it with "
                    "trusted=True (CLI: --trusted) and convert it once: "
                    "python -m sb3_dex.demos convert --trusted IN.npz OUT.npz"
                )
            warnings.warn(
                f"Loading {path} with pickle enabled (trusted=True): only do this for files you trust.", stacklevel=2
            )
            surrol, _ = _read_npz(path, allow_pickle=True)
            demos = _as_format_error(path, lambda: cls._from_surrol(surrol, path))
        else:
            raise DemoFormatError(
                f"{path} is not a demo file: expected 'meta' (sb3_dex) or 'obs'/'acs' (SurRoL), found "
                f"{sorted(set(arrays) | pickled)}"
            )
        demos.any_env = any_env
        return demos

    @classmethod
    def _from_npz(cls, npz: dict[str, np.ndarray], pickled: set[str], path: str) -> Demonstrations:
        if pickled:
            raise DemoFormatError(f"{path}: {sorted(pickled)} hold pickled objects, which this format never stores")
        meta = _read_meta(npz["meta"], path)
        lengths = npz["episode_lengths"]
        if lengths.dtype.kind not in "iu" or lengths.ndim != 1 or len(lengths) == 0 or np.any(lengths <= 0):
            raise DemoFormatError(f"{path}: holds no episodes (episode_lengths={lengths.tolist()})")
        lengths = lengths.astype(np.int64)
        keys = meta.get("observation_keys")
        obs_arrays = {key: npz[_npz_obs_key(key)] for key in keys} if keys else {None: npz["obs"]}
        step_arrays = {name: npz[name] for name in ("actions", "rewards", "terminations", "truncations")}
        successes = npz.get("successes")
        _check_dtypes(path, {**{_name(key): arr for key, arr in obs_arrays.items()}, **step_arrays, "successes": successes})
        recorded = meta.get("action_space") or {}
        for bound in ("low", "high"):
            if bound in recorded and np.shape(recorded[bound]) != step_arrays["actions"].shape[1:]:
                raise DemoFormatError(
                    f"{path}: action_space.{bound} in the metadata has {len(recorded[bound])} entries, the actions have "
                    f"shape {step_arrays['actions'].shape[1:]}"
                )
        n_steps, n_obs = int(lengths.sum()), int(lengths.sum() + len(lengths))
        for name, arr in step_arrays.items():
            if len(arr) != n_steps:
                raise DemoError(f"{path}: '{name}' has {len(arr)} rows, the episode lengths add up to {n_steps}")
        for key, arr in obs_arrays.items():
            if len(arr) != n_obs:
                raise DemoError(f"{path}: {_name(key)} has {len(arr)} rows, expected {n_obs}")
        step_ends, obs_ends = np.cumsum(lengths), np.cumsum(lengths + 1)
        episodes = []
        for i, length in enumerate(lengths):
            s0, o0 = step_ends[i] - length, obs_ends[i] - length - 1
            obs = {key: arr[o0 : obs_ends[i]] for key, arr in obs_arrays.items()}
            episodes.append(
                Episode(
                    observations=obs[None] if keys is None else obs,  # type: ignore[arg-type]
                    actions=step_arrays["actions"][s0 : step_ends[i]],
                    rewards=step_arrays["rewards"][s0 : step_ends[i]],
                    terminations=step_arrays["terminations"][s0 : step_ends[i]],
                    truncations=step_arrays["truncations"][s0 : step_ends[i]],
                    successes=None if successes is None else successes[s0 : step_ends[i]],
                )
            )
        return cls(episodes, meta)

    @classmethod
    def _from_surrol(cls, npz: dict[str, np.ndarray], path: str) -> Demonstrations:
        obs, actions = npz["obs"], npz["acs"]
        infos = npz.get("info")
        if len(obs) == 0:
            raise DemoError(f"{path}: holds no episodes")
        episodes = []
        for i in range(len(actions)):
            steps = list(obs[i])
            observations: Observation
            if isinstance(steps[0], dict):
                observations = {key: np.stack([np.asarray(o[key]) for o in steps]) for key in steps[0]}
            else:
                observations = np.stack([np.asarray(o) for o in steps])
            n = len(actions[i])
            successes = _successes_from_infos(infos[i], n) if infos is not None else None
            rewards = successes - 1.0 if successes is not None else np.zeros(n, dtype=np.float32)
            truncations = np.zeros(n, dtype=bool)
            truncations[-1] = True
            episodes.append(Episode(observations, actions[i], rewards, truncations=truncations, successes=successes))
        name = os.path.basename(path)
        # SurRoL names its files data_<env id>_random_<n>.npz; older ones leave out the version
        task = name[len("data_") :].split("_random_")[0]
        env_id = (task if re.search(r"-v\d+$", task) else f"{task}-v0") if name.startswith("data_") else None

        return cls(episodes, {"env_id": env_id, "produced_by": {"source": "SurRoL demo file", "file": name}})

    def describe(self) -> str:
        """A short human-readable summary."""
        lengths = [len(ep) for ep in self.episodes]
        keys = self.observation_keys
        shapes = {k: list(_get(self.episodes[0].observations, k).shape[1:]) for k in keys} if keys else None
        success = [ep.succeeded for ep in self.episodes if ep.successes is not None]
        parts = [
            f"{len(self.episodes)} episodes, {self.n_transitions} transitions (T {min(lengths)}..{max(lengths)})",
            f"env {self.metadata.get('env_id')}",
            f"observations {shapes if keys else list(np.asarray(self.episodes[0].observations).shape[1:])}",
            f"actions {self.action_dim}",
        ]
        if success:
            parts.append(f"successful {sum(success)}/{len(success)}")
        return ", ".join(parts)


def as_demonstrations(demos: Demonstrations | str | os.PathLike[str] | Iterable[Any], trusted: bool = False) -> Demonstrations:
    """Accept a :class:`Demonstrations`, a file path, or an iterable of episodes (Episode or Minari-style dicts).

    Paths of other formats: ``"minari:<dataset id or folder>"`` reads a local Minari dataset
    (:func:`sb3_dex.demos.minari.from_minari`), a ``.hdf5``/``.h5`` file is read as robomimic-style HDF5 with the
    observation keys inferred (:func:`sb3_dex.demos.hdf5.load_robomimic`).
    """
    if isinstance(demos, Demonstrations):
        return demos
    if isinstance(demos, str) and demos.startswith("minari:"):
        from sb3_dex.demos.minari import from_minari

        return from_minari(demos[len("minari:") :])
    if isinstance(demos, (str, os.PathLike)) and os.fspath(demos).lower().endswith((".hdf5", ".h5")):
        from sb3_dex.demos.hdf5 import load_robomimic

        return load_robomimic(demos)
    if isinstance(demos, (str, os.PathLike)):
        return Demonstrations.load(demos, trusted=trusted)
    return Demonstrations(list(demos))  # type: ignore[arg-type]


def space_description(space: spaces.Space) -> dict[str, Any]:
    """A JSON-serialisable description of a Box or Dict-of-Box space (keys, shapes, dtypes; finite bounds)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: space_description(sub) for key, sub in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        desc: dict[str, Any] = {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype)}
        if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
            desc.update(low=space.low.tolist(), high=space.high.tolist())
        return desc
    return {"type": type(space).__name__}


# -------------------------------------------------------------------------------------------------- helpers
def _as_observations(obs: Any) -> Observation:
    if isinstance(obs, Mapping):
        return {str(key): np.asarray(value) for key, value in obs.items()}
    if isinstance(obs, (list, tuple)) and obs and isinstance(obs[0], Mapping):
        return {str(key): np.stack([np.asarray(o[key]) for o in obs]) for key in obs[0]}
    return np.asarray(obs)


def _items(obs: Observation) -> list[tuple[str | None, np.ndarray]]:
    return list(obs.items()) if isinstance(obs, dict) else [(None, obs)]  # type: ignore[list-item]


def _get(obs: Observation, key: str | None) -> np.ndarray:
    return obs if key is None else obs[key]  # type: ignore[index,return-value]


def _name(key: str | None) -> str:
    return "observation" if key is None else f"observation '{key}'"


def _npz_obs_key(key: str | None) -> str:
    return "obs" if key is None else f"obs.{key}"


def _per_step(values: Any, n_steps: int, name: str, dtype: Any, default: Any = None) -> np.ndarray:
    raw = np.asarray(values).reshape(-1)
    # casting to bool would turn NaN (or any other number) into a silent True
    if dtype is bool and raw.dtype.kind != "b" and not np.all(np.isin(raw, (0, 1))):
        bad = raw[~np.isin(raw, (0, 1))][0]
        raise DemoError(f"{name} must be flags (True/False or 0/1), got {bad!r}")
    arr = np.asarray(values, dtype=dtype).reshape(-1)
    if arr.size == 0 and default is not None:
        return np.full(n_steps, default, dtype=dtype)
    if len(arr) != n_steps:
        raise DemoError(f"episode has {n_steps} actions but {len(arr)} {name}")
    return arr


def _successes_from_infos(infos: Any, n_steps: int) -> np.ndarray | None:
    if isinstance(infos, Mapping):
        values = infos.get("is_success")
        return None if values is None else _per_step(values, n_steps, "is_success infos", np.float32)
    infos = list(infos)
    if len(infos) < n_steps or not all(isinstance(info, Mapping) and "is_success" in info for info in infos[:n_steps]):
        return None
    # SurRoL stores one info per step; Minari may prepend the reset info, so take the last n_steps
    return np.array([float(info["is_success"]) for info in infos[-n_steps:]], dtype=np.float32)


def _layout_mismatch(reference: Observation, other: Observation) -> str | None:
    if isinstance(reference, dict) != isinstance(other, dict):
        return "one has dict observations, the other arrays"
    ref_items, other_items = dict(_items(reference)), dict(_items(other))
    if set(ref_items) != set(other_items):
        return f"observation keys {sorted(map(str, other_items))} differ from {sorted(map(str, ref_items))}"
    for key, arr in ref_items.items():
        if other_items[key].shape[1:] != arr.shape[1:]:
            return f"{_name(key)} shape {other_items[key].shape[1:]} differs from {arr.shape[1:]}"
    return None


def _check_finite(ep: Episode, index: int) -> None:
    for key, arr in _items(ep.observations):
        if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
            t = int(np.argwhere(~np.isfinite(arr))[0, 0])
            raise DemoError(f"episode {index}: {_name(key)} at step {t} holds NaN or infinity")
    per_step = [("actions", ep.actions), ("rewards", ep.rewards)]
    if ep.successes is not None:
        per_step.append(("successes", ep.successes))
    for name, arr in per_step:
        if not np.all(np.isfinite(arr)):
            t = int(np.argwhere(~np.isfinite(arr))[0, 0])
            raise DemoError(f"episode {index}: {name} at step {t} hold NaN or infinity")


def _task_name(env_id: str) -> str:
    """The id without its namespace: ``SurRoL/NeedlePick-v0`` and ``NeedlePick-v0`` are one task."""
    return env_id.rpartition("/")[2]


def _read_npz(path: str, allow_pickle: bool) -> tuple[dict[str, np.ndarray], set[str]]:
    """Every array of an ``.npz`` file, read now (NumPy reads lazily, so damage would surface later, anywhere), and
    the names of the entries that need pickle when ``allow_pickle`` is False."""
    if os.path.isdir(path):
        raise DemoFileAccessError(f"{path} is a folder, not a demo file: pass the .npz file inside it")
    if not os.path.exists(path):
        raise DemoFileAccessError(f"demo file not found: {path}")
    try:
        with open(path, "rb"):
            pass
    except OSError as exc:
        raise DemoFileAccessError(
            f"cannot open demo file {path} ({exc.strerror or exc}): check its permissions and that it is a regular file"
        ) from exc
    arrays: dict[str, np.ndarray] = {}
    pickled: set[str] = set()
    try:
        loaded = np.load(path, allow_pickle=allow_pickle)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise DemoFormatError(f"{path} holds a single array, not a demo archive (.npz of named arrays)")
        with loaded as npz:
            for key in npz.files:
                try:
                    arrays[key] = npz[key]
                except ValueError as exc:
                    if "allow_pickle" not in str(exc):
                        raise
                    pickled.add(key)
    except DemoFileError:
        raise
    except (
        zipfile.BadZipFile,
        zlib.error,
        struct.error,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        TypeError,
        IndexError,
        OverflowError,
        # zipfile's answers to damaged flags: "compression method not supported", "file is encrypted"
        NotImplementedError,
        RuntimeError,
    ) as exc:
        raise DemoFileCorruptError(
            f"cannot read demo file {path}: it is truncated or corrupt ({type(exc).__name__}: {exc}); collect the "
            "demos again (python -m sb3_dex.demos collect ...) or restore the file from a copy"
        ) from exc
    return arrays, pickled


def _as_format_error(path: str, build: Any) -> Any:
    """``build()``, with any complaint about the file's content raised as :class:`DemoFormatError` that says what to
    do about it."""
    try:
        return build()
    except (DemoError, KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        detail = f"missing array {exc}" if isinstance(exc, KeyError) else str(exc).removeprefix(f"{path}: ")
        raise DemoFormatError(
            f"{path} does not hold valid demonstrations: {detail}. Collect them again (python -m sb3_dex.demos "
            "collect ...) or convert the original file (python -m sb3_dex.demos convert)"
        ) from exc


def _read_meta(array: np.ndarray, path: str) -> dict[str, Any]:
    """The ``meta`` record, checked to be what :meth:`Demonstrations.save` writes."""
    if array.ndim != 0 or array.dtype.kind != "U":
        raise DemoFormatError(f"{path}: 'meta' must be a JSON string, got a {array.dtype} array of shape {array.shape}")
    try:
        meta = json.loads(str(array))
    except ValueError as exc:
        raise DemoFormatError(f"{path}: 'meta' is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise DemoFormatError(f"{path}: 'meta' must be a JSON object, got {type(meta).__name__} {meta!r:.80}")
    if meta.get("format") != FORMAT_NAME:
        raise DemoFormatError(f"{path}: unknown format {meta.get('format')!r}")
    version = meta.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise DemoFormatError(f"{path}: 'version' must be an integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise DemoFormatError(f"{path}: format version {version} is newer than this sb3_dex supports ({FORMAT_VERSION})")
    keys = meta.get("observation_keys")
    if keys is not None and not (isinstance(keys, list) and keys and all(isinstance(key, str) for key in keys)):
        raise DemoFormatError(f"{path}: 'observation_keys' must be null or a list of names, got {keys!r:.80}")
    env_id = meta.get("env_id")
    if env_id is not None and not isinstance(env_id, str):
        raise DemoFormatError(f"{path}: 'env_id' must be a string or null, got {env_id!r:.80}")
    action_space = meta.get("action_space")
    if action_space is not None and not isinstance(action_space, dict):
        raise DemoFormatError(f"{path}: 'action_space' must be a JSON object, got {action_space!r:.80}")
    for bound in ("low", "high"):
        values = (action_space or {}).get(bound)
        if values is not None and not _finite_numbers(values):
            raise DemoFormatError(f"{path}: action_space.{bound} must be a list of finite numbers, got {values!r:.80}")
    return meta


def _finite_numbers(values: Any) -> bool:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return array.ndim == 1 and bool(np.all(np.isfinite(array)))


def _check_dtypes(path: str, arrays: Mapping[str, np.ndarray | None]) -> None:
    """Numbers where numbers belong, and 0/1 flags (what :meth:`Demonstrations.save` writes)."""
    for name, arr in arrays.items():
        if arr is None:
            continue
        if arr.dtype.kind not in "biuf":
            raise DemoFormatError(f"{path}: {name} must hold numbers, got dtype {arr.dtype}")
        if name in ("terminations", "truncations") and arr.dtype.kind != "b":
            raise DemoFormatError(f"{path}: '{name}' must be a bool array, got dtype {arr.dtype}")


def _check_shape(what: str, expected: tuple[int, ...] | None, got: tuple[int, ...]) -> None:

    if tuple(expected or ()) != tuple(got):
        raise DemoError(f"{what} shape differs: env expects {tuple(expected or ())}, demos have {tuple(got)}")
