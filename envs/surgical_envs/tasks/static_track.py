"""StaticTrack: centre a red cube, among 18 distractors, in the endoscope image."""

from __future__ import annotations

import numpy as np

from surgical_envs.base import GoalTask
from surgical_envs.ecm.arm import WZ_LIMIT
from surgical_envs.ecm.camera import CENTROID_LIMIT
from surgical_envs.ecm.env import EcmGoalEnv, goal_space
from surgical_envs.ecm.robot import EcmRobot
from surgical_envs.ecm.scene import Hideable
from surgical_envs.ecm.tracking import OBSERVATION_HIGH, Servo, Tracking
from surgical_envs.sim import Simulation


class StaticTrackTask(GoalTask):
    """Bring the target cube's image centroid to the image centre (SurRoL's StaticTrack).

    * Scene: 19 cubes of 0.1 m on the ground, the red target and 18 distractors (nine colours, two each), uniform in
      x [-0.5, 0.5], y [-0.4, 0.4] with random heading, at least 0.15 m apart (rejection sampling). Start joints
      (0, 0, 0.04 m, 0).
    * Observation (10): see :mod:`surgical_envs.ecm.tracking`.
    * Achieved goal (3): ``(c_x, c_y, w_z)``; desired goal ``(0, 0, 0)``. Reward ``success - 1``.
    * Expert: visual servo with dead zone ``|h| < 1`` and output scale 0.8 (SurRoL's), and gain 0.25 instead of
      SurRoL's 0.5. The gain only matters within a few pixels of the centre, where the action is not saturated; there
      0.5 makes the loop gain about 2 (each step overshoots by as much as the error), so the centroid can settle into a
      two-step oscillation of amplitude 0.01-0.015 and 7 % of episodes (200 seeded resets) end just outside the 0.01
      threshold. With 0.25 the final approach is deadbeat; the saturated approach before it is unchanged.

    Success. SurRoL defines a 0.01 threshold for the orientation term but its test compares ``w_z`` with itself, so
    only the centroid counts: success ``|c - g_xy| < 0.01`` (the default here, to keep results comparable). With
    ``orientation_success=True`` the intended rule applies: ``|c - g_xy| < 0.01`` **and** ``|w_z - g_z| < 0.01``.
    Combine it with ``pixel_error_from_centroid=True`` so that ``w_z`` does not depend on whether the expert was called.

    :param sim: the world
    :param robot: the ECM ('cVc')
    :param hideable: visibility switch the cubes register with
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
    :param orientation_success: also require ``|w_z| < 0.01`` for success
    """

    START_JOINTS = (0.0, 0.0, 0.04, 0.0)

    def __init__(
        self,
        sim: Simulation,
        robot: EcmRobot,
        hideable: Hideable,
        pixel_error_from_centroid: bool = False,
        orientation_success: bool = False,
    ):
        super().__init__(distance_threshold=0.01)
        self.orientation_success = bool(orientation_success)
        servo = Servo(gain=0.25, dead_zone=1.0, scale=0.8)
        self.tracking = Tracking(sim, robot, hideable, 0.1, servo, pixel_error_from_centroid)
        self.cubes = self.tracking.cubes
        self.observation_space = goal_space(OBSERVATION_HIGH, (CENTROID_LIMIT, CENTROID_LIMIT, WZ_LIMIT))

    def initial_joints(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(self.START_JOINTS)

    def place_objects(self, rng: np.random.Generator, seeded: bool) -> None:
        self.cubes.scatter(rng, (-0.5, 0.5), (-0.4, 0.4), 0.05, 0.15)

    def start(self, rng: np.random.Generator) -> None:
        """The goal is always the image centre; the settled cubes go to sleep."""
        self.cubes.rest()

    def before_action(self) -> None:
        self.tracking.before_action()

    def after_physics(self) -> None:
        self.cubes.recover()

    def is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        success = np.linalg.norm(achieved_goal[..., :2] - desired_goal[..., :2], axis=-1) < self.distance_threshold
        if self.orientation_success:
            success &= np.abs(achieved_goal[..., 2] - desired_goal[..., 2]) < self.distance_threshold
        return success

    def observe(self) -> dict[str, np.ndarray]:
        observation = self.tracking.observe()
        return {
            "observation": observation,
            "achieved_goal": observation[[7, 8, 9]].copy(),
            "desired_goal": np.zeros(3, dtype=np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Visual servo on the centroid (see :mod:`surgical_envs.ecm.tracking`)."""
        return self.tracking.expert_action(np.asarray(obs["observation"]))


class StaticTrack(EcmGoalEnv):
    """StaticTrack-v0: the ECM in 'cVc' mode (camera velocity command, see :meth:`surgical_envs.ecm.arm.ECM.cvc`);
    see :class:`StaticTrackTask`. 50 steps per episode.

    :param render_mode: ``None``, ``"rgb_array"`` (the picture shows the endoscope view on the right) or ``"human"``
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
    :param orientation_success: also require ``|w_z| < 0.01`` for success
    """

    def __init__(
        self, render_mode: str | None = None, pixel_error_from_centroid: bool = False, orientation_success: bool = False
    ):
        def task(sim: Simulation, robot: EcmRobot, hideable: Hideable) -> StaticTrackTask:
            return StaticTrackTask(sim, robot, hideable, pixel_error_from_centroid, orientation_success)

        super().__init__(task, "cVc", render_mode, picture_with_endoscope=True)
