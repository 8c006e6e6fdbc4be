"""The PSM task base with two arms (what the bimanual tasks build on): action split, observation, shared holder."""

import math

import numpy as np
import pytest

from surgical_envs.psm.env import SCALING, PsmEnv
from surgical_envs.psm.robot import PSM1, ArmSetup, PsmRobot
from surgical_envs.sim import Simulation
from surgical_envs.tasks.needle_pick import NeedlePickTask

WORKSPACE1 = np.array([[0.50, 0.60], [0.0, 0.05], [0.686, 0.745]])
WORKSPACE2 = np.array([[0.50, 0.60], [-0.05, 0.0], [0.686, 0.745]])
ARMS = (ArmSetup(PSM1.position, PSM1.yaw, WORKSPACE1), ArmSetup((0.05, -0.24, 0.8524), math.radians(-70), WORKSPACE2))


class TwoArmNeedleTask(NeedlePickTask):
    """NeedlePick's scene observing two needle frames (no expert)."""

    def __init__(self, sim: Simulation, robot: PsmRobot):
        super().__init__(sim, robot)
        self.obs_frames = (4, 5)

    def plan(self) -> None:
        """No expert for this test scene."""


class TwoArmNeedle(PsmEnv):
    """NeedlePick's scene with PSM1 and PSM2 starting at the top of their workspaces."""

    def __init__(self) -> None:
        super().__init__(lambda sim: PsmRobot(sim, SCALING, ARMS), TwoArmNeedleTask)


@pytest.fixture
def env():
    e = TwoArmNeedle()
    yield e
    e.close()


def test_spaces_and_layout(env):
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (10,)
    assert obs["observation"].shape == (35,)
    o = obs["observation"]
    np.testing.assert_allclose(o[0:3], [2.5, 0.25, 3.776], atol=1e-4)
    np.testing.assert_allclose(o[7:10], [2.5, -0.25, 3.776], atol=1e-4)
    np.testing.assert_allclose(o[17:20], o[14:17] - o[0:3], atol=1e-5)
    np.testing.assert_allclose(o[20:23], o[14:17] - o[7:10], atol=1e-5)
    np.testing.assert_allclose(o[23:26], env.task.needle.frame_pose(4)[0], atol=1e-5)
    np.testing.assert_allclose(o[29:32], env.task.needle.frame_pose(5)[0], atol=1e-5)


def test_second_half_of_the_action_drives_psm2(env):
    obs, _ = env.reset(seed=0)
    obs2, *_ = env.step(np.array([0, 0, 0, 0, 1, 0, 0, -1, 0, 1], dtype=float))
    np.testing.assert_allclose(obs2["observation"][0:3], obs["observation"][0:3], atol=1e-4)
    assert obs2["observation"][9] - obs["observation"][9] == pytest.approx(-0.05, abs=1e-3)


def test_one_holder_and_processing_order(env, monkeypatch):
    env.reset(seed=0)
    monkeypatch.setattr(env.robot.grasp, "touching", lambda arm_index: (True, True))
    monkeypatch.setattr(env.task, "lift_reached", lambda arm_index: False)
    env.robot.grasp.holder = 0
    # PSM2 closing while PSM1 holds does nothing
    env.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, -1], dtype=float))
    assert env.robot.grasp.holder == 0
    # PSM1 opens and PSM2 closes in the same step: PSM1 is processed first, so PSM2 takes over at once
    env.step(np.array([0, 0, 0, 0, 1, 0, 0, 0, 0, -1], dtype=float))
    assert env.robot.grasp.holder == 1
    # the other way round PSM1's close comes before PSM2's release: nobody holds after the step
    env.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, 1], dtype=float))
    assert env.robot.grasp.holder == -1
