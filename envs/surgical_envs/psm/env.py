"""The env of every PSM task, for one arm or two: the fixed scene, and how robot and task meet in a reset and a step.

Physics: PyBullet defaults (1/240 s, 50 solver iterations), 48 physics steps per env step, 60 settling steps at reset.
Two choices differ from SurRoL without changing what an episode does: objects are put to sleep once they have settled
(Bullet wakes them on contact; one held at reset stays awake), and the tool links pass through the fixtures (the arm's
motors win against them in SurRoL as well; see :meth:`surgical_envs.psm.arm.Psm.ignore_collisions_with`).

A non-finite physics state puts arms and objects back where the episode started; the step that found it returns a
finite observation, ``truncated=True`` and ``info["physics_failure"] = True``, and stepping on continues from there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pybullet as pb
from gymnasium import spaces

from surgical_envs.base import GoalEnv, SurgicalEnv
from surgical_envs.objects import Plane, Table
from surgical_envs.psm.robot import PSM1, PSM2_BASE, ArmSetup, PsmRobot, euler_rotation, tool_down, two_arms, wrap
from surgical_envs.psm.task import PsmTask
from surgical_envs.sim import Simulation

# the arm set-ups and rotation helpers lived here before the robot had its own module: their import path stays
__all__ = [
    "PSM1",
    "PSM2_BASE",
    "SCALING",
    "SETTLE_STEPS",
    "ArmSetup",
    "PsmEnv",
    "euler_rotation",
    "tool_down",
    "two_arms",
    "wrap",
]

#: task scaling S of every PSM task
SCALING = 5.0
#: physics steps of settling after the objects are placed (0.25 s)
SETTLE_STEPS = 60


class PsmEnv(GoalEnv, SurgicalEnv):
    """A PSM task: the ground, the table, the arms (:class:`PsmRobot`) and a :class:`PsmTask`.

    :param robot: builds the arms in the world (after the table, before the task's bodies)
    :param task: builds the task in the world, given the arms
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(
        self,
        robot: Callable[[Simulation], PsmRobot],
        task: Callable[[Simulation, PsmRobot], PsmTask],
        render_mode: str | None = None,
    ):
        super().__init__(render_mode=render_mode, substeps=48)
        self.plane = Plane(self.sim)
        self.table = Table(self.sim, SCALING)
        self.robot = robot(self.sim)
        self.task: PsmTask = task(self.sim, self.robot)
        if self.task.obj is not None:
            self.robot.hold(self.task.obj.body)
        self.fixtures = [self.plane.body, self.table.body, *self.task.fixtures]
        self.robot.ignore_collisions_with(self.fixtures)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5 * self.robot.n_arms,), dtype=np.float32)
        self.observation_space = self.task.observation_space
        s = SCALING
        # SurRoL's third-person camera: look-at point, distance, yaw, pitch (degrees)
        target, dist, yaw, pitch = (-0.05 * s, 0.0, 0.375 * s), 0.81 * s, 90.0, -30.0
        self._view = pb.computeViewMatrixFromYawPitchRoll(target, dist, yaw, pitch, 0.0, 2)
        w, h = self.render_size
        self._projection = pb.computeProjectionMatrixFOV(45.0, w / h, 0.1, 20.0)
        self._safe = True

    # ------------------------------------------------------------------------------------------------ episodes
    def _reset_scene(self, seeded: bool) -> None:
        self.robot.release()
        self.robot.home()
        self.task.place_objects(self.np_random)
        self.sim.step(SETTLE_STEPS)
        self.task.settle(held=self.robot.held_body())
        self.task.start(self.np_random)
        self._read_state()
        self._safe = True
        self.task.plan()

    def _read_state(self) -> None:
        """Read the arms and check that the simulation is still finite (see :meth:`_recover`)."""
        self.robot.read()
        if not math.isfinite(self.robot.eef_sum() + self.task.objects_sum()):
            self._recover()

    def _recover(self) -> None:
        """A physics blow-up (non-finite state): put arms and objects back where the episode started, end it."""
        self.robot.release()
        self.task.restore()
        self.robot.reset_bases()
        self.robot.home()
        self.robot.read()
        self._safe = False
        self.task.after_restore()

    # ---------------------------------------------------------------------------------------------------- steps
    def _apply_action(self, action: np.ndarray) -> None:
        self.robot.apply_action(action)

    def _after_physics(self) -> None:
        self._read_state()
        if self._safe:
            self.robot.update_grasp(self.task.lift_reached)

    def _truncated(self) -> bool:
        return not self._safe

    def _get_obs(self) -> dict[str, np.ndarray]:
        return self.task.observe(self.robot.state())

    def _evaluate(self, obs: dict[str, np.ndarray]) -> tuple[float, bool, dict[str, Any]]:
        reward, terminated, info = self.task.evaluate(obs)
        if not self._safe:
            info["physics_failure"] = True
        return reward, terminated, info

    def _camera(self) -> tuple[list[float], list[float]]:
        return list(self._view), list(self._projection)
