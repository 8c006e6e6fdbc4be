"""GauzeRetrieve with SurRoL's sizes."""

from surrol.tasks.psm_env import PsmEnv


class GauzeRetrieve(PsmEnv):
    """GauzeRetrieve: observation 19, goal 3."""

    OBS_DIM = 19
