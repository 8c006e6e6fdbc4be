"""ECMReach with SurRoL's sizes."""

from surrol.tasks.ecm_env import EcmEnv


class ECMReach(EcmEnv):
    """ECMReach: observation 6, goal 3."""

    OBS_DIM = 6
