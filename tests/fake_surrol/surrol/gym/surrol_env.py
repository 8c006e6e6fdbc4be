"""The base env: SurRoL's construction order and old gym API, over the shared :mod:`surrol.world`."""

from __future__ import annotations

from typing import Any

import numpy as np

from surrol import world
from surrol.gym.spaces import Box, Dict


class SurRoLEnv:
    """Old gym API: ``reset() -> obs``, ``step(a) -> (obs, reward, done, info)``; spaces built from the first obs.

    :param render_mode: ``None`` (headless) or ``"human"``
    """

    metadata = {"render.modes": ["human", "rgb_array"]}
    ACTION_SIZE = 3
    #: set by old gym's TimeLimit on envs made through SurRoL's registry (here: SurRoL's registered limit)
    _max_episode_steps = 50

    def __init__(self, render_mode: str | None = None):
        self._render_mode = render_mode
        world.connect()
        self.cid = 0
        self.seed()
        self._env_setup()
        self.goal = self._sample_goal()
        obs = self._get_obs()
        self.action_space = Box(-1.0, 1.0, (self.ACTION_SIZE,), "float32")
        if isinstance(obs, dict):
            self.observation_space: Any = Dict(
                {key: Box(-np.inf, np.inf, np.shape(value), "float32") for key, value in obs.items()}
            )
        else:
            self.observation_space = Box(-np.inf, np.inf, obs.shape, "float32")
        self._duration = 0.2

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Makes a generator that, as in SurRoL, the tasks never use (they sample from ``np.random``)."""
        self._np_random = np.random.RandomState(seed)
        return [seed]

    def reset(self) -> Any:
        world.reset_simulation()
        self._env_setup()
        self.goal = self._sample_goal()
        return self._get_obs()

    def step(self, action: np.ndarray) -> tuple[Any, Any, bool, dict[str, Any]]:
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._set_action(action)
        obs = self._get_obs()
        if isinstance(obs, dict):
            info: dict[str, Any] = {"is_success": self._is_success(obs["achieved_goal"], self.goal)}
            reward = self.compute_reward(obs["achieved_goal"], self.goal, info)
        else:
            info = {"achieved_goal": None}
            reward = self.compute_reward(obs, self.goal, info)
        return obs, reward, False, info

    def render(self, mode: str = "rgb_array") -> np.ndarray:
        if mode == "human":
            return np.array([])
        return np.zeros((480, 640, 3), dtype=np.uint8)

    def close(self) -> None:
        if self.cid >= 0:
            world.disconnect()
            self.cid = -1

    def __del__(self) -> None:
        self.close()

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        raise NotImplementedError

    def _env_setup(self) -> None:
        raise NotImplementedError

    def _sample_goal(self) -> np.ndarray:
        raise NotImplementedError

    def _set_action(self, action: np.ndarray) -> None:
        raise NotImplementedError

    def _get_obs(self) -> Any:
        raise NotImplementedError

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> Any:
        raise NotImplementedError

    def get_oracle_action(self, obs: Any) -> np.ndarray:
        raise NotImplementedError


class GoalTask(SurRoLEnv):
    """A goal task: an end effector (``GOAL_DIM`` coordinates) moved by the first action entries towards a goal.

    Observation ``[eef | scene features]`` of ``OBS_DIM``, achieved goal = eef, sparse reward ``success - 1``.
    """

    OBS_DIM = 7
    GOAL_DIM = 3
    LOW = (2.5, -0.25, 3.426)
    HIGH = (3.0, 0.25, 3.776)
    STEP = 0.05
    DISTANCE_THRESHOLD = 0.025
    JAW = None

    def _env_setup(self) -> None:
        world.set_body("eef", np.random.uniform(self.LOW, self.HIGH))
        world.set_body("scene", np.random.uniform(-1.0, 1.0, self.OBS_DIM - self.GOAL_DIM))

    def _sample_goal(self) -> np.ndarray:
        return np.random.uniform(self.LOW, self.HIGH)

    def _set_action(self, action: np.ndarray) -> None:
        world.set_body("eef", world.get_body("eef") + self.STEP * action[: self.GOAL_DIM])

    def _get_obs(self) -> dict[str, np.ndarray]:
        eef = world.get_body("eef")
        observation = np.concatenate([eef, world.get_body("scene")])
        return {"observation": observation, "achieved_goal": eef.copy(), "desired_goal": self.goal.copy()}

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> Any:
        return (np.linalg.norm(achieved_goal - desired_goal, axis=-1) < self.DISTANCE_THRESHOLD).astype(np.float32)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        return self._is_success(achieved_goal, desired_goal) - 1.0

    def get_oracle_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        delta = (obs["desired_goal"] - obs["achieved_goal"]) / self.STEP
        largest = np.abs(delta).max()
        action = np.zeros(self.ACTION_SIZE)
        action[: self.GOAL_DIM] = delta / largest if largest > 1 else delta
        if self.JAW is not None:
            action[self.JAW] = -0.5
        return action
