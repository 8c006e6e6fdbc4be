"""The original SurRoL tasks as gymnasium envs: ``gym.make("SurRoL/NeedlePick-v0")``.

SurRoL (installed from its source repository) is written for the old ``gym`` API: ``reset() -> obs``,
``step() -> (obs, reward, done, info)``, old gym spaces, its own registry adding the time limit, and sampling from
numpy's global RNG. Importing this module (``import sb3_dex`` does) registers ``SurRoL/<Task>-v0`` for the ten tasks.
SurRoL itself is imported only when such an env is made, so without SurRoL the ids exist and making one raises
:class:`SurRoLNotInstalledError`, which says how to install it.

:class:`SurRoLEnv` constructs SurRoL's task class directly (not through old gym's registry) and gives it the
gymnasium API:

* ``reset(seed=...)`` seeds numpy's global RNG, the one SurRoL's tasks sample from, and returns ``(obs, {})``;
* ``step`` returns ``(obs, reward, terminated, truncated, info)``: ``terminated`` is SurRoL's ``done`` (only
  ActiveTrack ends early), truncation comes from the registered time limit (SurRoL's: 50 steps, 500 for ActiveTrack);
* the spaces are gymnasium ``Dict``/``Box`` copies of SurRoL's, and observations are cast to their dtype (float32);
* ``compute_reward`` is SurRoL's (vectorised, for HER); ``expert_action(obs)`` is SurRoL's ``get_oracle_action``
  (sb3_dex's expert protocol, so DEX collects its demonstrations by itself); ``render()`` is SurRoL's ``render``.

One env per process: SurRoL runs every env in PyBullet's implicit default client, so two envs in one process share
one physics world (each reset wipes the other's scene, each close disconnects both). A second live env in the same
process is refused with :class:`SurRoLInstanceError`: run further envs (the eval env, parallel training envs) in
subprocesses with ``SubprocVecEnv`` (see ``docs/surrol.md``).
"""

from __future__ import annotations

import gc
import importlib
import logging
import re
import weakref
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import register, registry

logger = logging.getLogger("sb3_dex.compat.surrol")

NAMESPACE = "SurRoL"

#: task name -> (SurRoL module, class name, SurRoL's max_episode_steps)
SURROL_TASKS: dict[str, tuple[str, str, int]] = {
    "NeedleReach": ("surrol.tasks.needle_reach", "NeedleReach", 50),
    "GauzeRetrieve": ("surrol.tasks.gauze_retrieve", "GauzeRetrieve", 50),
    "NeedlePick": ("surrol.tasks.needle_pick", "NeedlePick", 50),
    "PegTransfer": ("surrol.tasks.peg_transfer", "PegTransfer", 50),
    "NeedleRegrasp": ("surrol.tasks.needle_regrasp_bimanual", "NeedleRegrasp", 50),
    "BiPegTransfer": ("surrol.tasks.peg_transfer_bimanual", "BiPegTransfer", 50),
    "ECMReach": ("surrol.tasks.ecm_reach", "ECMReach", 50),
    "MisOrient": ("surrol.tasks.ecm_misorient", "MisOrient", 50),
    "StaticTrack": ("surrol.tasks.ecm_static_track", "StaticTrack", 50),
    "ActiveTrack": ("surrol.tasks.ecm_active_track", "ActiveTrack", 500),
}

INSTALL_HINT = (
    "Install SurRoL from its source repository: `git clone https://github.com/med-air/SurRoL.git` then "
    "`pip install -e SurRoL` (SurRoL also needs the legacy `gym` package; see docs/surrol.md). "
    "sb3_dex's own surgical tasks (`import surgical_envs`; NeedlePick-v0, ...) need no SurRoL."
)

#: aliases of builtins that numpy removed in 1.24 and that SurRoL still uses
NUMPY_ALIASES: dict[str, type] = {"float": float, "int": int, "bool": bool}
_ALIAS_ERROR = re.compile(rf"module 'numpy' has no attribute '({'|'.join(NUMPY_ALIASES)})'")


class SurRoLNotInstalledError(ImportError):
    """A ``SurRoL/...`` env was made but SurRoL (or a package it needs) cannot be imported."""


class SurRoLInstanceError(RuntimeError):
    """A second SurRoL env was made in a process that already has a live one (they would share one world)."""


class SurRoLNumpyError(RuntimeError):
    """SurRoL used a numpy alias removed in numpy 1.24 (see :func:`restore_numpy_aliases`)."""


def env_id(task: str) -> str:
    """The gymnasium id of a SurRoL task, e.g. ``SurRoL/NeedlePick-v0``."""
    return f"{NAMESPACE}/{task}-v0"


def register_surrol_envs() -> None:
    """Register ``SurRoL/<Task>-v0`` for the ten SurRoL tasks (without importing SurRoL)."""
    for task, (_, _, max_steps) in SURROL_TASKS.items():
        if env_id(task) not in registry:
            register(
                id=env_id(task),
                entry_point="sb3_dex.compat.surrol:SurRoLEnv",
                max_episode_steps=max_steps,
                kwargs={"task": task},
            )


