"""ECM tasks: camera motions in metres (unscaled), 0.1 s per step."""

from surrol.gym.surrol_env import GoalTask


class EcmEnv(GoalTask):
    """The endoscope arm."""

    OBS_DIM = 6
    LOW = (0.45, -0.05, 0.60)
    HIGH = (0.55, 0.05, 0.70)
    STEP = 0.01
    DISTANCE_THRESHOLD = 0.005

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self._duration = 0.1
