"""StaticTrack with SurRoL's sizes, building its observation with ``np.float`` as SurRoL does."""

from __future__ import annotations

import numpy as np

from surrol import world
from surrol.tasks.ecm_env import EcmEnv


class StaticTrack(EcmEnv):
    """StaticTrack: observation 10 (robot 6, in view, centroid 2, w_z), goal 3 (centroid 2, w_z)."""

    OBS_DIM = 10

    def _get_obs(self) -> dict[str, np.ndarray]:
        eef = world.get_body("eef")
        in_view = np.array(True).astype(np.float).ravel()
        observation = np.concatenate([world.get_body("scene")[:6], in_view, eef])
        return {"observation": observation, "achieved_goal": eef.copy(), "desired_goal": self.goal.copy()}