def restore_numpy_aliases() -> list[str]:
    """Put back ``np.float``, ``np.int`` and ``np.bool`` (builtins' aliases removed in numpy 1.24) if they are missing.

    SurRoL's StaticTrack and ActiveTrack build their observations with ``np.float``, which fails on numpy >= 1.24.
    This is an explicit opt-in (also ``gym.make(..., numpy_aliases=True)``): it changes the ``numpy`` module for the
    whole process, and says so in the log.

    :return: the aliases that were restored (empty if numpy still had them)
    """
    restored = [name for name in NUMPY_ALIASES if not hasattr(np, name)]
    for name in restored:
        setattr(np, name, NUMPY_ALIASES[name])
    if restored:
        logger.warning(
            "Restored the numpy aliases %s (removed in numpy 1.24, numpy here is %s) for SurRoL; they now exist for "
            "the whole process.",
            ", ".join(f"np.{name}" for name in restored),
            np.__version__,
        )
    return restored


def to_gymnasium_space(space: Any) -> spaces.Space:
    """A gymnasium copy of an old ``gym`` space (``Dict`` of ``Box``, ``Box``, ``Discrete``), read by duck typing.

    :param space: an old gym space (``.spaces`` for Dict, ``.low``/``.high``/``.shape``/``.dtype`` for Box, ``.n``)
    """
    children = getattr(space, "spaces", None)
    if isinstance(children, Mapping):
        return spaces.Dict({key: to_gymnasium_space(child) for key, child in children.items()})
    if all(hasattr(space, name) for name in ("low", "high", "shape")):
        dtype = np.dtype(getattr(space, "dtype", None) or np.float32)
        return spaces.Box(np.asarray(space.low, dtype), np.asarray(space.high, dtype), tuple(space.shape), dtype)
    if hasattr(space, "n"):
        return spaces.Discrete(int(space.n))
    raise TypeError(f"cannot convert SurRoL's space {space!r} to a gymnasium space (expected a Dict, Box or Discrete)")


# the process's one live SurRoL env (a weak reference, so an env dropped without close() does not block forever)
_live: dict[str, weakref.ref[SurRoLEnv] | None] = {"env": None}


def _live_env() -> SurRoLEnv | None:
    ref = _live["env"]
    env = ref() if ref is not None else None
    return env if env is not None and not env.closed else None


def _check_world_free(task: str) -> None:
    other = _live_env()
    if other is not None:
        # an env the caller dropped without close() may only be waiting for the garbage collector
        gc.collect()
        other = _live_env()
    if other is None:
        return
    raise SurRoLInstanceError(
        f"Cannot make {env_id(task)}: this process already has a live SurRoL env ({env_id(other.task_name)}). SurRoL "
        "runs every env in PyBullet's implicit default client, so two envs in one process share one physics world "
        "and break each other. Close the other env first (env.close()), or give each env its own process with "
        f"SubprocVecEnv, e.g. for the eval env: make_vec_env('sb3_dex.compat.surrol:{env_id(task)}', n_envs=1, "
        "vec_env_cls=SubprocVecEnv). A process forked from one holding a SurRoL env inherits its world too, so keep "
        "SubprocVecEnv's default start method ('forkserver' or 'spawn'). See docs/surrol.md."
    )


def _import_task_class(task: str) -> type:
    module_name, class_name, _ = SURROL_TASKS[task]
    try:
        importlib.import_module("surrol")
    except ModuleNotFoundError as exc:
        if exc.name == "surrol":
            raise SurRoLNotInstalledError(
                f"{env_id(task)} runs the original SurRoL simulator, but the `surrol` package cannot be imported. "
                + INSTALL_HINT
            ) from exc
        raise _missing_dependency(task, exc) from exc
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise SurRoLNotInstalledError(
                f"The installed SurRoL has no module {module_name} for {env_id(task)}: install a SurRoL version with the "
                "ten tasks of the DEX paper (commit b0b7068 or later)."
            ) from exc
        raise _missing_dependency(task, exc) from exc
    return getattr(module, class_name)


def _missing_dependency(task: str, exc: ModuleNotFoundError) -> SurRoLNotInstalledError:
    hint = " SurRoL imports the legacy `gym` package: `pip install gym`." if exc.name == "gym" else ""
    return SurRoLNotInstalledError(
        f"SurRoL is installed but a package it needs is missing ({exc.name}), so {env_id(task)} cannot be made.{hint} "
        "Install SurRoL's requirements (`pip install -e SurRoL` in its source checkout)."
    )


