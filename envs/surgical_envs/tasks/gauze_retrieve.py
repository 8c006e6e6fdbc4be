"""GauzeRetrieve-v0: pick the gauze pad out of the tray and bring it to a goal above the tray."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from surgical_envs.objects import Gauze
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert
from surgical_envs.psm.tray_task import TrayTask


class GauzeRetrieve(TrayTask):
    """GauzeRetrieve-v0 (SurRoL): no rotation, gripper active; the observed waypoint is the gauze's own pose.

    Scene: table, tray without pad, gauze dropped with identity orientation. Goal: (2.75 + 0.1 N(0,1), 0.1 N(0,1),
    3.626) scaled. The weld forms once the gauze is 2.5 mm (real) above its settled height. Expert: above (+14.5 mm),
    down (+9.5 mm), close, lift (+14.5 mm), tip to the goal (gain 0.6).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    lock_rotation: ClassVar[bool] = True
    obs_frames: ClassVar[tuple[int, ...]] = (-1,)
    start_height: ClassVar[str] = "mid"
    tray_position: ClassVar[tuple[float, float, float]] = (0.55, 0.0, 0.6781)
    tray_pad: ClassVar[bool] = False

    def _make_item(self) -> Gauze:
        self.gauze = Gauze(self.sim, self.scaling)
        return self.gauze

    def _make_expert(self) -> WaypointExpert:
        return WaypointExpert(self.scaling, ExpertGains(gain=0.6, position_tolerance=1e-4), np.array([0, 0, 0, 0, -0.5]))

    def _place_objects(self) -> None:
        self.gauze.place(self._drop_position(), (0.0, 0.0, 0.0, 1.0))

    def _after_settle(self) -> None:
        self._start_z = float(self.gauze.com_pose()[0][2])

    def _sample_goal(self) -> np.ndarray:
        rng = self.np_random
        return np.array([0.55 * self.scaling + 0.1 * rng.standard_normal(), 0.1 * rng.standard_normal(), 3.626])

    def _achieved_goal(self) -> np.ndarray:
        return np.asarray(self.gauze.com_pose()[0])

    def _lift_reached(self, arm_index: int) -> bool:
        return float(self.gauze.com_pose()[0][2]) > self._start_z + 0.0025 * self.scaling

    def _plan(self) -> None:
        s = self.scaling
        x, y, z = self.gauze.com_pose()[0]
        self.expert.plan(
            [
                (ArmTarget(np.array([x, y, z + (0.0095 + 0.005) * s]), 0.5),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), 0.5),),
                (ArmTarget(np.array([x, y, z + 0.0095 * s]), -0.5),),
                (ArmTarget(np.array([x, y, z + 0.0145 * s]), -0.5),),
                (ArmTarget(self.goal + np.array([0.0, 0.0, 0.0102 * s]), -0.5),),
            ]
        )
