"""One or two PSMs with SurRoL's action semantics: where the arms stand, where they may move, how they turn, grasping.

Action (5 per arm; ``a[0:5]`` drives PSM1, ``a[5:10]`` PSM2, processed in that order within a step):

1. EEF target = current EEF position + 0.01 S a[0:3] (at most 1 cm real per step), clipped to the motion box
   (workspace W enlarged by 0.02 scaled units in x and y and 0.08 above);
2. orientation, by the rotation mode: :class:`YawMode` forces roll -90 deg and pitch 0 (tool pointing down) and
   integrates yaw += 30 deg a[3], wrapped; :class:`PitchMode` (NeedleRegrasp) integrates the pitch instead;
3. analytic IK; a solution outside the software joint limits drops the move for this step;
4. jaw: a[4] < 0 closes (and tries to grasp), a[4] >= 0 opens to 40 deg (and releases).

``lock_rotation`` forces a[3] = 0, ``block_gripper`` forces a[4] = -1 and never grasps.

Workspace: SurRoL's single-arm tasks all read the base class's workspace constant, not their own, so every single-arm
task here uses x [0.50, 0.60], y [-0.05, 0.05], z [0.675, 0.745] m (+10.2 mm on z for the tip, times S).

With two arms (:func:`two_arms`: PSM2 stands at (0.05, -0.24, 0.8524) m, yaw -70 deg) the grasp holder is one value
shared by both (so a hand-over is "holder opens, then the other arm's close activates", in one step when PSM1 is the
one that opens). The two arms' tools collide with each other, as in SurRoL.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from surgical_envs.psm.arm import JAW_OPEN, Psm
from surgical_envs.psm.grasp import Grasp
from surgical_envs.psm.kinematics import YAW_TO_TIP
from surgical_envs.sim import Simulation

#: SurRoL's base-class workspace, read by every single-arm task (unscaled metres, tip coordinates)
WORKSPACE_SINGLE = np.array([[0.50, 0.60], [-0.05, 0.05], [0.675, 0.745]])
#: motion-clip margins (scaled units, not multiplied by S: SurRoL writes them that way)
MOTION_MARGIN_LOW = np.array([0.02, 0.02, 0.0])
MOTION_MARGIN_HIGH = np.array([0.02, 0.02, 0.08])
#: yaw change per unit of a[3] in yaw mode
YAW_STEP = math.radians(30)
#: pitch change per unit of a[3] in pitch mode
PITCH_STEP = math.radians(15)
#: fixed roll and yaw of each arm's EEF in pitch mode (PSM1, PSM2)
PITCH_FRAMES = ((0.0, math.radians(-90)), (math.radians(-180), math.radians(90)))
#: initial EEF heights: the top of the workspace, its middle, or the workspace centre (x and y too)
START_HEIGHTS = ("max", "mid", "centre")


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


def wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.remainder(angle, 2.0 * math.pi)


class RotationMode(Protocol):
    """How a[3] turns an arm's EEF."""

    #: index of the EEF Euler angle a[3] turns (what the waypoint expert reads)
    axis: int

    def initial(self, arm_index: int) -> np.ndarray:
        """EEF rotation at the start of an episode."""
        ...

    def target(self, arm: Psm, arm_index: int, rot_action: float) -> np.ndarray:
        """EEF rotation commanded by ``rot_action`` from the arm's current pose."""
        ...


class YawMode:
    """The tool stays pointing down, only the yaw integrates: yaw += 30 deg a[3], wrapped; it starts at 90 deg."""

    axis = 2

    def initial(self, arm_index: int) -> np.ndarray:
        return tool_down(math.pi / 2)

    def target(self, arm: Psm, arm_index: int, rot_action: float) -> np.ndarray:
        return tool_down(wrap(arm.euler()[2] + YAW_STEP * rot_action))


class PitchMode:
    """Fixed roll and yaw per arm (:data:`PITCH_FRAMES`); the pitch integrates, clip(wrap(theta + 15 deg a[3]), +-90 deg).

    Both EEFs start at Euler (0, -90, -90) deg.
    """

    axis = 1

    def rotation(self, arm_index: int, pitch: float) -> np.ndarray:
        """EEF rotation of arm ``arm_index`` at EEF pitch ``pitch``."""
        roll, yaw = PITCH_FRAMES[arm_index]
        return euler_rotation(roll, pitch, yaw)

    def initial(self, arm_index: int) -> np.ndarray:
        return euler_rotation(0.0, -math.pi / 2, -math.pi / 2)

    def target(self, arm: Psm, arm_index: int, rot_action: float) -> np.ndarray:
        pitch = arm.euler()[1]
        return self.rotation(arm_index, min(max(wrap(pitch + PITCH_STEP * rot_action), -math.pi / 2), math.pi / 2))


