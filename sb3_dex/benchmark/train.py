"""Running one benchmark cell: train, evaluate on a separate env every ``eval_every`` steps, write the result.

Evaluation follows the paper: deterministic actions, ``eval_episodes`` episodes of a separate env, the score of
an episode is ``info["is_success"]`` at its last step (tasks that report no success flag, i.e. ActiveTrack, are
scored by their mean per-step reward). A cell checkpoints its model and replay buffer at every evaluation, so a
killed cell resumes from its last evaluation instead of starting over.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import pickle
import platform
import shutil
import socket
import subprocess
import time
import warnings
import zipfile
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_dex.baselines.presets import preset
from sb3_dex.benchmark.cells import Cell, result_path
from sb3_dex.common.ddpg_family import DDPGFamily
from sb3_dex.fileio import atomic_save, atomic_write_json
from sb3_dex.lockstep import Lockstep

logger = logging.getLogger("sb3_dex.benchmark")
#: what reading a damaged checkpoint raises (json, zipfile, pickle and torch's readers)
CHECKPOINT_DAMAGE = (
    OSError,
    ValueError,
    KeyError,
    TypeError,
    EOFError,
    zipfile.BadZipFile,
    pickle.UnpicklingError,
    RuntimeError,
)


def evaluate(model: Any, env: gym.Env, episodes: int, seed: int) -> float:
    """Mean last-step success over ``episodes`` deterministic episodes (mean per-step reward if no success flag)."""
    scores = []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        rewards = []
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(float(reward))
            done = terminated or truncated
        scores.append(float(info["is_success"]) if "is_success" in info else float(np.mean(rewards)))
    return float(np.mean(scores))


class _Evaluation(BaseCallback):
    """Evaluate (and checkpoint) every ``every`` env steps."""

    def __init__(self, cell: Cell, eval_env: gym.Env, curve: list[list[float]], checkpoint: Any):
        super().__init__()
        self.cell, self.eval_env, self.curve, self.checkpoint = cell, eval_env, curve, checkpoint
        self.next_eval = (curve[-1][0] if curve else 0) + cell.eval_every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.curve.append(
                [self.num_timesteps, evaluate(self.model, self.eval_env, self.cell.eval_episodes, _eval_seed(self.cell))]
            )
            self.next_eval += self.cell.eval_every
            self.checkpoint(self.model, self.curve)
        return True


def _eval_seed(cell: Cell) -> int:
    return 1_000_000 + 1000 * cell.seed


def build_model(cell: Cell, env: gym.Env, demo_cache: Path | None) -> BaseAlgorithm:
    """The cell's untrained model: its method's preset with the cell's overrides, demos and buffer size.

    :param cell: the cell
    :param env: its training env
    :param demo_cache: folder of the demonstration cache (None: the default cache)
    """
    cls, kwargs = preset(cell.algo, **dict(cell.overrides))
    accepted = inspect.signature(cls.__init__).parameters
    if "n_demos" in accepted:
        kwargs.setdefault("n_demos", cell.n_demos)
        kwargs.setdefault("demo_seed", cell.seed)
        if demo_cache is not None:
            kwargs.setdefault("demo_cache_dir", str(demo_cache))
    if "buffer_size" in accepted:
        kwargs.setdefault("buffer_size", max(cell.steps, 1000))
    policy = kwargs.pop("policy", "MultiInputPolicy" if isinstance(env.observation_space, gym.spaces.Dict) else "MlpPolicy")
    return cls(policy, env, seed=cell.seed, verbose=0, device="cpu", **kwargs)


def run_cell(cell: Cell, results: Path, demo_cache: Path | None = None) -> dict[str, Any]:
    """Train and evaluate ``cell``; write ``<results>/<cell>.json`` atomically and return the record."""
    started = time.time()
    # read now: the checkout may move to another commit while the cell trains on the code it has imported
    revisions = [git_revision()]
    partial = results / "partial" / cell.name
    progress_file = partial / "progress.json"
    env, eval_env = gym.make(cell.task), gym.make(cell.task)
    curve: list[list[float]] = []
    elapsed_before = 0.0
    try:
        model = build_model(cell, env, demo_cache)
        if progress_file.exists() and (partial / "model.zip").exists():
            try:
                model, curve, elapsed_before, earlier = _resume(model, partial, env)
                revisions = _parts_revisions(earlier, revisions[0])
            except CHECKPOINT_DAMAGE as exc:
                # a checkpoint that cannot be read would fail the cell on every run: start it over instead
                logger.warning("%s: the checkpoint in %s is damaged (%s); starting the cell over.", cell.name, partial, exc)
                shutil.rmtree(partial, ignore_errors=True)

        def checkpoint(trained: BaseAlgorithm, points: list[list[float]]) -> None:
            _save_checkpoint(trained, partial)
            progress = {"curve": points, "wall_time_s": elapsed_before + time.time() - started, "git_revisions": revisions}
            atomic_write_json(progress_file, progress)

        remaining = cell.steps - (int(curve[-1][0]) if curve else 0)
        if remaining > 0:
            model.learn(remaining, callback=_Evaluation(cell, eval_env, curve, checkpoint), reset_num_timesteps=not curve)
        if not curve or curve[-1][0] < cell.steps:
            curve.append([cell.steps, evaluate(model, eval_env, cell.eval_episodes, _eval_seed(cell))])
    finally:
        env.close()
        eval_env.close()
    record = _record(cell, curve, elapsed_before + time.time() - started, revisions)
    atomic_write_json(result_path(results, cell), record)
    shutil.rmtree(partial, ignore_errors=True)
    return record


def _record(
    cell: Cell, curve: list[list[float]], wall_time_s: float, revisions: list[str | None], **extra: Any
) -> dict[str, Any]:
    """A cell's result record; ``revisions``: the commit each part of the run (one per resume) started from, the
    last one being ``git_revision`` and the others ``earlier_revisions``."""
    earlier = {"earlier_revisions": revisions[:-1]} if len(revisions) > 1 else {}
    return {
        "cell": cell.to_dict(),
        "score": curve[-1][1],
        "curve": curve,
        "wall_time_s": round(wall_time_s, 1),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "host": {
            "name": socket.gethostname(),
            "platform": platform.platform(),
            "cpus": _cpus(),
            "torch_threads": th.get_num_threads(),
        },
        "git_revision": revisions[-1],
        **earlier,
        "versions": package_versions(),
        **extra,
    }


def run_group(cells: Sequence[Cell], results: Path, demo_cache: Path | None = None) -> list[dict[str, Any]]:
    """Train ``cells`` (one method, task and settings; different seeds) as one :class:`~sb3_dex.lockstep.Lockstep`
    group; write each cell's result file (the format of :func:`run_cell`'s, plus a ``lockstep`` entry naming the
    group) and return the records.

    The group checkpoints every run when all of them have been evaluated at a step, into a new folder that
    ``progress.json`` then points to, so a killed group resumes from its last complete checkpoint.
    """
    started = time.time()
    revisions = [git_revision()]
    partial = results / "partial" / group_name(cells)
    envs = [gym.make(cell.task) for cell in cells]
    eval_envs = [gym.make(cell.task) for cell in cells]
    curves: list[list[list[float]]] = [[] for _ in cells]
    elapsed_before = 0.0
    try:
        # the runner groups only methods that lockstep groups take (runner.lockstep_jobs)
        group = Lockstep.build(
            lambda index, seed: cast(DDPGFamily, build_model(cells[index], envs[index], demo_cache)), [c.seed for c in cells]
        )
        if (partial / "progress.json").exists():
            try:
                curves, elapsed_before, models, earlier = _resume_group(cells, group.models, partial, envs)
                revisions = _parts_revisions(earlier, revisions[0])
                group = Lockstep(models, vectorize=group.vectorize, streams=group.streams)
            except CHECKPOINT_DAMAGE as exc:
                logger.warning(
                    "%s: the checkpoint in %s is damaged (%s); starting the group over.", cells[0].name, partial, exc
                )
                shutil.rmtree(partial, ignore_errors=True)
                curves = [[] for _ in cells]

        def checkpoint(trained: BaseAlgorithm, points: list[list[float]]) -> None:
            step = int(points[-1][0])
            if any(not curve or int(curve[-1][0]) != step for curve in curves):
                return  # the other runs are evaluated at this step later in the same iteration
            folder = partial / f"step{step}"
            for cell, model in zip(cells, group.models, strict=True):
                _save_checkpoint(model, folder / cell.name)
            progress = {
                "step": step,
                "curves": curves,
                "wall_time_s": elapsed_before + time.time() - started,
                "git_revisions": revisions,
            }
            atomic_write_json(partial / "progress.json", progress)
            for old in partial.glob("step*"):
                if old != folder:
                    shutil.rmtree(old, ignore_errors=True)

        done = int(curves[0][-1][0]) if curves[0] else 0
        if cells[0].steps > done:
            callbacks = [
                _Evaluation(cell, eval_env, curve, checkpoint)
                for cell, eval_env, curve in zip(cells, eval_envs, curves, strict=True)
            ]
            group.learn(cells[0].steps - done, callbacks=callbacks, reset_num_timesteps=done == 0)
        for cell, model, eval_env, curve in zip(cells, group.models, eval_envs, curves, strict=True):
            if not curve or curve[-1][0] < cell.steps:
                curve.append([cell.steps, evaluate(model, eval_env, cell.eval_episodes, _eval_seed(cell))])
    finally:
        for env in (*envs, *eval_envs):
            env.close()
    origin = {"group": [cell.name for cell in cells], "vectorized": group.vectorize}
    records = [
        _record(cell, curve, elapsed_before + time.time() - started, revisions, lockstep=origin)
        for cell, curve in zip(cells, curves, strict=True)
    ]
    for cell, record in zip(cells, records, strict=True):
        atomic_write_json(result_path(results, cell), record)
    shutil.rmtree(partial, ignore_errors=True)
    return records


def group_name(cells: Sequence[Cell]) -> str:
    """The name of a lockstep group's checkpoint folder (the same cells give the same name)."""
    digest = hashlib.sha256("\n".join(cell.name for cell in cells).encode()).hexdigest()[:8]
    return f"lockstep__{cells[0].recorded_algo}__{cells[0].task}__{len(cells)}runs__{digest}"


