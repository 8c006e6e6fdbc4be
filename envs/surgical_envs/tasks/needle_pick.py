"""NeedlePick-v0: pick the 40 mm needle off the pad and bring its mid-arc point to a goal above the tray."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from surgical_envs.objects import Needle
from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert, grasp_yaw
from surgical_envs.psm.robot import PsmRobot
from surgical_envs.psm.task import PsmTask, TrayScene
from surgical_envs.sim import Simulation


class NeedleTray:
    """Scene of the needle tasks: the tray with its pad and the needle (arc centre) dropped with yaw U(-90, 90) deg.

    :param sim: the world
    :param scaling: task scaling S
    """

    #: tray frame position (unscaled metres)
    TRAY_POSITION = (0.55, 0.0, 0.6751)

    def __init__(self, sim: Simulation, scaling: float):
        self.scene = TrayScene(sim, scaling, self.TRAY_POSITION, pad=True)
        self.needle = Needle(sim, scaling)

    def place(self, rng: np.random.Generator) -> None:
        """Drop the needle into the tray."""
        position = self.scene.drop_position(rng)
        yaw = rng.uniform(-math.pi / 2, math.pi / 2)
        self.needle.place(position, pb.getQuaternionFromEuler((0.0, 0.0, yaw)))

    def mid_arc(self) -> np.ndarray:
        """World position of the needle's mid-arc waypoint (frame 1)."""
        return np.asarray(self.needle.frame_pose(1)[0])


class NeedlePickTask(PsmTask):
    """Achieved goal: the needle's mid-arc waypoint (frame 1), also the observed frame.

    Goal: (2.75 + 0.05 N(0,1), 0.05 N(0,1), 3.576) scaled. The weld forms once the mid-arc point is 5 mm (real) above
    its settled height. Expert: above the needle (+14.5 mm) at the grasp yaw, down to +9.5 mm, close, carry the
    mid-arc point to the goal (gain 0.4).

    :param sim: the world
    :param robot: the arm
    """

    def __init__(self, sim: Simulation, robot: PsmRobot):
        super().__init__(sim, robot, obs_frames=(1,))
        self.scene = NeedleTray(sim, self.scaling)
        self.needle = self.scene.needle
        self.fixtures.append(self.scene.scene.tray.body)
        self.objects.append(self.needle)
        self.obj = self.needle
        self.expert = WaypointExpert(
            self.scaling, ExpertGains(gain=0.4, position_tolerance=1e-4), np.array([0, 0, 0, 0, -0.5])
        )
        self.start_z = 0.0

    def place_objects(self, rng: np.random.Generator) -> None:
        self.scene.place(rng)

    def settle(self, held: int | None) -> None:
        super().settle(held)
        self.start_z = float(self.scene.mid_arc()[2])

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([0.55 * self.scaling + 0.05 * rng.standard_normal(), 0.05 * rng.standard_normal(), 3.576])

    def achieved_goal(self) -> np.ndarray:
        return self.scene.mid_arc()

    def lift_reached(self, arm_index: int) -> bool:
        return float(self.scene.mid_arc()[2]) > self.start_z + 0.005 * self.scaling

    def plan(self) -> None:
        assert self.expert is not None
        s = self.scaling
        pos, orn = self.needle.frame_pose(1)
        yaw = grasp_yaw(pb.getEulerFromQuaternion(orn)[2], self.robot.arms[0].euler()[2])
        x, y, z = pos
        self.expert.plan(
            [
                (ArmTarget(np.array([x, y, z + 0.0145 * s]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), -0.5, yaw),),
                (ArmTarget(self.goal + np.array([0.0, 0.0, 0.0102 * s]), -0.5, yaw),),
            ]
        )


class NeedlePick(PsmEnv):
    """NeedlePick-v0 (SurRoL): one PSM in yaw mode with an active gripper, starting at mid height; see
    :class:`NeedlePickTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(lambda sim: PsmRobot(sim, SCALING, start_height="mid"), NeedlePickTask, render_mode)
