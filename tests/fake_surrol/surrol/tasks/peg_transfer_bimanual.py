"""BiPegTransfer with SurRoL's sizes."""

from surrol.tasks.psm_env import PsmsEnv


class BiPegTransfer(PsmsEnv):
    """BiPegTransfer: observation 35, goal 3."""

    OBS_DIM = 35
