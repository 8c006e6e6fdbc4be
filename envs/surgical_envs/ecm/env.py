"""The env of every ECM (endoscope camera) task: the ground, the robot, and how robot and task meet.

SurRoL's step timing (0.1 s = 24 physics steps), the reset (back to the scene as built, re-pose, settle 0.25 s) and
the third-person picture, with the endoscope view beside it for tasks about that view. World units are metres.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Protocol

import numpy as np
import pybullet as pb
from gymnasium import spaces

from surgical_envs.base import GoalEnv, SurgicalEnv, Task
from surgical_envs.ecm.robot import EcmRobot
from surgical_envs.ecm.scene import Hideable, make_ground
from surgical_envs.sim import Simulation

#: physics steps of settling after a reset (0.25 s)
SETTLE_STEPS = 60
#: third-person camera: look-at point, distance, yaw and pitch (deg), vertical fov (deg), near, far
VIEW_TARGET = (0.27, -0.20, 0.55)
VIEW_DISTANCE = 1.8
VIEW_YAW_PITCH = (150.0, -30.0)
VIEW_FOV_NEAR_FAR = (45.0, 0.1, 20.0)


def bounded(high: tuple[float, ...]) -> spaces.Box:
    """``Box(-high, high)``: bounds the values can never leave."""
    limit = np.array(high, dtype=np.float32)
    return spaces.Box(-limit, limit, dtype=np.float32)


def goal_space(observation_high: tuple[float, ...], goal_high: tuple[float, ...]) -> spaces.Dict:
    """The ``Dict(observation, achieved_goal, desired_goal)`` space of an ECM goal task."""
    goal = bounded(goal_high)
    return spaces.Dict({"observation": bounded(observation_high), "achieved_goal": goal, "desired_goal": goal})


class EcmTask(Task, Protocol):
    """What an ECM task adds to :class:`~surgical_envs.base.Task`: its part of a reset and of a step."""

    def initial_joints(self, rng: np.random.Generator) -> np.ndarray:
        """ECM joints at the start of an episode."""
        ...

    def place_objects(self, rng: np.random.Generator, seeded: bool) -> None:
        """Place the task's bodies for a new episode (``seeded``: the reset was given a seed)."""
        ...

    def start(self, rng: np.random.Generator) -> None:
        """The scene has settled: draw the goal, put resting bodies to sleep."""
        ...

    def before_action(self) -> None:
        """Just before the robot takes an action."""
        ...

    def after_physics(self) -> None:
        """After the control substeps of a step (moving targets, bodies that left the scene)."""
        ...

    def observe(self) -> Any:
        """The observation of the current state."""
        ...


class EcmEnv(SurgicalEnv):
    """An ECM task: the ground, an :class:`~surgical_envs.ecm.robot.EcmRobot` and an :class:`EcmTask`.

    :param task: builds the task in the world, given the robot and the visibility switch
    :param action_mode: the robot's action mode
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param picture_with_endoscope: append the endoscope view, 480x480, on the right of the picture (SurRoL does so for
        the tracking tasks; MisOrient shows it too, as its goal is the orientation of that view)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        task: Callable[[Simulation, EcmRobot, Hideable], EcmTask],
        action_mode: str,
        render_mode: str | None = None,
        picture_with_endoscope: bool = False,
    ):
        super().__init__(render_mode, substeps=24)
        self.picture_with_endoscope = picture_with_endoscope
        self.hideable = Hideable(self.sim, enabled=not self.sim.gui)
        self.ground = make_ground(self.sim, self.hideable)
        self.robot = EcmRobot(self.sim, self.hideable, action_mode)
        self.task: EcmTask = task(self.sim, self.robot, self.hideable)
        # every reset starts from this snapshot, so an episode never depends on the contacts of the one before
        self._initial_state = self.sim.call(pb.saveState)
        self.action_space = self.robot.action_space
        self.observation_space = self.task.observation_space
        self._view: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def _reset_scene(self, seeded: bool) -> None:
        self.sim.call(pb.restoreState, self._initial_state)
        self.robot.reset(self.task.initial_joints(self.np_random))
        self.task.place_objects(self.np_random, seeded)
        self.sim.step(SETTLE_STEPS)
        self.task.start(self.np_random)

    def _apply_action(self, action: np.ndarray) -> None:
        self.task.before_action()
        self.robot.apply_action(action)

    def _after_physics(self) -> None:
        self.task.after_physics()

    def _get_obs(self) -> Any:
        return self.task.observe()

    def _camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if self._view is None:
            yaw, pitch = VIEW_YAW_PITCH
            fov, near, far = VIEW_FOV_NEAR_FAR
            width, height = self.render_size
            view = pb.computeViewMatrixFromYawPitchRoll(list(VIEW_TARGET), VIEW_DISTANCE, yaw, pitch, 0.0, 2)
            self._view = (view, pb.computeProjectionMatrixFOV(fov, width / height, near, far))
        return self._view

    def _picture(self) -> np.ndarray:
        """The third-person picture, every body shown, with the endoscope view if the task is about it."""
        hidden = self.hideable.show_all()
        rgb = super()._picture()
        if self.picture_with_endoscope:
            endoscope, _ = self.robot.endoscope.render(self.robot.arm.joints(), size=rgb.shape[0], shadow=True)
            rgb = np.concatenate([rgb, endoscope], axis=1)
        self.hideable.hide(hidden)
        return rgb


class EcmGoalEnv(GoalEnv, EcmEnv):
    """An ECM goal task (ECMReach, MisOrient, StaticTrack): an :class:`EcmEnv` whose task is a
    :class:`~surgical_envs.base.GoalTask`, with ``compute_reward`` for HER.

    :param task: builds the goal task in the world, given the robot and the visibility switch
    :param action_mode: the robot's action mode
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param picture_with_endoscope: append the endoscope view to the picture
    """
