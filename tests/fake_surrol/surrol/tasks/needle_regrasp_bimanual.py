"""NeedleRegrasp with SurRoL's sizes."""

from surrol.tasks.psm_env import PsmsEnv


class NeedleRegrasp(PsmsEnv):
    """NeedleRegrasp: observation 35, goal 3."""

    OBS_DIM = 35
