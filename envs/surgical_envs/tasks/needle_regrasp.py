"""NeedleRegrasp-v0: hand the needle over from PSM1 to PSM2 in the air and bring its far end to a goal."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from surgical_envs.objects import Needle
from surgical_envs.psm.arm import JAW_OPEN
from surgical_envs.psm.env import SCALING, SETTLE_STEPS, PsmEnv
from surgical_envs.psm.expert import ArmTarget, ExpertGains, WaypointExpert
from surgical_envs.psm.robot import PITCH_STEP, PitchMode, PsmRobot, two_arms
from surgical_envs.psm.task import PsmTask
from surgical_envs.sim import Simulation

#: tip workspaces of PSM1 and PSM2 (unscaled metres)
WORKSPACES = (
    np.array([[0.55, 0.60], [0.01, 0.08], [0.695, 0.745]]),
    np.array([[0.55, 0.60], [-0.08, -0.01], [0.695, 0.745]]),
)
#: physics steps for the jaw to close on the needle at reset
CLOSE_STEPS = 48
#: where the needle waits, away from everything, while the reset clears the previous episode (scaled world units)
PARKED = (0.0, 0.0, 100.0)
#: reset grasps tried before giving up (one is nearly always enough: only poses outside the joint limits are redrawn)
MAX_GRASP_TRIES = 50


class NeedleRegraspTask(PsmTask):
    """PSM1 holds the needle at reset; PSM2 must take it over.

    Reset grasp: the needle's centre of mass is drawn uniformly in the middle third of PSM1's box, its orientation is
    Euler (-90 deg, beta, 90 deg) with beta ~ U(-105, -75) deg (the arc hangs below its centre in the y-z plane);
    PSM1's tip is put 1.5 mm (real) beyond waypoint frame 5 along the jaw, at the pitch of that frame, so the jaw
    closes across the wire. PSM1 becomes the holder at once and its weld holds the needle while the jaw closes (SurRoL
    holds it with a temporary constraint to the world, closes, then activates and welds: the same end state, reached
    here in one env step of physics instead of three seconds). A drawn pose whose grasp is out of PSM1's joint limits,
    or whose closed jaw does not touch the wire with both fingers, is drawn again.

    Achieved goal: waypoint frame 4 (the 60 deg point on PSM2's side). Goal: centre of PSM2's box + N(0, (0.005 S)^2)
    per axis, not clipped. Success: |ag - g| < 0.005 S. Expert (gain 0.5, 0.1 mm tolerance, both arms pitched to
    -30 deg): centre the needle on y = 0, push PSM2's open jaw over frame 4, close PSM2, open PSM1 (the hand-over
    happens in that step, PSM1's jaw being processed first), pull PSM1 back, carry the needle to the goal with PSM2.

    :param sim: the world
    :param robot: PSM1 and PSM2 in pitch mode
    """

    #: EEF pitch the expert holds both arms at
    EXPERT_PITCH = math.radians(-30)

    def __init__(self, sim: Simulation, robot: PsmRobot):
        super().__init__(sim, robot, obs_frames=(4, 5))
        self.pitch = PitchMode()
        self.needle = Needle(sim, self.scaling)
        self.objects.append(self.needle)
        self.obj = self.needle
        self._start: tuple[np.ndarray, tuple[float, ...], np.ndarray] | None = None
        # the pitch error is turned into 15 deg action units; |a_rot| < 2 always holds, as in SurRoL
        gains = ExpertGains(gain=0.5, position_tolerance=1e-4, angle_tolerance=2.0, angle_clip=1.0, angle_gain=1 / PITCH_STEP)
        self.expert = WaypointExpert(self.scaling, gains, np.array([0, 0, 0, 0, 0.8, 0, 0, 0, 0, -0.8]))

    def _tip_to_eef(self, arm_index: int, tip: np.ndarray, pitch: float) -> np.ndarray:
        """EEF position that puts the tip of arm ``arm_index`` at ``tip`` at EEF pitch ``pitch``."""
        return tip - self.pitch.rotation(arm_index, pitch)[:, 1] * self.robot.arms[arm_index].tip_offset

    # ------------------------------------------------------------------------------------------------ episodes
    def place_objects(self, rng: np.random.Generator) -> None:
        box = self.robot.workspaces[0]
        third = (box[:, 1] - box[:, 0]) / 3.0
        for _ in range(MAX_GRASP_TRIES):
            com = rng.uniform(box[:, 0] + third, box[:, 1] - third)
            beta = rng.uniform(math.radians(-105), math.radians(-75))
            orn = pb.getQuaternionFromEuler((-math.pi / 2, beta, math.pi / 2))
            self.needle.set_com_pose(com.tolist(), orn)
            q = self._grasp_joints()
            if q is not None and self._grasp(com, orn, q):
                self._start = (com, orn, q)
                return
        raise RuntimeError(f"NeedleRegrasp: no reachable reset grasp in {MAX_GRASP_TRIES} draws")

    def _grasp_joints(self) -> np.ndarray | None:
        """PSM1's joints for the reset grasp of the needle where it is now (``None`` if out of the joint limits)."""
        pos, orn = self.needle.frame_pose(5)
        pitch = pb.getEulerFromQuaternion(orn)[1]
        tip = np.asarray(pos) + np.array([0.0015 * self.scaling, 0.0, 0.0])
        return self.robot.arms[0].ik(self._tip_to_eef(0, tip, pitch), self.pitch.rotation(0, pitch))

    def _grasp(self, com: np.ndarray, orn: tuple[float, ...], q: np.ndarray) -> bool:
        """Put PSM1 at ``q`` around the needle, make it the holder with its weld, close the jaw on the wire.

        :return: whether both fingers touch the needle afterwards (if not, nobody holds it)
        """
        grasp = self.robot.grasp
        assert grasp is not None
        arm = self.robot.arms[0]
        grasp.reset()
        # one physics step with the needle parked away and nothing held, then the arms put back: without it, what the
        # previous episode left in the solver (the arms' and the needle's last contacts and constraints) changes the
        # new grasp slightly, and a seed would not replay exactly
        self.needle.set_com_pose(PARKED, (0.0, 0.0, 0.0, 1.0))
        self.sim.step(1)
        self.robot.home()
        arm.reset_joints(q, JAW_OPEN)
        self.needle.set_com_pose(com.tolist(), orn)
        # the weld holds the needle in place while the jaw closes (the arm stands still)
        grasp.attach_to(0)
        arm.set_jaw(0.0)
        self.sim.step(CLOSE_STEPS)
        if all(grasp.touching(0)):
            return True
        grasp.reset()
        return False

    def after_restore(self) -> None:
        """PSM1 holding the needle again as after the reset grasp."""
        if self._start is not None:
            self._grasp(*self._start)
            self.sim.step(SETTLE_STEPS)
            self.robot.read()

    def sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        centre = self.robot.workspaces[1].mean(axis=1)
        return centre + 0.005 * self.scaling * rng.standard_normal(3)

    def achieved_goal(self) -> np.ndarray:
        return np.asarray(self.needle.frame_pose(4)[0])

    def lift_reached(self, arm_index: int) -> bool:
        return True

    def plan(self) -> None:
        assert self.expert is not None
        s = self.scaling
        px, _, pz = self.needle.frame_pose(5)[0]
        half = Needle.RADIUS * math.sin(math.radians(60)) * s  # half the distance between frames 4 and 5
        pitch = self.EXPERT_PITCH

        Point = tuple[float, float, float]

        def step(tip1: Point, jaw1: float, tip2: Point, jaw2: float) -> tuple[ArmTarget, ArmTarget]:
            """Both arms' targets from their tip targets."""
            return (
                ArmTarget(self._tip_to_eef(0, np.array(tip1), pitch), jaw1, pitch),
                ArmTarget(self._tip_to_eef(1, np.array(tip2), pitch), jaw2, pitch),
            )

        closed, opened = -0.8, 0.8
        held = (px, half, pz)
        grip = (px + 0.002 * s, -half, pz)
        retreat = (px - 0.005 * s, half + 0.01 * s, pz)
        self.expert.plan(
            [
                step((px + 0.002 * s, half, pz), closed, (px - 0.002 * s, -half, pz), opened),
                step(held, closed, grip, opened),
                step(held, closed, grip, closed),
                step(held, opened, grip, closed),
                step(retreat, opened, (px + 0.005 * s, -half, pz), closed),
                step(retreat, opened, (float(self.goal[0]), float(self.goal[1]), float(self.goal[2])), closed),
            ]
        )


class NeedleRegrasp(PsmEnv):
    """NeedleRegrasp-v0 (SurRoL, bimanual): two PSMs in pitch mode (:class:`~surgical_envs.psm.robot.PitchMode`:
    each EEF keeps a fixed roll and yaw, PSM1 (0, -90) deg, PSM2 (-180, +90) deg, the jaw pointing along world +x,
    and a[3] turns the pitch, which rolls the jaw about its own axis). Workspaces: PSM1 x [0.55, 0.60], y [0.01, 0.08],
    z [0.695, 0.745] m, PSM2 the same with y [-0.08, -0.01]. Table, no tray; both EEFs start at their workspace
    centres with Euler (0, -90, -90) deg. See :class:`NeedleRegraspTask`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(
            lambda sim: PsmRobot(sim, SCALING, two_arms(*WORKSPACES), rotation=PitchMode(), start_height="centre"),
            NeedleRegraspTask,
            render_mode,
        )
