"""What every PSM task owns: its objects and fixtures, the goal and its marker, the object observation, the expert.

Observation (the robot's part comes first, see :class:`~surgical_envs.psm.robot.PsmRobot`): with an object, its centre
of mass (3), centre of mass minus each EEF (3 per arm), and per observed waypoint frame its position (3) and Euler
angles (3). Goals are 3-D points in scaled world units; r = success - 1, success within 5 mm (real) unless the task
says otherwise.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from gymnasium import spaces

from surgical_envs.base import GoalTask
from surgical_envs.objects import Marker, RigidObject, Tray
from surgical_envs.psm.expert import WaypointExpert
from surgical_envs.psm.robot import PsmRobot
from surgical_envs.sim import Simulation


def _unbounded(n: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)


class PsmTask(GoalTask):
    """Base of the PSM tasks: the goal marker, the object bookkeeping of a reset, the observation and the expert.

    A task builds its fixtures and objects in its ``__init__`` after this one's (fixtures' bodies in
    ``self.fixtures``, dynamic objects in ``self.objects``, the observed and graspable one in ``self.obj``), and
    implements :meth:`place_objects`, :meth:`sample_goal`, :meth:`achieved_goal`, :meth:`plan` and
    :meth:`lift_reached`.

    :param sim: the world
    :param robot: the arms (the task reads their poses and, for its expert, their workspaces)
    :param obs_frames: waypoint frames of the object in the observation (-1: the object's own pose)
    """

    def __init__(self, sim: Simulation, robot: PsmRobot, obs_frames: tuple[int, ...] = ()):
        super().__init__(distance_threshold=0.005 * robot.scaling)
        self.sim = sim
        self.robot = robot
        self.scaling = robot.scaling
        self.obs_frames = obs_frames
        self.marker = Marker(sim, 0.003 * self.scaling)
        self.goal = np.zeros(3)
        self.obj: RigidObject | None = None
        self.objects: list[RigidObject] = []
        self.fixtures: list[int] = []
        self.expert: WaypointExpert | None = None
        self._settled: list[tuple[tuple[float, ...], tuple[float, ...]]] = []

    @property
    def observation_space(self) -> spaces.Dict:
        n_arms = self.robot.n_arms
        obs_dim = 7 * n_arms + (3 + 3 * n_arms + 6 * len(self.obs_frames) if self.obj is not None else 0)
        return spaces.Dict({"observation": _unbounded(obs_dim), "achieved_goal": _unbounded(3), "desired_goal": _unbounded(3)})

    # ------------------------------------------------------------------------------------------------ episodes
    def place_objects(self, rng: np.random.Generator) -> None:
        """Put the objects at their random start poses."""
        raise NotImplementedError

    def settle(self, held: int | None) -> None:
        """The objects have settled: put them to sleep and remember their poses (for :meth:`restore`).

        :param held: body id of an object held at reset (NeedleRegrasp): it hangs on its weld and would sag if it slept
        """
        for obj in self.objects:
            if obj.body != held:
                obj.sleep()
        self._settled = [obj.com_pose() for obj in self.objects]

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        """The episode's goal (scaled world units), drawn after settling."""
        raise NotImplementedError

    def start(self, rng: np.random.Generator) -> None:
        """Draw the goal from the settled scene and show it."""
        self.goal = self.sample_goal(rng)
        self.marker.place(self.goal)

    def restore(self) -> None:
        """Put the objects back where the episode started, asleep (after a physics failure)."""
        for obj, (pos, orn) in zip(self.objects, self._settled, strict=True):
            obj.set_com_pose(pos, orn)
            obj.sleep()

    def after_restore(self) -> None:
        """Re-create what the episode started with beyond the object poses, once the arms are home again."""

    def objects_sum(self) -> float:
        """Sum of the objects' coordinates: finite only if every one is."""
        return sum(sum(obj.com_pose()[0]) for obj in self.objects)

    def plan(self) -> None:
        """Make the expert's plan from the settled scene and the goal."""
        raise NotImplementedError

    def lift_reached(self, arm_index: int) -> bool:
        """The weld rule: the object is lifted far enough by friction for the holder to weld it."""
        raise NotImplementedError

    # ------------------------------------------------------------------------------------------- observations
    def achieved_goal(self) -> np.ndarray:
        """The point compared with the goal (tip, object centre of mass or waypoint frame)."""
        raise NotImplementedError

    def observe(self, robot_state: list[np.ndarray]) -> dict[str, np.ndarray]:
        """The goal observation from the robot's part (:meth:`PsmRobot.state`) and the task's."""
        parts = list(robot_state)
        if self.obj is not None:
            com, orn = self.obj.com_pose()
            com = np.array(com)
            parts.append(com)
            parts.extend(com - arm.eef_pos for arm in self.robot.arms)
            for frame in self.obs_frames:
                pos, frame_orn = (com, orn) if frame < 0 else self.obj.frame_pose(frame)
                parts.append(np.asarray(pos))
                parts.append(np.asarray(pb.getEulerFromQuaternion(frame_orn)))
        return {
            "observation": np.concatenate(parts).astype(np.float32),
            "achieved_goal": np.asarray(self.achieved_goal(), dtype=np.float32),
            "desired_goal": self.goal.astype(np.float32),
        }

    # -------------------------------------------------------------------------------------------------- expert
    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """SurRoL's scripted expert for this task (plan made at reset)."""
        assert self.expert is not None
        o = np.asarray(obs["observation"], dtype=np.float64)
        n = self.robot.n_arms
        axis = self.robot.rotation.axis
        return self.expert.act([o[7 * i : 7 * i + 3] for i in range(n)], [float(o[7 * i + 3 + axis]) for i in range(n)])


class TrayScene:
    """The tray of NeedleReach, NeedlePick and GauzeRetrieve, and where its object is dropped into it.

    The object's frame origin is dropped at (2.75 + U(-0.05, 0.05), U(-0.05, 0.05), 3.436) scaled; the offsets are
    in scaled units as in SurRoL (1 cm real).

    :param sim: the world
    :param scaling: task scaling S
    :param position: tray frame position (unscaled metres)
    :param pad: whether the tray holds the foam pad
    """

    #: height the object is dropped from (scaled)
    DROP_Z = 3.436

    def __init__(self, sim: Simulation, scaling: float, position: tuple[float, float, float], pad: bool):
        self.scaling = scaling
        self.tray = Tray(sim, scaling, position, pad=pad)

    def drop_position(self, rng: np.random.Generator) -> np.ndarray:
        """Random drop point of the object's frame origin."""
        return np.array([0.55 * self.scaling + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), self.DROP_Z])
