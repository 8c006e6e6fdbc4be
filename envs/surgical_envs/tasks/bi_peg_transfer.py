"""BiPegTransfer-v0: PSM2 picks the red block off a -y peg, hands it to PSM1 over the board's middle, PSM1 places it."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, grasp_yaw
from surgical_envs.psm.robot import PsmRobot, two_arms
from surgical_envs.sim import Simulation
from surgical_envs.tasks.peg_transfer import PegTransferTask

#: tip workspaces of PSM1 and PSM2 (unscaled metres)
WORKSPACES = (
    np.array([[0.50, 0.60], [0.0, 0.05], [0.686, 0.745]]),
    np.array([[0.50, 0.60], [-0.05, 0.0], [0.686, 0.745]]),
)


class BiPegTransferTask(PegTransferTask):
    """PegTransfer's board and rules with six blocks and a hand-over expert.

    Six blocks sit on the six -y pegs (shuffled), one of them (random) is the red target. Observation: both arms, the
    target block's centre of mass, its offsets to both EEFs, its side waypoints 1 (PSM1's grasp) and 2 (PSM2's
    grasp). Goal, success and weld rule as in PegTransfer; the weld forms for whichever arm holds once the block is
    0.01 S above the goal height.

    Expert (gain 0.7, 2 mm and 2 deg tolerances, yaw action clipped to 1): PSM1 waits above the hand-over point while
    PSM2 grasps the block at waypoint 2, lifts it and carries it to where the block's centre is over y = 0, 43 mm
    (real) above its start; PSM1 comes down on waypoint 1 and closes, PSM2 opens (PSM1 takes over one step later:
    its close is processed before PSM2's release) and moves up, PSM1 carries the block over the goal peg and drops it.

    :param sim: the world
    :param robot: PSM1 and PSM2
    """

    def __init__(self, sim: Simulation, robot: PsmRobot):
        gains = ExpertGains(gain=0.7, position_tolerance=2e-3, angle_tolerance=math.radians(2), angle_clip=1.0)
        super().__init__(sim, robot, n_blocks=6, obs_frames=(1, 2), gains=gains)

    def plan(self) -> None:
        assert self.expert is not None
        s = self.scaling
        frames = [self.obj.frame_pose(1), self.obj.frame_pose(2)]
        wp1, wp2 = (np.asarray(pos) for pos, _ in frames)
        yaw1, yaw2 = (
            grasp_yaw(pb.getEulerFromQuaternion(orn)[2], arm.euler()[2])
            for (_, orn), arm in zip(frames, self.robot.arms, strict=True)
        )
        peg = self.start_peg
        # hand-over poses: each waypoint where it would be with the block's centre over y = 0, 43 mm (real) higher
        mid1, mid2 = (np.array([wp[0], wp[1] - peg[1], wp[2] + 0.043 * s]) for wp in (wp1, wp2))
        up = np.array([0.0, 0.0, 0.01 * s])
        above2 = np.array([wp2[0], wp2[1], mid2[2]])
        down2 = np.array([wp2[0], wp2[1], wp2[2] + 0.0132 * s])
        over_goal = np.array([self.goal[0] + wp1[0] - peg[0], self.goal[1] + wp1[1] - peg[1], mid1[2]])
        opened, closed = 0.5, -0.5

        def step(pos1: np.ndarray, jaw1: float, pos2: np.ndarray, jaw2: float) -> tuple[ArmTarget, ArmTarget]:
            return ArmTarget(pos1, jaw1, yaw1), ArmTarget(pos2, jaw2, yaw2)

        self.expert.plan(
            [
                step(mid1 + up, opened, above2, opened),
                step(mid1 + up, opened, down2, opened),
                step(mid1 + up, opened, down2, closed),
                step(mid1 + up, opened, above2, closed),
                step(mid1 + up, opened, mid2, closed),
                step(mid1, opened, mid2, closed),
                step(mid1, closed, mid2, closed),
                step(mid1, closed, mid2, opened),
                step(mid1, closed, mid2 + up, opened),
                step(over_goal, closed, mid2 + up, opened),
                step(over_goal, opened, mid2 + up, opened),
            ]
        )


class BiPegTransfer(PsmEnv):
    """BiPegTransfer-v0 (SurRoL, bimanual): two PSMs in yaw mode, both EEFs starting at (x min, the outer y edge,
    z max), tool down; workspaces PSM1 x [0.50, 0.60], y [0, 0.05], z [0.686, 0.745] m, PSM2 the same with
    y [-0.05, 0]. See :class:`BiPegTransferTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(lambda sim: PsmRobot(sim, SCALING, two_arms(*WORKSPACES)), BiPegTransferTask, render_mode)