def _resume_group(
    cells: Sequence[Cell], fresh: Sequence[BaseAlgorithm], partial: Path, envs: Sequence[gym.Env]
) -> tuple[list[list[list[float]]], float, list[Any], list[str | None]]:
    """The curves, wall time, models and revisions of a group's last complete checkpoint."""
    progress = json.loads((partial / "progress.json").read_text())
    curves = progress["curves"]
    if not (isinstance(curves, list) and len(curves) == len(cells) and all(curve for curve in curves)):
        raise ValueError(f"progress.json holds no learning curve per run: {progress!r:.80}")
    folder = partial / f"step{int(progress['step'])}"
    models = [_load_checkpoint(model, folder / cell.name, env) for cell, model, env in zip(cells, fresh, envs, strict=True)]
    return curves, float(progress["wall_time_s"]), models, _checkpoint_revisions(progress)


def _resume(
    model: BaseAlgorithm, partial: Path, env: gym.Env
) -> tuple[BaseAlgorithm, list[list[float]], float, list[str | None]]:
    """The model, learning curve, wall time and revisions of the cell's last checkpoint."""
    progress = json.loads((partial / "progress.json").read_text())
    if not (isinstance(progress, dict) and isinstance(progress.get("curve"), list) and progress["curve"]):
        raise ValueError(f"progress.json holds no learning curve: {progress!r:.80}")
    model = _load_checkpoint(model, partial, env)
    return model, progress["curve"], float(progress["wall_time_s"]), _checkpoint_revisions(progress)


