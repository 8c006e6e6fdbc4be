"""MisOrient with SurRoL's sizes: a 1-D goal (the camera roll) and a 1-D action."""

import numpy as np

from surrol.tasks.ecm_env import EcmEnv


class MisOrient(EcmEnv):
    """MisOrient: observation 9, goal 1, action 1 (d-roll, 3 degrees per unit)."""

    ACTION_SIZE = 1
    OBS_DIM = 9
    GOAL_DIM = 1
    LOW = (-np.pi / 4,)
    HIGH = (np.pi / 4,)
    STEP = np.deg2rad(3)
    DISTANCE_THRESHOLD = np.deg2rad(1)
