"""ActiveTrack: keep a red cube that moves along a random closed path centred in the endoscope image."""

from __future__ import annotations

from typing import Any

import numpy as np
import pybullet as pb

from surgical_envs.ecm.env import EcmEnv, bounded
from surgical_envs.ecm.robot import EcmRobot
from surgical_envs.ecm.scene import Hideable, LoopTrajectory
from surgical_envs.ecm.tracking import OBSERVATION_HIGH, Servo, Tracking
from surgical_envs.sim import Simulation


class ActiveTrackTask:
    """Track a moving target cube with the endoscope (SurRoL's ActiveTrack). Not a goal task.

    * Scene: the red target (0.08 m) is pinned to the world by a fixed constraint (max force 50 N) whose pivot follows
      a closed random path (:class:`~surgical_envs.ecm.scene.LoopTrajectory`, x [-0.3, 0.6], y [-0.4, 0.4], 2000
      samples). Each env step runs the 24 control substeps, then 10 more substeps that each advance the pivot by one
      sample (one lap = 200 steps); the target pushes the 18 distractors (0.08 m, x [-0.5, 0.6], y [-0.4, 0.4], at
      least 0.12 m apart and from the target) out of its way. Start joints (0, 0, 0.02 m, 0).
    * The path is drawn from the env's ``np_random`` at every reset (SurRoL draws it from OS entropy): the same seed
      gives the same path. The target starts where the previous episode left it on the path (sample index carried
      over between episodes, as in SurRoL); a reset with a seed starts at sample 0, like a new env, so that a seed
      alone fixes the episode. As in SurRoL, an episode that follows an early termination may therefore start with
      the target already out of view and end after one step.
    * Observation (10, a plain vector): see :mod:`surgical_envs.ecm.tracking`.
    * Reward (dense): ``1 - (|c| / 2 + 0.1 |w_z|)``. The episode terminates early when the target leaves the view:
      ``c_x`` outside (-1.2, 1.1) or ``c_y`` outside (-1.1, 1.1).
    * Expert: visual servo with SurRoL's gain 0.5, dead zone ``|h| < 8`` and no output scaling.
    * There is no success flag (``info`` has no ``is_success``). Expert demonstrations are therefore collected for a
      fixed length (the episode length, 500 steps) rather than filtered on success; ``info``
      carries ``achieved_goal`` (the centroid, as in SurRoL), ``in_view``, ``tracking_error`` (``|c|``) and
      ``target_lost`` (the episode ended because the target left the view: a collector should drop such episodes).

    :param sim: the world
    :param robot: the ECM ('cVc')
    :param hideable: visibility switch the cubes register with
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
    """

    START_JOINTS = (0.0, 0.0, 0.02, 0.0)
    #: pivot substeps per env step (one path sample each)
    PATH_SUBSTEPS = 10
    PATH_X = (-0.3, 0.6)
    PATH_Y = (-0.4, 0.4)
    HEIGHT = 0.05
    PIN_FORCE = 50.0
    #: the target has left the view when the centroid leaves these open intervals
    VIEW_X = (-1.2, 1.1)
    VIEW_Y = (-1.1, 1.1)

    def __init__(self, sim: Simulation, robot: EcmRobot, hideable: Hideable, pixel_error_from_centroid: bool = False):
        self.sim = sim
        self.path_index = 0
        servo = Servo(gain=0.5, dead_zone=8.0, scale=1.0)
        self.tracking = Tracking(sim, robot, hideable, 0.08, servo, pixel_error_from_centroid, pinned_target=True)
        self.cubes = self.tracking.cubes
        self.observation_space = bounded(OBSERVATION_HIGH)
        self._pin = sim.call(
            pb.createConstraint,
            self.cubes.target,
            -1,
            -1,
            -1,
            pb.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, self.HEIGHT],
        )
        self._pin_orientation = [0.0, 0.0, 0.0, 1.0]
        self.trajectory: LoopTrajectory | None = None

    def initial_joints(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(self.START_JOINTS)

    def pin_target(self) -> None:
        """Move the target's pivot to the current path sample."""
        assert self.trajectory is not None
        point = self.trajectory[self.path_index]
        self.sim.call(
            pb.changeConstraint, self._pin, [point[0], point[1], self.HEIGHT], self._pin_orientation, maxForce=self.PIN_FORCE
        )

    def place_objects(self, rng: np.random.Generator, seeded: bool) -> None:
        """A new path; with a seed the target starts at the beginning of it, otherwise where it stopped."""
        if seeded:
            self.path_index = 0
        self.trajectory = LoopTrajectory(rng, self.PATH_X, self.PATH_Y)
        start = self.trajectory[self.path_index]
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        self._pin_orientation = list(pb.getQuaternionFromEuler([0.0, 0.0, yaw]))
        self.cubes.spawn_at(0, (start[0], start[1], self.HEIGHT), yaw)
        self.pin_target()
        self.cubes.scatter(rng, (-0.5, 0.6), (-0.4, 0.4), self.HEIGHT, 0.12, first=1, taken=[start])

    def start(self, rng: np.random.Generator) -> None:
        """The settled distractors go to sleep."""
        self.cubes.rest()

    def before_action(self) -> None:
        self.tracking.before_action()

    def after_physics(self) -> None:
        for _ in range(self.PATH_SUBSTEPS):
            assert self.trajectory is not None
            self.path_index = (self.path_index + 1) % len(self.trajectory)
            self.pin_target()
            self.sim.step(1)
        self.cubes.recover()

    def observe(self) -> np.ndarray:
        return self.tracking.observe()

    def evaluate(self, obs: np.ndarray) -> tuple[float, bool, dict[str, Any]]:
        centroid, wz = obs[7:9].astype(np.float64), float(obs[9])
        error = float(np.linalg.norm(centroid))
        lost = not (self.VIEW_X[0] < centroid[0] < self.VIEW_X[1] and self.VIEW_Y[0] < centroid[1] < self.VIEW_Y[1])
        info = {"achieved_goal": centroid, "in_view": self.tracking.in_view, "tracking_error": error, "target_lost": lost}
        return 1.0 - (error / 2.0 + 0.1 * abs(wz)), lost, info

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """Visual servo on the centroid (see :mod:`surgical_envs.ecm.tracking`)."""
        return self.tracking.expert_action(np.asarray(obs))


class ActiveTrack(EcmEnv):
    """ActiveTrack-v0: the ECM in 'cVc' mode; see :class:`ActiveTrackTask`. 500 steps per episode.

    :param render_mode: ``None``, ``"rgb_array"`` (the picture shows the endoscope view on the right) or ``"human"``
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
    """

    def __init__(self, render_mode: str | None = None, pixel_error_from_centroid: bool = False):
        def task(sim: Simulation, robot: EcmRobot, hideable: Hideable) -> ActiveTrackTask:
            return ActiveTrackTask(sim, robot, hideable, pixel_error_from_centroid)

        super().__init__(task, "cVc", render_mode, picture_with_endoscope=True)
