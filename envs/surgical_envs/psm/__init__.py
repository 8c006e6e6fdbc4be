"""The dVRK Patient Side Manipulator: kinematics, the arm, grasping, the robot, the task base, the env and the expert."""

from surgical_envs.psm.arm import Psm
from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert
from surgical_envs.psm.grasp import Grasp
from surgical_envs.psm.robot import PSM1, ArmSetup, PitchMode, PsmRobot, YawMode
from surgical_envs.psm.task import PsmTask, TrayScene

__all__ = [
    "PSM1",
    "SCALING",
    "ArmSetup",
    "ArmTarget",
    "ExpertGains",
    "Grasp",
    "PitchMode",
    "Psm",
    "PsmEnv",
    "PsmRobot",
    "PsmTask",
    "TrayScene",
    "WaypointExpert",
    "YawMode",
]
