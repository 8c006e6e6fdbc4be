"""PegTransfer-v0: move the red block from its peg on the -y side of the board onto a peg on the +y side."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from surgical_envs.objects import Block, PegBoard
from surgical_envs.objects.scene import BLOCK_COLOR, TARGET_COLOR
from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert, grasp_yaw
from surgical_envs.psm.robot import PsmRobot
from surgical_envs.psm.task import PsmTask
from surgical_envs.sim import Simulation

#: PegTransfer's expert constants
GAINS = ExpertGains(gain=0.7, position_tolerance=2e-3, angle_tolerance=math.radians(2))


class PegTransferTask(PsmTask):
    """Achieved goal: the target block's centre of mass; observed frame: its side waypoint 1.

    Scene: the peg board; pegs 0-5 and 6-11 are shuffled separately, the blocks drop onto the first shuffled -y pegs
    from 6 mm (real) above with yaw U(-30, 30) deg, one of them (random) is the red target. Goal: the first shuffled
    +y peg frame. Success: |ag_xy - g_xy| < 0.005 S and |ag_z - g_z| < 0.004 S. The weld forms once the block's centre
    of mass is 0.01 S above the goal height. Expert: above the block's side waypoint (+45 mm) at the grasp yaw, down
    (+13.2 mm), close, lift, over the goal peg keeping the grasp offset, open (gain 0.7, 2 mm and 2 deg tolerances).

    :param sim: the world
    :param robot: the arm(s)
    :param n_blocks: blocks on the board
    :param obs_frames: observed waypoint frames of the target block
    :param gains: the waypoint expert's constants (its idle action is all zeros)
    """

    BOARD_POSITION = (0.55, 0.0, 0.6861)

    def __init__(
        self,
        sim: Simulation,
        robot: PsmRobot,
        n_blocks: int = 4,
        obs_frames: tuple[int, ...] = (1,),
        gains: ExpertGains = GAINS,
    ):
        super().__init__(sim, robot, obs_frames=obs_frames)
        self.board = PegBoard(sim, self.scaling, self.BOARD_POSITION)
        self.fixtures.append(self.board.body)
        self.blocks = [Block(sim, self.scaling) for _ in range(n_blocks)]
        self.objects.extend(self.blocks)
        self.obj = self.blocks[0]
        self.expert = WaypointExpert(self.scaling, gains, np.zeros(5 * robot.n_arms))
        self.start_peg = np.zeros(3)
        self._goal_pegs = np.arange(6)

    def is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        s = self.scaling
        xy = np.linalg.norm(achieved_goal[..., :2] - desired_goal[..., :2], axis=-1) < 0.005 * s
        return xy & (np.abs(achieved_goal[..., 2] - desired_goal[..., 2]) < 0.004 * s)

    def place_objects(self, rng: np.random.Generator) -> None:
        self._goal_pegs = rng.permutation(6)
        start_pegs = 6 + rng.permutation(6)
        target = int(rng.integers(len(self.blocks)))
        # the target block becomes the observed, graspable object
        self.obj = self.blocks[target]
        if self.robot.grasp is not None:
            self.robot.grasp.retarget(self.obj.body)
        for i, block in enumerate(self.blocks):
            block.set_color(TARGET_COLOR if i == target else BLOCK_COLOR)
            yaw = rng.uniform(-math.pi / 6, math.pi / 6)
            pos = self.board.peg_position(int(start_pegs[i])) + np.array([0.0, 0.0, 0.03])
            block.place(pos, pb.getQuaternionFromEuler((0.0, 0.0, yaw)))
        self.start_peg = self.board.peg_position(int(start_pegs[target]))

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        return self.board.peg_position(int(self._goal_pegs[0]))

    def achieved_goal(self) -> np.ndarray:
        return np.asarray(self.obj.com_pose()[0])

    def lift_reached(self, arm_index: int) -> bool:
        return float(self.obj.com_pose()[0][2]) > self.goal[2] + 0.01 * self.scaling

    def plan(self) -> None:
        assert self.expert is not None
        s = self.scaling
        pos, orn = self.obj.frame_pose(1)
        yaw = grasp_yaw(pb.getEulerFromQuaternion(orn)[2], self.robot.arms[0].euler()[2])
        x, y, z = pos
        above = z + 0.045 * s
        over_goal = np.array([self.goal[0] + x - self.start_peg[0], self.goal[1] + y - self.start_peg[1], above])
        self.expert.plan(
            [
                (ArmTarget(np.array([x, y, above]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0132 * s]), 0.5, yaw),),
                (ArmTarget(np.array([x, y, z + 0.0132 * s]), -0.5, yaw),),
                (ArmTarget(np.array([x, y, above]), -0.5, yaw),),
                (ArmTarget(over_goal, -0.5, yaw),),
                (ArmTarget(over_goal, 0.5, yaw),),
            ]
        )


class PegTransfer(PsmEnv):
    """PegTransfer-v0 (SurRoL): one PSM in yaw mode with an active gripper, four blocks; see :class:`PegTransferTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(lambda sim: PsmRobot(sim, SCALING), PegTransferTask, render_mode)
