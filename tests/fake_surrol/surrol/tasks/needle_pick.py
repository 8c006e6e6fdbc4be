"""NeedlePick with SurRoL's sizes."""

from surrol.tasks.psm_env import PsmEnv


class NeedlePick(PsmEnv):
    """NeedlePick: observation 19, goal 3."""

    OBS_DIM = 19
