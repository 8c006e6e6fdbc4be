"""Base classes shared by every surgical task: gymnasium API, action checks, the expert protocol, rendering.

Subclasses (one base per arm type, then one class per task) fill in the scene and the task logic:

* :meth:`SurgicalEnv._build_scene` loads bodies once, at construction (reset only re-poses them);
* :meth:`SurgicalEnv._reset_task` re-poses the scene and samples the task with ``self.np_random``;
* :meth:`SurgicalEnv._apply_action`, :meth:`SurgicalEnv._after_physics`, :meth:`SurgicalEnv._get_obs`;
* :meth:`SurgicalEnv.expert_action`, the scripted expert.

The expert protocol used by ``sb3_dex.demos``: ``env.unwrapped.expert_action(obs) -> action`` returns the scripted
expert's action for the observation the env last returned (experts may keep per-episode plans, made in ``reset``).
``get_oracle_action`` is the same method under SurRoL's name.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from surgical_envs.sim import Simulation


class InvalidActionError(ValueError):
    """An action of the wrong shape, or one holding NaN or infinity."""


def check_action(action: Any, action_space: spaces.Box, owner: str) -> np.ndarray:
    """``action`` as a float64 array of the action space's shape, or :class:`InvalidActionError` saying what is wrong.

    :param action: the action given to ``step``
    :param action_space: the env's action space
    :param owner: the env's name, for the message
    """
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(f"{owner}: action must be numeric, got {action!r}") from exc
    expected = action_space.shape
    if arr.shape != expected:
        if arr.size == int(np.prod(expected)) and arr.ndim <= 2:
            arr = arr.reshape(expected)
        else:
            raise InvalidActionError(f"{owner}: action must have shape {expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidActionError(f"{owner}: action holds NaN or infinity: {arr}")
    return arr


class SurgicalEnv(gym.Env):
    """A task in its own PyBullet world.

    :param render_mode: ``None``, ``"rgb_array"`` (a 640x480 third-person picture from :meth:`render`) or ``"human"``
        (a PyBullet GUI window; needs a display)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 5}
    #: physics steps of 1/240 s per env step
    substeps: ClassVar[int] = 48
    #: third-person camera (width, height, vertical fov in degrees, near, far)
    render_size: ClassVar[tuple[int, int]] = (640, 480)

    action_space: spaces.Box

    def __init__(self, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.sim = Simulation(gui=render_mode == "human")
        self._build_scene()

    # ----------------------------------------------------------------------------------------------- subclass API
    def _build_scene(self) -> None:
        raise NotImplementedError

    def _reset_task(self) -> None:
        raise NotImplementedError

    def _apply_action(self, action: np.ndarray) -> None:
        raise NotImplementedError

    def _after_physics(self) -> None:
        """Called after the physics substeps of a step (grasp bookkeeping, moving targets, ...)."""

    def _get_obs(self) -> Any:
        raise NotImplementedError

    def _step_result(self, obs: Any) -> tuple[float, bool, dict[str, Any]]:
        """Reward, termination and info for the observation that ``step`` just made."""
        raise NotImplementedError

    def _truncated(self) -> bool:
        """Whether the env itself cut the episode short (e.g. after recovering from a physics failure)."""
        return False

    def _camera(self) -> tuple[list[float], list[float]]:
        """View and projection matrices of the third-person camera used by :meth:`render`."""
        raise NotImplementedError

    def expert_action(self, obs: Any) -> np.ndarray:
        """The scripted expert's action for ``obs`` (the observation the env last returned)."""
        raise NotImplementedError

    def get_oracle_action(self, obs: Any) -> np.ndarray:
        """SurRoL's name for :meth:`expert_action`."""
        return self.expert_action(obs)

    # ------------------------------------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self._reset_task()
        obs = self._get_obs()
        _, _, info = self._step_result(obs)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        self._apply_action(action)
        self.sim.step(self.substeps)
        self._after_physics()
        obs = self._get_obs()
        reward, terminated, info = self._step_result(obs)
        return obs, reward, terminated, self._truncated(), info

    def _check_action(self, action: Any) -> np.ndarray:
        """Reject malformed actions with a clear message; clip in-range ones as SurRoL does."""
        arr = check_action(action, self.action_space, type(self).__name__)
        return np.clip(arr, self.action_space.low, self.action_space.high)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        width, height = self.render_size
        view, projection = self._camera()
        rgb, _ = self.sim.render(width, height, view, projection)
        return rgb

    def close(self) -> None:
        self.sim.close()


class SurgicalGoalEnv(SurgicalEnv):
    """A sparse-reward goal task: ``Dict(observation, achieved_goal, desired_goal)`` observations, r = success - 1.

    Subclasses set ``distance_threshold`` (world units of the task) and may override :meth:`_is_success`.
    """

    distance_threshold: ClassVar[float]

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """Vectorised success test over the last axis."""
        return np.linalg.norm(achieved_goal - desired_goal, axis=-1) < self.distance_threshold

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Sparse reward in {-1, 0}; works on single goals and on batches (as HER needs)."""
        return self._is_success(np.asarray(achieved_goal), np.asarray(desired_goal)).astype(np.float32) - 1.0

    def _step_result(self, obs: dict[str, np.ndarray]) -> tuple[float, bool, dict[str, Any]]:
        success = bool(self._is_success(obs["achieved_goal"], obs["desired_goal"]))
        return float(success) - 1.0, False, {"is_success": float(success)}
