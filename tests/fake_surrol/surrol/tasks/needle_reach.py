"""NeedleReach with SurRoL's sizes."""

from surrol.tasks.psm_env import PsmEnv


class NeedleReach(PsmEnv):
    """NeedleReach: observation 7, goal 3."""

    OBS_DIM = 7
