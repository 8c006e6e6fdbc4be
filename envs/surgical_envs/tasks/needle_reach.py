"""NeedleReach-v0: bring the jaw tip 5 mm (real) above the needle's mid-arc point."""

from __future__ import annotations

import numpy as np

from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.robot import PsmRobot
from surgical_envs.psm.task import PsmTask
from surgical_envs.sim import Simulation
from surgical_envs.tasks.needle_pick import NeedleTray


class NeedleReachTask(PsmTask):
    """Observation = robot state only (7); achieved goal: the jaw tip; goal: needle mid-arc waypoint + (0, 0, 0.005 S).

    Expert (SurRoL's own rule, without the division by S the other experts have): d = (g - tip) / 0.01, zero inside
    |d| < 1.5, divided by max|d| above 1, action (0.3 d, 0, 0).

    :param sim: the world
    :param robot: the arm
    """

    def __init__(self, sim: Simulation, robot: PsmRobot):
        super().__init__(sim, robot)
        self.scene = NeedleTray(sim, self.scaling)
        self.fixtures.append(self.scene.scene.tray.body)
        self.objects.append(self.scene.needle)

    def place_objects(self, rng: np.random.Generator) -> None:
        self.scene.place(rng)

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        return self.scene.mid_arc() + np.array([0.0, 0.0, 0.005 * self.scaling])

    def achieved_goal(self) -> np.ndarray:
        return self.robot.arms[0].tip_position()

    def plan(self) -> None:
        """No plan: the expert reacts to the goal and the tip."""

    def lift_reached(self, arm_index: int) -> bool:
        return False

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """SurRoL's reach rule (see the class docstring)."""
        d = (np.asarray(obs["desired_goal"], dtype=np.float64) - np.asarray(obs["achieved_goal"], dtype=np.float64)) / 0.01
        if np.linalg.norm(d) < 1.5:
            d = np.zeros(3)
        largest = float(np.max(np.abs(d)))
        if largest > 1.0:
            d = d / largest
        return np.array([*(0.3 * d), 0.0, 0.0])


class NeedleReach(PsmEnv):
    """NeedleReach-v0 (SurRoL): one PSM with rotation locked and the jaw always closed; see :class:`NeedleReachTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(
            lambda sim: PsmRobot(sim, SCALING, lock_rotation=True, block_gripper=True), NeedleReachTask, render_mode
        )
