"""Base of every PSM task, for one arm or two: scene, action semantics, grasping, observations, expert.

Action (5 per arm; ``a[0:5]`` drives PSM1, ``a[5:10]`` PSM2, processed in that order within a step):

1. EEF target = current EEF position + 0.01 S a[0:3] (at most 1 cm real per step), clipped to the motion box
   (workspace W enlarged by 0.02 scaled units in x and y and 0.08 above);
2. orientation (yaw mode): roll -90 deg and pitch 0 are forced (tool pointing down), yaw += 30 deg a[3], wrapped
   (NeedleRegrasp's pitch mode turns the pitch instead, see its class);
3. analytic IK; a solution outside the software joint limits drops the move for this step;
4. jaw: a[4] < 0 closes (and tries to grasp), a[4] >= 0 opens to 40 deg (and releases).

Tasks with ``lock_rotation`` force a[3] = 0, tasks with ``block_gripper`` force a[4] = -1 and never grasp.

Observation: per arm EEF position (3, scaled world units), EEF Euler angles (3), jaw opening (1); with an object then
its centre of mass (3), centre of mass minus each EEF (3 per arm), and per observed waypoint frame its position (3) and
Euler angles (3). Goals are 3-D points in scaled world units; r = success - 1.

Workspace: SurRoL's single-arm tasks all read the base class's workspace constant, not their own, so every single-arm
task here uses x [0.50, 0.60], y [-0.05, 0.05], z [0.675, 0.745] m (+10.2 mm on z for the tip, times S).

Physics: PyBullet defaults (1/240 s, 50 solver iterations), 48 physics steps per env step, 60 settling steps at reset.
Two choices differ from SurRoL without changing what an episode does: objects are put to sleep once they have settled
(Bullet wakes them on contact; one held at reset stays awake), and the tool links pass through the fixtures (the arm's
motors win against them in SurRoL as well; see :meth:`surgical_envs.psm.arm.Psm.ignore_collisions_with`).

Bimanual tasks (NeedleRegrasp, BiPegTransfer) use two :class:`ArmSetup` entries from :func:`two_arms` (PSM2 stands at
(0.05, -0.24, 0.8524) m, yaw -70 deg) with their own workspaces, ``obs_frames`` with two frames, waypoints of two
:class:`~surgical_envs.psm.expert.ArmTarget` each and, for NeedleRegrasp's pitch mode, their own
:meth:`PsmEnv._target_rotation` and ``rotation_axis``. The rest handles any number of arms: the action is split per
arm and processed PSM1 first, the grasp holder is one value shared by all arms (so a hand-over is "holder opens, then
the other arm's close activates", in one step when PSM1 is the one that opens), and the observation holds each arm's
state and each arm's offset to the object. The two arms' tools collide with each other, as in SurRoL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pybullet as pb
from gymnasium import spaces

from surgical_envs.base import SurgicalGoalEnv
from surgical_envs.objects import Marker, Plane, RigidObject, Table
from surgical_envs.psm.arm import JAW_OPEN, Psm
from surgical_envs.psm.expert import WaypointExpert
from surgical_envs.psm.grasp import Grasp
from surgical_envs.psm.kinematics import YAW_TO_TIP

#: SurRoL's base-class workspace, read by every single-arm task (unscaled metres, tip coordinates)
WORKSPACE_SINGLE = np.array([[0.50, 0.60], [-0.05, 0.05], [0.675, 0.745]])
#: motion-clip margins (scaled units, not multiplied by S: SurRoL writes them that way)
MOTION_MARGIN_LOW = np.array([0.02, 0.02, 0.0])
MOTION_MARGIN_HIGH = np.array([0.02, 0.02, 0.08])
#: physics steps of settling after the objects are placed (0.25 s)
SETTLE_STEPS = 60
#: yaw change per unit of a[3]
YAW_STEP = math.radians(30)


@dataclass(frozen=True)
class ArmSetup:
    """Where an arm stands and where its EEF may go.

    :param position: base position, unscaled metres
    :param yaw: base rotation about world z (rad)
    :param workspace: (3, 2) tip workspace limits, unscaled metres
    """

    position: tuple[float, float, float]
    yaw: float
    workspace: np.ndarray


PSM1 = ArmSetup((0.05, 0.24, 0.8524), math.radians(-110), WORKSPACE_SINGLE)
#: PSM2's base in the bimanual tasks: position (unscaled metres) and yaw
PSM2_BASE = ((0.05, -0.24, 0.8524), math.radians(-70))


def two_arms(workspace1: np.ndarray, workspace2: np.ndarray) -> tuple[ArmSetup, ArmSetup]:
    """PSM1 and PSM2 at SurRoL's bimanual base poses, with their tip workspaces (unscaled metres, (3, 2))."""
    return ArmSetup(PSM1.position, PSM1.yaw, workspace1), ArmSetup(*PSM2_BASE, workspace2)


