"""PSM tasks: 5 actions per arm (dx, dy, dz, d-rot, jaw), positions in 5x-scaled world units, 0.2 s per step."""

from surrol.gym.surrol_env import GoalTask


class PsmEnv(GoalTask):
    """One PSM arm."""

    ACTION_SIZE = 5
    JAW = 4


class PsmsEnv(GoalTask):
    """Two PSM arms (bimanual)."""

    ACTION_SIZE = 10
    OBS_DIM = 35
    JAW = 4
