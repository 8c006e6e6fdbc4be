"""BiPegTransfer-v0: PSM2 picks the red block off a -y peg, hands it to PSM1 over the board's middle, PSM1 places it."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import pybullet as pb

from surgical_envs.psm.env import ArmSetup, two_arms
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert, grasp_yaw
from surgical_envs.tasks.peg_transfer import PegTransfer


class BiPegTransfer(PegTransfer):
    """BiPegTransfer-v0 (SurRoL, bimanual): PegTransfer's board and rules with six blocks and two arms.

    Yaw mode for both arms. Workspaces: PSM1 x [0.50, 0.60], y [0, 0.05], z [0.686, 0.745] m, PSM2 the same with
    y [-0.05, 0]; both EEFs start at (x min, the outer y edge, z max), tool down. Six blocks sit on the six -y pegs
    (shuffled), one of them (random) is the red target. Observation: both arms, the target block's centre of mass, its
    offsets to both EEFs, its side waypoints 1 (PSM1's grasp) and 2 (PSM2's grasp). Goal, success and weld rule as
    in PegTransfer; the weld forms for whichever arm holds once the block is 0.01 S above the goal height.

    Expert (gain 0.7, 2 mm and 2 deg tolerances, yaw action clipped to 1): PSM1 waits above the hand-over point while
    PSM2 grasps the block at waypoint 2, lifts it and carries it to where the block's centre is over y = 0, 43 mm
    (real) above its start; PSM1 comes down on waypoint 1 and closes, PSM2 opens (PSM1 takes over one step later:
    its close is processed before PSM2's release) and moves up, PSM1 carries the block over the goal peg and drops it.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    arms_setup: ClassVar[tuple[ArmSetup, ...]] = two_arms(
        np.array([[0.50, 0.60], [0.0, 0.05], [0.686, 0.745]]), np.array([[0.50, 0.60], [-0.05, 0.0], [0.686, 0.745]])
    )
    obs_frames: ClassVar[tuple[int, ...]] = (1, 2)
    N_BLOCKS = 6

    def _make_expert(self) -> WaypointExpert:
        gains = ExpertGains(gain=0.7, position_tolerance=2e-3, angle_tolerance=math.radians(2), angle_clip=1.0)
        return WaypointExpert(self.scaling, gains, np.zeros(10))

    def _plan(self) -> None:
        s = self.scaling
        frames = [self.obj.frame_pose(1), self.obj.frame_pose(2)]
        wp1, wp2 = (np.asarray(pos) for pos, _ in frames)
        yaw1, yaw2 = (
            grasp_yaw(pb.getEulerFromQuaternion(orn)[2], arm.euler()[2])
            for (_, orn), arm in zip(frames, self.arms, strict=True)
        )
        peg = self._start_peg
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
