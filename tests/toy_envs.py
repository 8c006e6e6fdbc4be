"""Small tasks with scripted experts, used by the tests (fast to simulate, hard enough to need guidance)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import register, registry


class PointPickPlace(gym.Env):
    """A 2-D gripper must pick a puck (close the gripper on it) and carry it to a goal: sparse reward, success - 1.

    Under random actions the puck rarely moves, so HER's relabelled goals hardly help: a pick-and-place
    exploration problem in miniature. Observation: gripper xy, gripper closed (+-1), puck xy; goal: puck xy.

    :param grasp_radius: closing the gripper within this distance of the puck picks it up
    :param threshold: success distance between puck and goal
    :param step_size: gripper motion per unit action
    """

    metadata = {"render_modes": []}

    def __init__(self, grasp_radius: float = 0.1, threshold: float = 0.1, step_size: float = 0.15):
        self.grasp_radius = grasp_radius
        self.threshold = threshold
        self.step_size = step_size
        box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32),
                "achieved_goal": box,
                "desired_goal": box,
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        rng = self.np_random
        self.gripper = rng.uniform(-0.9, 0.9, 2)
        self.puck = rng.uniform(-0.6, 0.6, 2)
        self.goal = rng.uniform(-0.6, 0.6, 2)
        while np.linalg.norm(self.goal - self.puck) < 0.5:
            self.goal = rng.uniform(-0.6, 0.6, 2)
        self.closed = False
        self.holding = False
        return self._obs(), {"is_success": 0.0}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.closed = bool(action[2] < 0)
        near = np.linalg.norm(self.gripper - self.puck) < self.grasp_radius
        self.holding = self.closed and (self.holding or near)
        self.gripper = np.clip(self.gripper + self.step_size * action[:2], -1.0, 1.0)
        if self.holding:
            self.puck = self.gripper.copy()
        obs = self._obs()
        success = float(np.linalg.norm(self.puck - self.goal) < self.threshold)
        return obs, success - 1.0, False, False, {"is_success": success}

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return (distance < self.threshold).astype(np.float32) - 1.0

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        gripper, puck = obs["observation"][:2], obs["observation"][3:5]
        if self.holding:
            return np.append(_towards(gripper, obs["desired_goal"], self.step_size), -1.0).astype(np.float32)
        if np.linalg.norm(gripper - puck) < 0.5 * self.grasp_radius:
            return np.array([0.0, 0.0, -1.0], dtype=np.float32)
        return np.append(_towards(gripper, puck, self.step_size), 1.0).astype(np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        observation = np.concatenate([self.gripper, [1.0 if self.closed else -1.0], self.puck]).astype(np.float32)
        return {
            "observation": observation,
            "achieved_goal": self.puck.astype(np.float32),
            "desired_goal": self.goal.astype(np.float32),
        }


class PointTrack(gym.Env):
    """A dense-reward, plain-Box tracking task: keep a point on a target moving on a circle (no goal dict, no HER).

    Reward ``1 - ‖p - target‖``; terminates when the point is more than 1 away. Expert: move onto the target.
    """

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.phase = self.np_random.uniform(0, 2 * np.pi)
        self.point = self._target() + self.np_random.uniform(-0.2, 0.2, 2)
        return self._obs(), {}

    def _target(self) -> np.ndarray:
        return 0.5 * np.array([np.cos(self.phase), np.sin(self.phase)])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.point = self.point + 0.1 * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.phase += 0.1
        distance = float(np.linalg.norm(self.point - self._target()))
        return self._obs(), 1.0 - distance, distance > 1.0, False, {}

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        next_target = 0.5 * np.array([np.cos(self.phase + 0.1), np.sin(self.phase + 0.1)])
        return _towards(obs[:2], next_target, 0.1).astype(np.float32)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.point, self._target()]).astype(np.float32)


def _towards(position: np.ndarray, target: np.ndarray, step: float) -> np.ndarray:
    delta = (np.asarray(target, dtype=np.float64) - position) / step
    largest = np.max(np.abs(delta))
    return delta / largest if largest > 1 else delta


def register_toy_envs() -> None:
    if "PointPickPlace-v0" not in registry:
        register("PointPickPlace-v0", entry_point=PointPickPlace, max_episode_steps=20)
    if "PointTrack-v0" not in registry:
        register("PointTrack-v0", entry_point=PointTrack, max_episode_steps=50)


register_toy_envs()
