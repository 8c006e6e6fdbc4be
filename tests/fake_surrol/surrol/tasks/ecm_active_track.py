"""ActiveTrack with SurRoL's sizes: not a goal env, dense reward, early termination when the target leaves the view."""

from __future__ import annotations

from typing import Any

import numpy as np

from surrol import world
from surrol.tasks.ecm_env import EcmEnv


class ActiveTrack(EcmEnv):
    """ActiveTrack: observation 10 (robot 6, in view, centroid 2, w_z), action 3; the target drifts every step."""

    OBS_DIM = 10
    _max_episode_steps = 500

    def _env_setup(self) -> None:
        world.set_body("centroid", np.random.uniform(-0.3, 0.3, 2))
        world.set_body("robot", np.random.uniform(-1.0, 1.0, 6))

    def _sample_goal(self) -> np.ndarray:
        return np.zeros(2)

    def _set_action(self, action: np.ndarray) -> None:
        drift = np.random.uniform(-0.02, 0.02, 2)
        world.set_body("centroid", world.get_body("centroid") + drift - 0.1 * action[:2])

    def _get_obs(self) -> np.ndarray:
        centroid = world.get_body("centroid")
        in_view = np.array(bool(np.all(np.abs(centroid) < 1))).astype(np.float).ravel()
        return np.concatenate([world.get_body("robot"), in_view, centroid, [0.0]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, Any, bool, dict[str, Any]]:
        obs, reward, done, info = super().step(action)
        centroid = obs[-3:-1]
        if not (-1.2 < centroid[0] < 1.1 and -1.1 < centroid[1] < 1.1):
            done = True
        info["achieved_goal"] = centroid
        return obs, reward, done, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        centroid, w_z = achieved_goal[-3:-1], achieved_goal[-1]
        return 1 - (np.linalg.norm(centroid - desired_goal) / 2 + 0.1 * abs(w_z))

    def get_oracle_action(self, obs: np.ndarray) -> np.ndarray:
        delta = obs[-3:-1] / 0.1
        largest = np.abs(delta).max()
        return np.append(delta / largest if largest > 1 else delta, 0.0)