def _checkpoint_revisions(progress: dict[str, Any]) -> list[str | None]:
    """The revisions of the parts that wrote a checkpoint (``[None]``: a checkpoint that does not say)."""
    revisions = progress.get("git_revisions")
    return list(revisions) if isinstance(revisions, list) and revisions else [None]


def _parts_revisions(earlier: list[str | None], revision: str | None) -> list[str | None]:
    """The revisions of a resumed run's parts: the earlier ones, then this part's unless it is the same as the last."""
    return earlier if earlier[-1] == revision else [*earlier, revision]


def _save_checkpoint(model: BaseAlgorithm, folder: Path) -> None:
    atomic_save(folder / "model.zip", model.save)
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        atomic_save(folder / "replay_buffer.pkl", model.save_replay_buffer)


def _load_checkpoint(model: BaseAlgorithm, folder: Path, env: gym.Env) -> BaseAlgorithm:
    """The model saved in ``folder`` by :func:`_save_checkpoint` (a fresh ``model`` gives its class), on ``env``."""
    loaded = type(model).load(folder / "model.zip", env=env, device="cpu")
    if isinstance(loaded, OffPolicyAlgorithm) and (folder / "replay_buffer.pkl").exists():
        with warnings.catch_warnings():
            # The checkpoint is taken mid-episode and the resumed env starts a new one, so closing the
            # stored episode early (what SB3 warns about) is exactly what a resume needs.
            warnings.filterwarnings("ignore", "The last trajectory in the replay buffer will be truncated")
            loaded.load_replay_buffer(folder / "replay_buffer.pkl")
    return loaded


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("sb3-dex", "stable-baselines3", "torch", "gymnasium", "pybullet", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def git_revision() -> str | None:
    """The commit of the source checkout the code runs from (None for an installed wheel outside a checkout)."""
    source = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=source, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