class PsmRobot:
    """The arms of a PSM task, their workspaces and start pose, and (once :meth:`hold` names an object) the grasp.

    :param sim: the world
    :param scaling: task scaling S
    :param setups: the arms, PSM1 first
    :param rotation: what a[3] does
    :param lock_rotation: force a[3] = 0
    :param block_gripper: force a[4] = -1 (jaw always closed) and never grasp
    :param start_height: initial EEF position, one of :data:`START_HEIGHTS`: (x min, y max for PSM1 / y min for PSM2,
        z max or mid) of the arm's workspace, or its centre
    """

    def __init__(
        self,
        sim: Simulation,
        scaling: float,
        setups: Sequence[ArmSetup] = (PSM1,),
        rotation: RotationMode | None = None,
        lock_rotation: bool = False,
        block_gripper: bool = False,
        start_height: str = "max",
    ):
        if start_height not in START_HEIGHTS:
            raise ValueError(f"start_height must be one of {START_HEIGHTS}, got {start_height!r}")
        self.sim = sim
        self.scaling = scaling
        self.rotation: RotationMode = YawMode() if rotation is None else rotation
        self.lock_rotation = lock_rotation
        self.block_gripper = block_gripper
        self.arms = [Psm(sim, scaling, setup.position, setup.yaw) for setup in setups]
        # workspace of the EEF: tip limits raised by the tip offset, scaled
        tip = np.array([0.0, 0.0, YAW_TO_TIP])
        self.workspaces = [(setup.workspace + tip[:, None]) * scaling for setup in setups]
        self.motion_boxes = [(w[:, 0] - MOTION_MARGIN_LOW, w[:, 1] + MOTION_MARGIN_HIGH) for w in self.workspaces]
        self._initial_q: list[np.ndarray] = []
        for i, arm in enumerate(self.arms):
            q = arm.ik(self._initial_eef(i, start_height), self.rotation.initial(i))
            if q is None:
                raise ValueError(f"initial EEF pose of arm {i} is out of reach")
            self._initial_q.append(q)
        self.grasp: Grasp | None = None

    def _initial_eef(self, arm_index: int, start_height: str) -> np.ndarray:
        w = self.workspaces[arm_index]
        if start_height == "centre":
            return w.mean(axis=1)
        z = w[2, 1] if start_height == "max" else 0.5 * (w[2, 0] + w[2, 1])
        return np.array([w[0, 0], w[1, 1] if arm_index == 0 else w[1, 0], z])

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    def hold(self, body: int) -> None:
        """Let the arms grasp ``body`` (no-op with ``block_gripper``)."""
        if not self.block_gripper:
            self.grasp = Grasp(self.sim, self.arms, body)

    def held_body(self) -> int | None:
        """Body id of the object an arm holds, if any."""
        return self.grasp.body if self.grasp is not None and self.grasp.holder >= 0 else None

    def ignore_collisions_with(self, bodies: Sequence[int]) -> None:
        """Let every arm's tool pass through these static bodies (see :meth:`Psm.ignore_collisions_with`)."""
        for arm in self.arms:
            for body in bodies:
                arm.ignore_collisions_with(body)

    # ------------------------------------------------------------------------------------------------ episodes
    def release(self) -> None:
        """Nobody holds, no weld."""
        if self.grasp is not None:
            self.grasp.reset()

    def home(self) -> None:
        """Teleport the arms to their start pose, jaw open (closed with ``block_gripper``)."""
        for arm, q in zip(self.arms, self._initial_q, strict=True):
            arm.reset_joints(q, 0.0 if self.block_gripper else JAW_OPEN)

    def reset_bases(self) -> None:
        """Put the fixed bases back at their poses (after a physics failure)."""
        for arm in self.arms:
            arm.reset_base()

    def read(self) -> None:
        """Refresh every arm's cached EEF pose and jaw angle."""
        for arm in self.arms:
            arm.read()

    # ---------------------------------------------------------------------------------------------------- steps
    def apply_action(self, action: np.ndarray) -> None:
        """Motor commands and grasp events of one step (see the module docstring)."""
        step = 0.01 * self.scaling
        for i, arm in enumerate(self.arms):
            a = action[5 * i : 5 * i + 5]
            rot = 0.0 if self.lock_rotation else float(a[3])
            low, high = self.motion_boxes[i]
            arm.move(np.clip(arm.eef_pos + step * a[:3], low, high), self.rotation.target(arm, i, rot))
            if self.block_gripper or a[4] < 0:
                arm.set_jaw(0.0)
                if self.grasp is not None:
                    self.grasp.try_activate(i)
            else:
                arm.set_jaw(JAW_OPEN)
                if self.grasp is not None:
                    self.grasp.release(i)

    def update_grasp(self, lift_reached: Callable[[int], bool]) -> None:
        """After the physics of a step: weld once the task's lift rule holds, or drop a lost weld."""
        if self.grasp is not None:
            self.grasp.update(lift_reached)

    # ------------------------------------------------------------------------------------------- observations
    def state(self) -> list[np.ndarray]:
        """Per arm: EEF position (3), EEF Euler angles (3), jaw opening (1)."""
        return [arm.state() for arm in self.arms]

    def eef_sum(self) -> float:
        """Sum of every EEF coordinate: finite only if every one is."""
        return sum(float(arm.eef_pos.sum()) for arm in self.arms)
