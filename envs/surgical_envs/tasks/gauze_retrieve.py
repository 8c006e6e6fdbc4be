"""GauzeRetrieve-v0: pick the gauze pad out of the tray and bring it to a goal above the tray."""

from __future__ import annotations

import numpy as np

from surgical_envs.objects import Gauze
from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert
from surgical_envs.psm.robot import PsmRobot
from surgical_envs.psm.task import PsmTask, TrayScene
from surgical_envs.sim import Simulation


class GauzeRetrieveTask(PsmTask):
    """The observed waypoint is the gauze's own pose; achieved goal: its centre of mass.

    Scene: tray without pad, gauze dropped with identity orientation. Goal: (2.75 + 0.1 N(0,1), 0.1 N(0,1), 3.626)
    scaled. The weld forms once the gauze is 2.5 mm (real) above its settled height. Expert: above (+14.5 mm), down
    (+9.5 mm), close, lift (+14.5 mm), tip to the goal (gain 0.6).

    :param sim: the world
    :param robot: the arm
    """

    #: tray frame position (unscaled metres)
    TRAY_POSITION = (0.55, 0.0, 0.6781)

    def __init__(self, sim: Simulation, robot: PsmRobot):
        super().__init__(sim, robot, obs_frames=(-1,))
        self.scene = TrayScene(sim, self.scaling, self.TRAY_POSITION, pad=False)
        self.fixtures.append(self.scene.tray.body)
        self.gauze = Gauze(sim, self.scaling)
        self.objects.append(self.gauze)
        self.obj = self.gauze
        self.expert = WaypointExpert(
            self.scaling, ExpertGains(gain=0.6, position_tolerance=1e-4), np.array([0, 0, 0, 0, -0.5])
        )
        self.start_z = 0.0

    def place_objects(self, rng: np.random.Generator) -> None:
        self.gauze.place(self.scene.drop_position(rng), (0.0, 0.0, 0.0, 1.0))

    def settle(self, held: int | None) -> None:
        super().settle(held)
        self.start_z = float(self.gauze.com_pose()[0][2])

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([0.55 * self.scaling + 0.1 * rng.standard_normal(), 0.1 * rng.standard_normal(), 3.626])

    def achieved_goal(self) -> np.ndarray:
        return np.asarray(self.gauze.com_pose()[0])

    def lift_reached(self, arm_index: int) -> bool:
        return float(self.gauze.com_pose()[0][2]) > self.start_z + 0.0025 * self.scaling

    def plan(self) -> None:
        assert self.expert is not None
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


class GauzeRetrieve(PsmEnv):
    """GauzeRetrieve-v0 (SurRoL): one PSM with rotation locked and an active gripper, starting at mid height; see
    :class:`GauzeRetrieveTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(
            lambda sim: PsmRobot(sim, SCALING, lock_rotation=True, start_height="mid"), GauzeRetrieveTask, render_mode
        )
