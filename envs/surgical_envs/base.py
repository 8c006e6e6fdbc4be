"""The gymnasium layer shared by every surgical task: API, action checks, misuse errors, the expert protocol.

An env composes three parts (see ``docs/architecture.md``): a :class:`~surgical_envs.sim.Simulation` (its own
PyBullet world), a robot that owns its bodies, joints and grasp and turns actions into motor commands, and a task
that owns its objects, goal, success rule and scripted expert. :class:`SurgicalEnv` runs the gymnasium protocol; one
subclass per robot family (:class:`~surgical_envs.psm.env.PsmEnv`, :class:`~surgical_envs.ecm.env.EcmEnv`) says how
its robot and task meet within a reset and a step, and each registered task is one of those envs built with its task.

The expert protocol used by ``sb3_dex.demos``: ``env.unwrapped.expert_action(obs) -> action`` returns the scripted
expert's action for the observation the env last returned (experts may keep per-episode plans, made in ``reset``).
``get_oracle_action`` is the same method under SurRoL's name.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import error, spaces

from surgical_envs.actions import InvalidActionError, check_action
from surgical_envs.sim import Simulation

__all__ = ["GoalEnv", "GoalTask", "InvalidActionError", "SurgicalEnv", "Task", "check_action"]


class Task(Protocol):
    """What every task offers the env, whatever its robot: the space it observes in, its scoring and its expert.

    Goal tasks (see :class:`GoalTask`) return ``Dict(observation, achieved_goal, desired_goal)`` observations; the
    others return a Box observation.
    """

    observation_space: spaces.Space

    def evaluate(self, obs: Any) -> tuple[float, bool, dict[str, Any]]:
        """Reward, termination and info for an observation the env just made."""
        ...

    def expert_action(self, obs: Any) -> np.ndarray:
        """The scripted expert's action for ``obs``."""
        ...


class GoalTask:
    """The scoring of a sparse-reward goal task: r = success - 1, never terminated, ``info["is_success"]``.

    :param distance_threshold: success when the achieved goal is closer than this to the desired goal (world units of
        the task); tasks with another rule override :meth:`is_success`
    """

    def __init__(self, distance_threshold: float):
        self.distance_threshold = distance_threshold

    def is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """Vectorised success test over the last axis."""
        return np.linalg.norm(achieved_goal - desired_goal, axis=-1) < self.distance_threshold

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Sparse reward in {-1, 0}; works on single goals and on batches (as HER needs)."""
        return self.is_success(np.asarray(achieved_goal), np.asarray(desired_goal)).astype(np.float32) - 1.0

    def evaluate(self, obs: dict[str, np.ndarray]) -> tuple[float, bool, dict[str, Any]]:
        """Reward ``success - 1``, never terminated, ``info["is_success"]`` as 0.0 or 1.0."""
        success = bool(self.is_success(obs["achieved_goal"], obs["desired_goal"]))
        return float(success) - 1.0, False, {"is_success": float(success)}


class SurgicalEnv(gym.Env):
    """A task in its own PyBullet world.

    Subclasses build their robot and ``self.task`` in ``__init__`` (after this class's), set the spaces, and implement
    :meth:`_reset_scene`, :meth:`_apply_action`, :meth:`_after_physics`, :meth:`_get_obs` and :meth:`_camera`.

    :param render_mode: ``None``, ``"rgb_array"`` (a 640x480 third-person picture from :meth:`render`) or ``"human"``
        (a PyBullet GUI window; needs a display)
    :param substeps: physics steps of 1/240 s per env step
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 5}
    #: third-person picture (width, height)
    render_size: ClassVar[tuple[int, int]] = (640, 480)

    action_space: spaces.Box
    observation_space: spaces.Space
    task: Task

    def __init__(self, render_mode: str | None = None, substeps: int = 48):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.substeps = substeps
        self._closed = False
        self._reset_done = False
        self.sim = Simulation(gui=render_mode == "human")

    # ------------------------------------------------------------------------------------------- subclass API
    def _reset_scene(self, seeded: bool) -> None:
        """Re-pose robot and task for a new episode, drawing from ``self.np_random``.

        :param seeded: whether this reset was given a seed (a task may carry state over unseeded resets)
        """
        raise NotImplementedError

    def _apply_action(self, action: np.ndarray) -> None:
        raise NotImplementedError

    def _after_physics(self) -> None:
        raise NotImplementedError

    def _get_obs(self) -> Any:
        raise NotImplementedError

    def _truncated(self) -> bool:
        """Whether the env itself cut the episode short (e.g. after recovering from a physics failure)."""
        return False

    def _camera(self) -> tuple[list[float] | tuple[float, ...], list[float] | tuple[float, ...]]:
        """View and projection matrices of the third-person camera used by :meth:`render`."""
        raise NotImplementedError

    # ---------------------------------------------------------------------------------------------- the task
    def expert_action(self, obs: Any) -> np.ndarray:
        """The scripted expert's action for ``obs`` (the observation the env last returned)."""
        return self.task.expert_action(obs)

    def get_oracle_action(self, obs: Any) -> np.ndarray:
        """SurRoL's name for :meth:`expert_action`."""
        return self.expert_action(obs)

    # ------------------------------------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._check_open("reset")
        super().reset(seed=seed)
        self._reset_scene(seeded=seed is not None)
        self._reset_done = True
        obs = self._get_obs()
        _, _, info = self._evaluate(obs)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._check_open("step")
        if not self._reset_done:
            raise error.ResetNeeded(f"{type(self).__name__}: call reset() before the first step()")
        action = self._check_action(action)
        self._apply_action(action)
        self.sim.step(self.substeps)
        self._after_physics()
        obs = self._get_obs()
        reward, terminated, info = self._evaluate(obs)
        return obs, reward, terminated, self._truncated(), info

    def _evaluate(self, obs: Any) -> tuple[float, bool, dict[str, Any]]:
        return self.task.evaluate(obs)

    def _check_open(self, method: str) -> None:
        if self._closed:
            raise error.ClosedEnvironmentError(
                f"{type(self).__name__}: {method}() called after close(); the env's world is gone, make a new env"
            )

    def _check_action(self, action: Any) -> np.ndarray:
        """Reject malformed actions with a clear message; clip in-range ones as SurRoL does."""
        arr = check_action(action, self.action_space, type(self).__name__)
        return np.clip(arr, self.action_space.low, self.action_space.high)

    def render(self) -> np.ndarray | None:
        self._check_open("render")
        if self.render_mode != "rgb_array":
            return None
        return self._picture()

    def _picture(self) -> np.ndarray:
        """The third-person picture."""
        width, height = self.render_size
        view, projection = self._camera()
        rgb, _ = self.sim.render(width, height, view, projection)
        return rgb

    def close(self) -> None:
        self._closed = True
        self.sim.close()


class GoalEnv:
    """What an env whose task is a :class:`GoalTask` adds: ``compute_reward`` for HER.

    A separate base because gymnasium and SB3 take any env with a ``compute_reward`` for a goal env: an env class
    lists it before :class:`SurgicalEnv` exactly when its tasks are goal tasks.
    """

    task: GoalTask

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Sparse reward in {-1, 0}; works on single goals and on batches (as HER needs)."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)
