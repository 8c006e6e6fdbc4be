"""StaticTrack: centre a red cube, among 18 distractors, in the endoscope image."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from surgical_envs.base import SurgicalGoalEnv
from surgical_envs.ecm.arm import WZ_LIMIT
from surgical_envs.ecm.camera import CENTROID_LIMIT
from surgical_envs.ecm.env import TrackingEnv


class StaticTrack(TrackingEnv, SurgicalGoalEnv):
    """Bring the target cube's image centroid to the image centre (SurRoL's StaticTrack).

    * Scene: 19 cubes of 0.1 m on the ground, the red target and 18 distractors (nine colours, two each), uniform in
      x [-0.5, 0.5], y [-0.4, 0.4] with random heading, at least 0.15 m apart (rejection sampling). Start joints
      (0, 0, 0.04 m, 0).
    * Action (3, 'cVc'): camera velocity command, see :meth:`surgical_envs.ecm.arm.ECM.cvc`.
    * Observation (10): see :class:`~surgical_envs.ecm.env.TrackingEnv`.
    * Achieved goal (3): ``(c_x, c_y, w_z)``; desired goal ``(0, 0, 0)``. Reward ``success - 1``; 50 steps.
    * Expert: visual servo with dead zone ``|h| < 1`` and output scale 0.8 (SurRoL's), and gain 0.25 instead of
      SurRoL's 0.5. The gain only matters within a few pixels of the centre, where the action is not saturated; there
      0.5 makes the loop gain about 2 (each step overshoots by as much as the error), so the centroid can settle into a
      two-step oscillation of amplitude 0.01-0.015 and 7 % of episodes (200 seeded resets) end just outside the 0.01
      threshold. With 0.25 the final approach is deadbeat; the saturated approach before it is unchanged.

    Success. SurRoL defines a 0.01 threshold for the orientation term but its test compares ``w_z`` with itself, so
    only the centroid counts: success ``|c - g_xy| < 0.01`` (the default here, to keep results comparable). With
    ``orientation_success=True`` the intended rule applies: ``|c - g_xy| < 0.01`` **and** ``|w_z - g_z| < 0.01``.
    Combine it with ``pixel_error_from_centroid=True`` so that ``w_z`` does not depend on whether the expert was called.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
        (see :class:`~surgical_envs.ecm.env.TrackingEnv`)
    :param orientation_success: also require ``|w_z| < 0.01`` for success
    """

    goal_high: ClassVar[tuple[float, ...]] = (CENTROID_LIMIT, CENTROID_LIMIT, WZ_LIMIT)
    distance_threshold: ClassVar[float] = 0.01
    cube_size: ClassVar[float] = 0.1
    servo_gain: ClassVar[float] = 0.25
    servo_dead_zone: ClassVar[float] = 1.0
    servo_scale: ClassVar[float] = 0.8
    start_joints: ClassVar[tuple[float, float, float, float]] = (0.0, 0.0, 0.04, 0.0)

    def __init__(
        self, render_mode: str | None = None, pixel_error_from_centroid: bool = False, orientation_success: bool = False
    ):
        self.orientation_success = bool(orientation_success)
        super().__init__(render_mode, pixel_error_from_centroid)

    def _initial_joints(self) -> np.ndarray:
        return np.array(self.start_joints)

    def _reset_objects(self) -> None:
        self.cubes.scatter(self.np_random, (-0.5, 0.5), (-0.4, 0.4), 0.05, 0.15)

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        success = np.linalg.norm(achieved_goal[..., :2] - desired_goal[..., :2], axis=-1) < self.distance_threshold
        if self.orientation_success:
            success &= np.abs(achieved_goal[..., 2] - desired_goal[..., 2]) < self.distance_threshold
        return success

    def _get_obs(self) -> dict[str, np.ndarray]:
        observation = self._tracking_observation()
        return {
            "observation": observation,
            "achieved_goal": observation[[7, 8, 9]].copy(),
            "desired_goal": np.zeros(3, dtype=np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Visual servo on the centroid (see :class:`~surgical_envs.ecm.env.TrackingEnv`)."""
        return self._servo(np.asarray(obs["observation"]))
