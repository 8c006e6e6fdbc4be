"""ActiveTrack: keep a red cube that moves along a random closed path centred in the endoscope image."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pybullet as pb

from surgical_envs.ecm.env import TrackingEnv
from surgical_envs.ecm.scene import LoopTrajectory


class ActiveTrack(TrackingEnv):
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
    * Action (3, 'cVc'); observation (10, a plain vector): see :class:`~surgical_envs.ecm.env.TrackingEnv`.
    * Reward (dense): ``1 - (|c| / 2 + 0.1 |w_z|)``. 500 steps per episode; the episode terminates early when the
      target leaves the view: ``c_x`` outside (-1.2, 1.1) or ``c_y`` outside (-1.1, 1.1).
    * Expert: visual servo with SurRoL's gain 0.5, dead zone ``|h| < 8`` and no output scaling.
    * There is no success flag (``info`` has no ``is_success``). Expert demonstrations are therefore collected for a
      fixed length (the episode length, 500 steps) rather than filtered on success; ``info``
      carries ``achieved_goal`` (the centroid, as in SurRoL), ``in_view``, ``tracking_error`` (``|c|``) and
      ``target_lost`` (the episode ended because the target left the view: a collector should drop such episodes).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param pixel_error_from_centroid: compute the roll-correction pixel error from the centroid every step
        (see :class:`~surgical_envs.ecm.env.TrackingEnv`)
    """

    cube_size: ClassVar[float] = 0.08
    pinned_target: ClassVar[bool] = True
    servo_gain: ClassVar[float] = 0.5
    servo_dead_zone: ClassVar[float] = 8.0
    servo_scale: ClassVar[float] = 1.0
    start_joints: ClassVar[tuple[float, float, float, float]] = (0.0, 0.0, 0.02, 0.0)
    #: pivot substeps per env step (one path sample each)
    path_substeps: ClassVar[int] = 10
    path_x: ClassVar[tuple[float, float]] = (-0.3, 0.6)
    path_y: ClassVar[tuple[float, float]] = (-0.4, 0.4)
    height: ClassVar[float] = 0.05
    pin_force: ClassVar[float] = 50.0
    #: the target has left the view when the centroid leaves these open intervals
    view_x: ClassVar[tuple[float, float]] = (-1.2, 1.1)
    view_y: ClassVar[tuple[float, float]] = (-1.1, 1.1)
    trajectory: LoopTrajectory

    def __init__(self, render_mode: str | None = None, pixel_error_from_centroid: bool = False):
        self.path_index = 0
        super().__init__(render_mode, pixel_error_from_centroid)

    def _build_objects(self) -> None:
        super()._build_objects()
        self._pin = self.sim.call(
            pb.createConstraint,
            self.cubes.target,
            -1,
            -1,
            -1,
            pb.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, self.height],
        )
        self._pin_orientation = [0.0, 0.0, 0.0, 1.0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; with a ``seed`` the target starts at the beginning of its path, otherwise where it stopped."""
        if seed is not None:
            self.path_index = 0
        return super().reset(seed=seed, options=options)

    def _initial_joints(self) -> np.ndarray:
        return np.array(self.start_joints)

    def _pin_target(self) -> None:
        point = self.trajectory[self.path_index]
        self.sim.call(
            pb.changeConstraint, self._pin, [point[0], point[1], self.height], self._pin_orientation, maxForce=self.pin_force
        )

    def _reset_objects(self) -> None:
        self.trajectory = LoopTrajectory(self.np_random, self.path_x, self.path_y)
        start = self.trajectory[self.path_index]
        yaw = self.np_random.uniform(-np.pi / 2, np.pi / 2)
        self._pin_orientation = list(self.sim.call(pb.getQuaternionFromEuler, [0.0, 0.0, yaw]))
        self.cubes.spawn[0] = (start[0], start[1], self.height)
        self.cubes.place(self.cubes.target, self.cubes.spawn[0], yaw)
        self._pin_target()
        self.cubes.scatter(self.np_random, (-0.5, 0.6), (-0.4, 0.4), self.height, 0.12, first=1, taken=[start])

    def _after_physics(self) -> None:
        for _ in range(self.path_substeps):
            self.path_index = (self.path_index + 1) % len(self.trajectory)
            self._pin_target()
            self.sim.step(1)
        super()._after_physics()

    def _get_obs(self) -> np.ndarray:
        return self._tracking_observation()

    def _step_result(self, obs: np.ndarray) -> tuple[float, bool, dict[str, Any]]:
        centroid, wz = obs[7:9].astype(np.float64), float(obs[9])
        error = float(np.linalg.norm(centroid))
        lost = not (self.view_x[0] < centroid[0] < self.view_x[1] and self.view_y[0] < centroid[1] < self.view_y[1])
        info = {"achieved_goal": centroid, "in_view": self.in_view, "tracking_error": error, "target_lost": lost}
        return 1.0 - (error / 2.0 + 0.1 * abs(wz)), lost, info

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """Visual servo on the centroid (see :class:`~surgical_envs.ecm.env.TrackingEnv`)."""
        return self._servo(np.asarray(obs))
