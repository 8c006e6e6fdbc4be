"""ECMReach: move the endoscope camera to a goal point."""

from __future__ import annotations

import numpy as np

from surgical_envs.base import GoalTask
from surgical_envs.ecm import kinematics as kin
from surgical_envs.ecm.arm import DMOVE_STEP
from surgical_envs.ecm.env import EcmGoalEnv, goal_space
from surgical_envs.ecm.robot import ROBOT_STATE_HIGH, EcmRobot
from surgical_envs.ecm.scene import Hideable
from surgical_envs.objects import Marker
from surgical_envs.sim import Simulation


class ECMReachTask(GoalTask):
    """Bring the camera eye within 5 mm of a goal point (SurRoL's ECMReach).

    * Observation (6): camera eye in the RCM frame (m) and camera-frame Euler angles there (rad).
    * Achieved goal (3): camera eye, world frame (m). Desired goal (3): uniform in x [0.45, 0.55], y [-0.05, 0.05],
      z [0.60, 0.70] (world, m). Start: eye at (0.50, 0.00, 0.70), no roll.
    * Reward ``success - 1`` with success ``|achieved - desired| < 0.005``.
    * Expert (SurRoL's): servo in the RCM frame, ``d = (g - p) / 0.01`` scaled down to max-norm 1, ``a = 0.2 d``
      (at most 2 mm per step, so the farthest goals are reached only near the end of the 50 steps).

    :param sim: the world
    :param robot: the ECM ('dmove')
    :param hideable: visibility switch of the scene (the task adds nothing hideable)
    """

    #: goals are uniform in this box (low corner, high corner; world, m)
    GOAL_BOX = ((0.45, -0.05, 0.60), (0.55, 0.05, 0.70))
    START = (0.50, 0.0, 0.70)
    EXPERT_GAIN = 0.2

    def __init__(self, sim: Simulation, robot: EcmRobot, hideable: Hideable):
        super().__init__(distance_threshold=0.005)
        self.arm = robot.arm
        self.marker = Marker(sim, 0.009, position=(0.0, 0.0, -1.0))
        self.observation_space = goal_space(ROBOT_STATE_HIGH, (2.0, 2.0, 2.0))
        self.goal = np.zeros(3)

    def initial_joints(self, rng: np.random.Generator) -> np.ndarray:
        return np.append(kin.inverse_position(self.arm.to_rcm(np.array(self.START))), 0.0)

    def place_objects(self, rng: np.random.Generator, seeded: bool) -> None:
        """Nothing to place: the marker moves with the goal."""

    def start(self, rng: np.random.Generator) -> None:
        self.goal = rng.uniform(*self.GOAL_BOX)
        self.marker.place(self.goal)

    def before_action(self) -> None:
        """Nothing to prepare."""

    def after_physics(self) -> None:
        """Nothing moves by itself."""

    def observe(self) -> dict[str, np.ndarray]:
        joints = self.arm.joints()
        return {
            "observation": self.arm.state(joints).astype(np.float32),
            "achieved_goal": self.arm.eye_position(joints).astype(np.float32),
            "desired_goal": self.goal.astype(np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Servo the eye to the goal in the RCM frame (see the class docstring)."""
        error = self.arm.to_rcm(np.asarray(obs["desired_goal"], dtype=np.float64)) - self.arm.to_rcm(
            np.asarray(obs["achieved_goal"], dtype=np.float64)
        )
        direction = error / DMOVE_STEP
        return (self.EXPERT_GAIN * direction / max(1.0, float(np.max(np.abs(direction))))).astype(np.float32)


class ECMReach(EcmGoalEnv):
    """ECMReach-v0: the ECM in 'dmove' mode (camera-eye displacement in the RCM frame, 10 mm per unit); see
    :class:`ECMReachTask`. 50 steps per episode.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(ECMReachTask, "dmove", render_mode)
