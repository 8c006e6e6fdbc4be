"""ECMReach: move the endoscope camera to a goal point."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pybullet as pb

from surgical_envs.base import SurgicalGoalEnv
from surgical_envs.ecm import kinematics as kin
from surgical_envs.ecm.arm import DMOVE_STEP
from surgical_envs.ecm.env import ROBOT_STATE_HIGH, ECMEnv
from surgical_envs.ecm.scene import make_marker


class ECMReach(ECMEnv, SurgicalGoalEnv):
    """Bring the camera eye within 5 mm of a goal point (SurRoL's ECMReach).

    * Action (3, 'dmove'): camera-eye displacement in the RCM frame, 10 mm per unit.
    * Observation (6): camera eye in the RCM frame (m) and camera-frame Euler angles there (rad).
    * Achieved goal (3): camera eye, world frame (m). Desired goal (3): uniform in x [0.45, 0.55], y [-0.05, 0.05],
      z [0.60, 0.70] (world, m). Start: eye at (0.50, 0.00, 0.70), no roll.
    * Reward ``success - 1`` with success ``|achieved - desired| < 0.005``; 50 steps per episode.
    * Expert (SurRoL's): servo in the RCM frame, ``d = (g - p) / 0.01`` scaled down to max-norm 1, ``a = 0.2 d``
      (at most 2 mm per step, so the farthest goals are reached only near the end of the 50 steps).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    action_mode: ClassVar[str] = "dmove"
    observation_high: ClassVar[tuple[float, ...]] = ROBOT_STATE_HIGH
    goal_high: ClassVar[tuple[float, ...]] = (2.0, 2.0, 2.0)
    distance_threshold: ClassVar[float] = 0.005
    #: goals are uniform in this box (low corner, high corner; world, m)
    goal_box: ClassVar[tuple[tuple[float, ...], tuple[float, ...]]] = ((0.45, -0.05, 0.60), (0.55, 0.05, 0.70))
    start: ClassVar[tuple[float, float, float]] = (0.50, 0.0, 0.70)
    expert_gain: ClassVar[float] = 0.2

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.goal = np.zeros(3)

    def _build_objects(self) -> None:
        self.marker = make_marker(self.sim, 0.009)

    def _initial_joints(self) -> np.ndarray:
        return np.append(kin.inverse_position(self.ecm.to_rcm(np.array(self.start))), 0.0)

    def _sample_goal(self) -> None:
        self.goal = self.np_random.uniform(*self.goal_box)
        self.sim.call(pb.resetBasePositionAndOrientation, self.marker, self.goal.tolist(), [0.0, 0.0, 0.0, 1.0])

    def _get_obs(self) -> dict[str, np.ndarray]:
        joints = self.ecm.joints()
        return {
            "observation": self.ecm.state(joints).astype(np.float32),
            "achieved_goal": self.ecm.eye_position(joints).astype(np.float32),
            "desired_goal": self.goal.astype(np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Servo the eye to the goal in the RCM frame (see the class docstring)."""
        error = self.ecm.to_rcm(np.asarray(obs["desired_goal"], dtype=np.float64)) - self.ecm.to_rcm(
            np.asarray(obs["achieved_goal"], dtype=np.float64)
        )
        direction = error / DMOVE_STEP
        return (self.expert_gain * direction / max(1.0, float(np.max(np.abs(direction))))).astype(np.float32)