def euler_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix of extrinsic X-Y-Z Euler angles (PyBullet's convention): Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def tool_down(yaw: float) -> np.ndarray:
    """Rotation with Euler angles (-90 deg, 0, yaw): jaw pointing straight down, yaw about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, -s], [s, 0.0, c], [0.0, -1.0, 0.0]])


def _unbounded(n: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)


def wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.remainder(angle, 2.0 * math.pi)


class PsmEnv(SurgicalGoalEnv):
    """Common mechanics of the PSM tasks (see the module docstring).

    Subclasses build their objects in :meth:`_build_objects`, place them in :meth:`_place_objects`, and define
    :meth:`_sample_goal`, :meth:`_achieved_goal`, :meth:`_plan` (the expert's waypoints) and, for grasping tasks,
    :meth:`_lift_reached`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    #: task scaling S
    scaling: ClassVar[float] = 5.0
    #: the arms, PSM1 first
    arms_setup: ClassVar[tuple[ArmSetup, ...]] = (PSM1,)
    #: force a[3] = 0 (no rotation)
    lock_rotation: ClassVar[bool] = False
    #: force a[4] = -1 (jaw always closed, no grasping)
    block_gripper: ClassVar[bool] = False
    #: whether the observation holds an object (SurRoL's ``has_object``)
    has_object: ClassVar[bool] = True
    #: waypoint frames of the object in the observation (-1: the object's own pose)
    obs_frames: ClassVar[tuple[int, ...]] = ()
    #: initial EEF height: "max" or "mid" of the workspace
    start_height: ClassVar[str] = "max"
    #: index of the EEF Euler angle that a[3] turns (2: yaw; NeedleRegrasp's pitch mode: 1), read by the expert
    rotation_axis: ClassVar[int] = 2

    distance_threshold = 0.005 * scaling

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        n_arms = len(self.arms)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5 * n_arms,), dtype=np.float32)
        obs_dim = 7 * n_arms + (3 + 3 * n_arms + 6 * len(self.obs_frames) if self.obj is not None else 0)
        self.observation_space = spaces.Dict(
            {"observation": _unbounded(obs_dim), "achieved_goal": _unbounded(3), "desired_goal": _unbounded(3)}
        )
        self.goal = np.zeros(3)
        s = self.scaling
        # SurRoL's third-person camera: look-at point, distance, yaw, pitch (degrees)
        target, dist, yaw, pitch = (-0.05 * s, 0.0, 0.375 * s), 0.81 * s, 90.0, -30.0
        self._view = pb.computeViewMatrixFromYawPitchRoll(target, dist, yaw, pitch, 0.0, 2)
        w, h = self.render_size
        self._projection = pb.computeProjectionMatrixFOV(45.0, w / h, 0.1, 20.0)
        self._settled: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
        self._safe = True

    # ---------------------------------------------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        s = self.scaling
        self.plane = Plane(self.sim)
        self.table = Table(self.sim, s)
        self.arms = [Psm(self.sim, s, setup.position, setup.yaw) for setup in self.arms_setup]
        # workspace of the EEF: tip limits raised by the tip offset, scaled
        tip = np.array([0.0, 0.0, YAW_TO_TIP])
        self.workspaces = [(setup.workspace + tip[:, None]) * s for setup in self.arms_setup]
        self.motion_boxes = [(w[:, 0] - MOTION_MARGIN_LOW, w[:, 1] + MOTION_MARGIN_HIGH) for w in self.workspaces]
        self._initial_q: list[np.ndarray] = []
        for i, arm in enumerate(self.arms):
            q = arm.ik(self._initial_eef(i), self._initial_rotation(i))
            if q is None:
                raise ValueError(f"{type(self).__name__}: initial EEF pose of arm {i} is out of reach")
            self._initial_q.append(q)
        self.marker = Marker(self.sim, 0.003 * s)
        self.obj: RigidObject | None = None
        self.objects: list[RigidObject] = []
        self.fixtures: list[int] = [self.plane.body, self.table.body]
        self._build_objects()
        self.grasp = Grasp(self.sim, self.arms, self.obj.body) if self.obj is not None and not self.block_gripper else None
        self.expert = self._make_expert()
        for arm in self.arms:
            for fixture in self.fixtures:
                arm.ignore_collisions_with(fixture)

    def _build_objects(self) -> None:
        """Create the task's fixtures and objects once: list the fixtures' bodies in ``self.fixtures``, the dynamic
        objects in ``self.objects``, and set ``self.obj`` to the observed, graspable one (if ``has_object``)."""
        raise NotImplementedError

    def _make_expert(self) -> WaypointExpert | None:
        """The task's waypoint expert (``None`` for experts with their own rule)."""
        raise NotImplementedError

    def _initial_eef(self, arm_index: int) -> np.ndarray:
        """Initial EEF position: (x min, y max for PSM1 / y min for PSM2, z max or mid) of the arm's workspace."""
        w = self.workspaces[arm_index]
        z = w[2, 1] if self.start_height == "max" else 0.5 * (w[2, 0] + w[2, 1])
        return np.array([w[0, 0], w[1, 1] if arm_index == 0 else w[1, 0], z])

    def _initial_rotation(self, arm_index: int) -> np.ndarray:
        """Initial EEF orientation: tool pointing down, yaw 90 deg."""
        return tool_down(math.pi / 2)

    # ------------------------------------------------------------------------------------------------ episodes
    def _reset_task(self) -> None:
        if self.grasp is not None:
            self.grasp.reset()
        self._reset_arms()
        self._place_objects()
        self.sim.step(SETTLE_STEPS)
        held = self.grasp.body if self.grasp is not None and self.grasp.holder >= 0 else None
        for obj in self.objects:
            # an object held at reset (NeedleRegrasp) hangs on its weld: asleep, it would sag when it wakes
            if obj.body != held:
                obj.sleep()
        self._settled = [obj.com_pose() for obj in self.objects]
        self._after_settle()
        self.goal = self._sample_goal()
        self.marker.place(self.goal)
        self._read_state()
        self._safe = True
        self._plan()

    def _place_objects(self) -> None:
        """Put the objects at their random start poses (``self.np_random``)."""
        raise NotImplementedError

    def _after_settle(self) -> None:
        """Record what the task needs from the settled scene (e.g. the object's initial height)."""

    def _sample_goal(self) -> np.ndarray:
        """The episode's goal (scaled world units), drawn with ``self.np_random`` after settling."""
        raise NotImplementedError

    def _achieved_goal(self) -> np.ndarray:
        """The point compared with the goal (tip, object centre of mass or waypoint frame)."""
        raise NotImplementedError

    def _plan(self) -> None:
        """Make the expert's plan from the settled scene and the goal."""
        raise NotImplementedError

    def _lift_reached(self, arm_index: int) -> bool:
        """The task's requirement for the weld (object lifted far enough by friction)."""
        raise NotImplementedError

    # ---------------------------------------------------------------------------------------------------- steps
    def _target_rotation(self, arm_index: int, rot_action: float) -> np.ndarray:
        """Yaw mode: the tool stays pointing down, only the yaw integrates."""
        yaw = self.arms[arm_index].euler()[2]
        return tool_down(wrap(yaw + YAW_STEP * rot_action))

    def _apply_action(self, action: np.ndarray) -> None:
        step = 0.01 * self.scaling
        for i, arm in enumerate(self.arms):
            a = action[5 * i : 5 * i + 5]
            rot = 0.0 if self.lock_rotation else float(a[3])
            low, high = self.motion_boxes[i]
            arm.move(np.clip(arm.eef_pos + step * a[:3], low, high), self._target_rotation(i, rot))
            if self.block_gripper or a[4] < 0:
                arm.set_jaw(0.0)
                if self.grasp is not None:
                    self.grasp.try_activate(i)
            else:
                arm.set_jaw(JAW_OPEN)
                if self.grasp is not None:
                    self.grasp.release(i)

    def _after_physics(self) -> None:
        self._read_state()
        if not self._safe:
            return
        if self.grasp is not None:
            self.grasp.update(self._lift_reached)

    def _read_state(self) -> None:
        """Read the arms and check that the simulation is still finite (see :meth:`_recover`)."""
        for arm in self.arms:
            arm.read()
        # a sum is finite only if every term is
        total = sum(float(arm.eef_pos.sum()) for arm in self.arms) + sum(sum(obj.com_pose()[0]) for obj in self.objects)
        if not math.isfinite(total):
            self._recover()

    def _reset_arms(self) -> None:
        for arm, q in zip(self.arms, self._initial_q, strict=True):
            arm.reset_joints(q, 0.0 if self.block_gripper else JAW_OPEN)

    def _recover(self) -> None:
        """A physics blow-up (non-finite state): put arms and objects back where the episode started, end it.

        The step that found the failure returns a finite observation, ``truncated=True`` and
        ``info["physics_failure"] = True``; stepping on continues from the restored scene.
        """
        if self.grasp is not None:
            self.grasp.reset()
        for obj, (pos, orn) in zip(self.objects, self._settled, strict=True):
            obj.set_com_pose(pos, orn)
            obj.sleep()
        for arm in self.arms:
            arm.reset_base()
        self._reset_arms()
        for arm in self.arms:
            arm.read()
        self._safe = False

    def _truncated(self) -> bool:
        return not self._safe

    def _step_result(self, obs: dict[str, np.ndarray]) -> tuple[float, bool, dict[str, Any]]:
        reward, terminated, info = super()._step_result(obs)
        if not self._safe:
            info["physics_failure"] = True
        return reward, terminated, info

    # ------------------------------------------------------------------------------------------- observations
    def _get_obs(self) -> dict[str, np.ndarray]:
        parts = [arm.state() for arm in self.arms]
        if self.obj is not None:
            com, orn = self.obj.com_pose()
            com = np.array(com)
            parts.append(com)
            parts.extend(com - arm.eef_pos for arm in self.arms)
            for frame in self.obs_frames:
                pos, frame_orn = (com, orn) if frame < 0 else self.obj.frame_pose(frame)
                parts.append(np.asarray(pos))
                parts.append(np.asarray(pb.getEulerFromQuaternion(frame_orn)))
        return {
            "observation": np.concatenate(parts).astype(np.float32),
            "achieved_goal": np.asarray(self._achieved_goal(), dtype=np.float32),
            "desired_goal": self.goal.astype(np.float32),
        }

    # -------------------------------------------------------------------------------------------------- expert
    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """SurRoL's scripted expert for this task (plan made at reset)."""
        assert self.expert is not None
        o = np.asarray(obs["observation"], dtype=np.float64)
        n = len(self.arms)
        angles = [float(o[7 * i + 3 + self.rotation_axis]) for i in range(n)]
        return self.expert.act([o[7 * i : 7 * i + 3] for i in range(n)], angles)

    # -------------------------------------------------------------------------------------------------- render
    def _camera(self) -> tuple[list[float], list[float]]:
        return list(self._view), list(self._projection)
