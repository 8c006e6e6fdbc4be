"""Minari datasets as demonstrations, and demonstrations as Minari datasets (``pip install 'sb3-dex[minari]'``).

Minari is the gymnasium ecosystem's format for offline data. :func:`from_minari` reads a local dataset (by id from
``$MINARI_DATASETS_PATH``, default ``~/.minari/datasets``, or by folder) into :class:`Demonstrations`;
:func:`to_minari` writes any :class:`Demonstrations` as a Minari dataset with the env spec recorded, so that others
can load it with ``minari.load_dataset`` and recover the env. Nothing is ever downloaded.

Layouts map one to one: Minari's ``observations`` (``T + 1`` entries, a dict of arrays for goal envs), ``actions``,
``rewards``, ``terminations`` and ``truncations`` are the :class:`Episode` fields. Minari's ``infos`` hold one entry
per observation (the reset info first); the per-step ``info["is_success"]`` flags are its last ``T`` entries. The
sb3_dex metadata record travels in the dataset's metadata (key ``sb3_dex_metadata``), so ours -> Minari -> ours is
exact, observation key order included.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_dex.demos.dataset import DemoError, Demonstrations, Episode, space_description

if TYPE_CHECKING:
    from minari import MinariDataset

#: ``DEX(..., demonstrations="minari:<dataset id or folder>")`` reads a Minari dataset
MINARI_PREFIX = "minari:"
#: key of the sb3_dex metadata record (a JSON string) in a Minari dataset's metadata
METADATA_KEY = "sb3_dex_metadata"


def _import_minari() -> Any:
    try:
        import minari
    except ImportError as exc:
        raise ImportError("Minari datasets need the minari package: pip install 'sb3-dex[minari]'") from exc
    return minari


def open_minari_dataset(dataset: str | os.PathLike[str] | MinariDataset) -> MinariDataset:
    """Open a local Minari dataset.

    :param dataset: a dataset id (looked up under ``$MINARI_DATASETS_PATH``), a dataset folder (the one holding
        ``data/``, or ``data/`` itself), or an open ``MinariDataset``
    :return: the dataset
    """
    minari = _import_minari()
    if isinstance(dataset, minari.MinariDataset):
        return dataset
    path = Path(os.fspath(dataset)).expanduser()
    for data_dir in (path / "data", path):
        if (data_dir / "metadata.json").is_file():
            return minari.MinariDataset(data_dir)
    try:
        return minari.load_dataset(os.fspath(dataset), download=False)
    except (FileNotFoundError, ValueError) as exc:
        local = sorted(minari.list_local_datasets())
        raise DemoError(
            f"no local Minari dataset {os.fspath(dataset)!r} (neither a dataset folder nor an id under "
            f"{os.environ.get('MINARI_DATASETS_PATH', '~/.minari/datasets')}); local datasets: {local or 'none'}"
        ) from exc


def from_minari(
    dataset: str | os.PathLike[str] | MinariDataset, episode_indices: Sequence[int] | None = None
) -> Demonstrations:
    """Read a local Minari dataset as demonstrations.

    Observations must be a ``Box`` or a ``Dict`` of ``Box`` (goal envs: ``observation``, ``achieved_goal``,
    ``desired_goal``), actions a ``Box``. ``infos["is_success"]``, where the dataset has it, gives the per-step
    success flags.

    :param dataset: a dataset id, a dataset folder or an open ``MinariDataset`` (see :func:`open_minari_dataset`)
    :param episode_indices: read only these episodes (default: all)
    :return: the demonstrations; their metadata is the sb3_dex record if the dataset was written by
        :func:`to_minari`, else one built from the dataset's env spec and spaces
    """
    data = open_minari_dataset(dataset)
    if not isinstance(data.action_space, spaces.Box):
        raise DemoError(f"Minari dataset {data.id}: demonstrations need a Box action space, it has {data.action_space}")
    _check_observation_space(data.observation_space, data.id)
    raw = data.storage.metadata.get(METADATA_KEY)
    metadata = json.loads(raw) if isinstance(raw, str) else _metadata_from(data)
    key_order = metadata.get("observation_keys")
    episodes = [_episode(ep, key_order, data.id) for ep in data.iterate_episodes(episode_indices)]
    if not episodes:
        raise DemoError(f"Minari dataset {data.id} holds no episodes")
    if episode_indices is not None:
        metadata = {**metadata, "n_episodes": len(episodes)}
    return Demonstrations(episodes, metadata)


def to_minari(
    demos: Demonstrations,
    dataset_id: str,
    env: gym.Env | str | None = None,
    *,
    algorithm_name: str | None = None,
    description: str | None = None,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
    data_format: str | None = None,
) -> MinariDataset:
    """Write demonstrations as a local Minari dataset (under ``$MINARI_DATASETS_PATH``).

    The env spec is recorded so that ``dataset.recover_environment()`` works: from ``env`` if given, else from the
    demos' ``env_id`` and ``env_kwargs`` metadata (the env is made once to read its spec and spaces). Demos without
    an env id are written with spaces built from their arrays and no env spec.

    :param demos: the demonstrations
    :param dataset_id: Minari id, ``[namespace/]name-v<version>``; it must not exist yet
    :param env: the env (or gymnasium id) the demos were recorded on (default: from the metadata)
    :param algorithm_name: recorded in the dataset (default: how the demos were produced, e.g. "scripted expert")
    :param description: recorded in the dataset (default: a summary of the demos)
    :param author: recorded in the dataset
    :param author_email: recorded in the dataset
    :param code_permalink: recorded in the dataset
    :param data_format: Minari storage format, ``"hdf5"`` (default) or ``"arrow"`` (needs pyarrow)
    :return: the new dataset
    """
    minari = _import_minari()
    from minari.data_collector import EpisodeBuffer

    made_env = None
    if env is None and demos.metadata.get("env_id"):
        env = str(demos.metadata["env_id"])
    if isinstance(env, str):
        try:
            made_env = env = gym.make(env, **demos.metadata.get("env_kwargs", {}))
        except gym.error.Error as exc:
            raise DemoError(
                f"cannot make env {env!r} to record its spec in the Minari dataset ({exc}): import the module that "
                "registers it, or pass env="
            ) from exc
    try:
        if env is not None:
            demos.check_spaces(env.observation_space, env.action_space)
        observation_space, action_space = (env.observation_space, env.action_space) if env is not None else _spaces_of(demos)
        buffers = [_buffer(EpisodeBuffer, i, ep) for i, ep in enumerate(demos)]
        dataset = minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            eval_env=env,
            observation_space=observation_space,
            action_space=action_space,
            algorithm_name=algorithm_name or str(demos.metadata.get("produced_by", {}).get("source", "sb3_dex")),
            description=description or f"sb3_dex demonstrations: {demos.describe()}",
            author=author,
            author_email=author_email,
            code_permalink=code_permalink,
            data_format=data_format,
            jpeg_encoding=False,
        )
    finally:
        if made_env is not None:
            made_env.close()
    record = {**demos.metadata, "n_episodes": len(demos)}
    record.setdefault("observation_keys", demos.observation_keys)
    dataset.storage.update_metadata({METADATA_KEY: json.dumps(record, sort_keys=True)})
    return dataset


# -------------------------------------------------------------------------------------------------- helpers
def _check_observation_space(space: spaces.Space, dataset_id: str) -> None:
    subspaces = space.spaces.items() if isinstance(space, spaces.Dict) else [("", space)]
    for key, sub in subspaces:
        if not isinstance(sub, spaces.Box):
            where = f"observation '{key}'" if key else "the observation"
            raise DemoError(
                f"Minari dataset {dataset_id}: {where} is a {type(sub).__name__} space; demonstrations need Box "
                "observations or a Dict of Box (nested and Tuple spaces are not supported)"
            )


def _episode(ep: Any, key_order: Sequence[str] | None, dataset_id: str) -> Episode:
    n_steps = len(ep.rewards)
    observations = ep.observations
    if isinstance(observations, dict):
        order = list(key_order) if key_order and set(key_order) == set(observations) else list(observations)
        observations = {key: np.asarray(observations[key]) for key in order}
    successes = None
    if "is_success" in ep.infos:
        flags = np.asarray(ep.infos["is_success"], dtype=np.float32).reshape(-1)
        if len(flags) not in (n_steps, n_steps + 1):
            raise DemoError(
                f"Minari dataset {dataset_id} episode {ep.id}: infos['is_success'] has {len(flags)} entries for "
                f"{n_steps} steps (expected {n_steps + 1}: the reset info, then one per step)"
            )
        successes = flags[-n_steps:]
    try:
        return Episode(
            observations=observations,
            actions=np.asarray(ep.actions),
            rewards=np.asarray(ep.rewards),
            terminations=np.asarray(ep.terminations),
            truncations=np.asarray(ep.truncations),
            successes=successes,
        )
    except DemoError as exc:
        raise DemoError(f"Minari dataset {dataset_id} episode {ep.id}: {exc}") from exc


def _metadata_from(data: MinariDataset) -> dict[str, Any]:
    spec = data.env_spec
    return {
        "env_id": spec.id if spec is not None else None,
        "env_kwargs": json.loads(json.dumps(spec.kwargs, default=repr)) if spec is not None else {},
        "observation_space": space_description(data.observation_space),
        "action_space": space_description(data.action_space),
        "produced_by": {"source": "Minari dataset", "dataset_id": data.id},
    }


def _spaces_of(demos: Demonstrations) -> tuple[spaces.Space, spaces.Box]:
    def box(arr: np.ndarray) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=arr.shape[1:], dtype=arr.dtype)  # type: ignore[arg-type]

    first = demos[0].observations
    observation_space = spaces.Dict({k: box(v) for k, v in first.items()}) if isinstance(first, dict) else box(first)
    recorded = demos.metadata.get("action_space") or {}
    if "low" in recorded:
        low, high = np.asarray(recorded["low"], np.float32), np.asarray(recorded["high"], np.float32)
        return observation_space, spaces.Box(low, high, dtype=np.float32)
    return observation_space, spaces.Box(-np.inf, np.inf, shape=(demos.action_dim,), dtype=np.float32)


def _buffer(buffer_cls: Any, index: int, ep: Episode) -> Any:
    infos = {}
    if ep.successes is not None:
        # Minari stores the reset info too; sb3_dex files do not record it, and no task starts solved
        infos["is_success"] = np.concatenate([[0.0], ep.successes]).astype(np.float32)
    return buffer_cls(
        id=index,
        observations=ep.observations,
        actions=ep.actions,
        rewards=ep.rewards,
        terminations=ep.terminations,
        truncations=ep.truncations,
        infos=infos,
    )
