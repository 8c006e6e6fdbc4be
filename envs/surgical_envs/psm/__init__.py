"""The dVRK Patient Side Manipulator: kinematics, the arm, grasping, the scripted expert and the task base."""

from surgical_envs.psm.arm import Psm
from surgical_envs.psm.env import PSM1, ArmSetup, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert
from surgical_envs.psm.grasp import Grasp
from surgical_envs.psm.tray_task import TrayTask

__all__ = ["PSM1", "ArmSetup", "ArmTarget", "ExpertGains", "Grasp", "Psm", "PsmEnv", "TrayTask", "WaypointExpert"]