@contextmanager
def _numpy_alias_hint(task: str) -> Iterator[None]:
    """Turn SurRoL's failure on a removed numpy alias into an error that says what to do."""
    try:
        yield
    except AttributeError as exc:
        match = _ALIAS_ERROR.search(str(exc))
        if match is None:
            raise
        raise SurRoLNumpyError(
            f"SurRoL's {task} uses `np.{match.group(1)}`, an alias that numpy removed in 1.24 (numpy here is "
            f"{np.__version__}). Opt in to restoring the removed aliases for this process with "
            f"gym.make({env_id(task)!r}, numpy_aliases=True) or sb3_dex.compat.surrol.restore_numpy_aliases(), "
            "or install numpy<1.24."
        ) from exc


class SurRoLEnv(gym.Env):
    """One of SurRoL's tasks behind the gymnasium API (made by ``gym.make("SurRoL/<Task>-v0")``).

    SurRoL's own env object is :attr:`task` (``env.unwrapped.task``).

    :param task: SurRoL task name, a key of :data:`SURROL_TASKS` (e.g. ``"NeedlePick"``)
    :param render_mode: ``None``, ``"rgb_array"`` (SurRoL's 640x480 picture from :meth:`render`) or ``"human"``
        (SurRoL's PyBullet GUI window; needs a display)
    :param numpy_aliases: call :func:`restore_numpy_aliases` first (needed by StaticTrack and ActiveTrack with
        numpy >= 1.24)
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 5}
    #: sb3_dex's demo collection uses this env itself instead of making a second instance in the same process
    single_instance_per_process: ClassVar[bool] = True

    action_space: spaces.Box

    def __init__(self, task: str, render_mode: str | None = None, numpy_aliases: bool = False):
        self.closed = True
        if task not in SURROL_TASKS:
            raise ValueError(f"unknown SurRoL task {task!r}; the tasks are {', '.join(SURROL_TASKS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.task_name = task
        self.render_mode = render_mode
        if numpy_aliases:
            restore_numpy_aliases()
        task_class = _import_task_class(task)
        _check_world_free(task)
        with _numpy_alias_hint(task):
            # SurRoL's "human" mode opens its GUI; everything else runs headless (its render_mode=None)
            self.task = task_class(render_mode="human" if render_mode == "human" else None)
        self.closed = False
        _live["env"] = weakref.ref(self)
        try:
            self.observation_space = to_gymnasium_space(self.task.observation_space)
            action_space = to_gymnasium_space(self.task.action_space)
            if not isinstance(action_space, spaces.Box):
                raise TypeError(f"SurRoL's {task} has a {type(action_space).__name__} action space; a Box was expected")
        except BaseException:
            self.close()
            raise
        self.action_space = action_space
        # SurRoL's step duration: 0.2 s for PSM tasks, 0.1 s for ECM tasks
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(getattr(self.task, "_duration", 0.2)))}

    # ------------------------------------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._check_open()
        super().reset(seed=seed)
        if seed is not None:
            if not 0 <= seed < 2**32:
                raise ValueError(f"SurRoL envs take seeds in [0, 2**32), got {seed}")
            # SurRoL's tasks sample from numpy's global RNG, not from the generator their seed() makes
            np.random.seed(seed)
            self.task.seed(seed)
        with _numpy_alias_hint(self.task_name):
            obs = self.task.reset()
        return self._observation(obs), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        # the project's action check (malformed actions fail here, not inside SurRoL and PyBullet); imported here so
        # that importing sb3_dex does not load the task suite
        from surgical_envs import check_action

        self._check_open()
        checked = check_action(action, self.action_space, env_id(self.task_name))
        with _numpy_alias_hint(self.task_name):
            obs, reward, done, info = self.task.step(checked)
        info = dict(info)
        if "is_success" in info:
            info["is_success"] = float(info["is_success"])
        return self._observation(obs), float(reward), bool(done), False, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """SurRoL's reward function (vectorised over a batch of goals, as HER needs)."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)

    def expert_action(self, obs: Any) -> np.ndarray:
        """SurRoL's scripted oracle (``get_oracle_action``) for the observation the env last returned, clipped to the
        action space as SurRoL's ``step`` clips it."""
        with _numpy_alias_hint(self.task_name):
            action = self.task.get_oracle_action(obs)
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        return np.clip(action, self.action_space.low, self.action_space.high)

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None  # "human": SurRoL's GUI window draws itself
        return np.asarray(self.task.render("rgb_array"))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.task.close()
        if _live["env"] is not None and _live["env"]() is self:
            _live["env"] = None

    # -------------------------------------------------------------------------------------------------- helpers
    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError(f"{env_id(self.task_name)} is closed (its PyBullet world is gone): make a new env")

    def _observation(self, obs: Any) -> Any:
        space = self.observation_space
        if isinstance(space, spaces.Dict):
            return {key: np.asarray(obs[key], sub.dtype).reshape(sub.shape) for key, sub in space.spaces.items()}
        return np.asarray(obs, space.dtype).reshape(space.shape)


register_surrol_envs()
