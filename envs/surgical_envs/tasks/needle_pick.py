"""NeedlePick-v0: pick the 40 mm needle off the pad and bring its mid-arc point to a goal above the tray."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import pybullet as pb

from surgical_envs.objects import Needle
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert, grasp_yaw
from surgical_envs.psm.tray_task import TrayTask


class NeedleTask(TrayTask):
    """Scene of the needle tasks: table, tray with pad, the needle (arc centre) dropped with yaw U(-90, 90) deg.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    tray_position: ClassVar[tuple[float, float, float]] = (0.55, 0.0, 0.6751)
    tray_pad: ClassVar[bool] = True

    def _make_item(self) -> Needle:
        self.needle = Needle(self.sim, self.scaling)
        return self.needle

    def _place_objects(self) -> None:
        position = self._drop_position()
        yaw = self.np_random.uniform(-math.pi / 2, math.pi / 2)
        self.needle.place(position, pb.getQuaternionFromEuler((0.0, 0.0, yaw)))

    def _mid_arc(self) -> np.ndarray:
        return np.asarray(self.needle.frame_pose(1)[0])


class NeedlePick(NeedleTask):
    """NeedlePick-v0 (SurRoL): yaw mode, gripper active, achieved goal = needle mid-arc waypoint (frame 1).

    Goal: (2.75 + 0.05 N(0,1), 0.05 N(0,1), 3.576) scaled. The weld forms once the mid-arc point is 5 mm (real) above
    its settled height. Expert: above the needle (+14.5 mm) at the grasp yaw, down to +9.5 mm, close, carry the
    mid-arc point to the goal (gain 0.4).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    obs_frames: ClassVar[tuple[int, ...]] = (1,)
    start_height: ClassVar[str] = "mid"

    def _make_expert(self) -> WaypointExpert:
        return WaypointExpert(self.scaling, ExpertGains(gain=0.4, position_tolerance=1e-4), np.array([0, 0, 0, 0, -0.5]))

    def _after_settle(self) -> None:
        self._start_z = float(self._mid_arc()[2])

    def _sample_goal(self) -> np.ndarray:
        rng = self.np_random
        return np.array([0.55 * self.scaling + 0.05 * rng.standard_normal(), 0.05 * rng.standard_normal(), 3.576])

    def _achieved_goal(self) -> np.ndarray:
        return self._mid_arc()

    def _lift_reached(self, arm_index: int) -> bool:
        return float(self._mid_arc()[2]) > self._start_z + 0.005 * self.scaling

    def _plan(self) -> None:
        s = self.scaling
        pos, orn = self.needle.frame_pose(1)
        yaw = grasp_yaw(pb.getEulerFromQuaternion(orn)[2], self.arms[0].euler()[2])
        x, y, z = pos
        self.expert.plan(
            [
                (ArmTarget(np.array([x, y, z + 0.0145 * s]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), -0.5, yaw),),
                (ArmTarget(self.goal + np.array([0.0, 0.0, 0.0102 * s]), -0.5, yaw),),
            ]
        )
