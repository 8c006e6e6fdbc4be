"""NeedleReach-v0: bring the jaw tip 5 mm (real) above the needle's mid-arc point."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from surgical_envs.tasks.needle_pick import NeedleTask


class NeedleReach(NeedleTask):
    """NeedleReach-v0 (SurRoL): no rotation, jaw always closed, observation = robot state only (7).

    Achieved goal: the jaw tip. Goal: needle mid-arc waypoint + (0, 0, 0.005 S). Expert (SurRoL's own rule, without the
    division by S the other experts have): d = (g - tip) / 0.01, zero inside |d| < 1.5, divided by max|d| above 1,
    action (0.3 d, 0, 0).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    lock_rotation: ClassVar[bool] = True
    block_gripper: ClassVar[bool] = True
    has_object: ClassVar[bool] = False

    def _make_expert(self) -> None:
        return None

    def _sample_goal(self) -> np.ndarray:
        return self._mid_arc() + np.array([0.0, 0.0, 0.005 * self.scaling])

    def _achieved_goal(self) -> np.ndarray:
        return self.arms[0].tip_position()

    def _plan(self) -> None:
        """No plan: the expert reacts to the goal and the tip."""

    def _lift_reached(self, arm_index: int) -> bool:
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
