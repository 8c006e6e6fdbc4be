"""Bases of the ECM (endoscope camera) tasks.

:class:`ECMEnv` holds what every ECM task shares: the arm, the ground, SurRoL's step timing (0.1 s = 24 physics steps),
the reset (re-pose, settle 0.25 s), the three action modes and the third-person picture. :class:`TrackingEnv` adds the
cube scene, the endoscope centroid observation and the image-based visual-servo expert of StaticTrack and ActiveTrack.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pybullet as pb
from gymnasium import spaces

from surgical_envs.base import SurgicalEnv, SurgicalGoalEnv
from surgical_envs.ecm import camera
from surgical_envs.ecm.arm import ECM, WZ_LIMIT
from surgical_envs.ecm.camera import Endoscope
from surgical_envs.ecm.scene import Cubes, Hideable, make_ground

ACTION_MODES = ("dmove", "cVc", "droll")
#: bounds of the robot state: eye position in the RCM frame (m; the eye is never 0.26 m from the RCM) and Euler angles
ROBOT_STATE_HIGH = (1.0, 1.0, 1.0, np.pi, np.pi, np.pi)


class ECMEnv(SurgicalEnv):
    """Base of the ECM tasks (world units are metres: no scaling).

    Subclasses set ``action_mode`` and ``observation_high`` (plus ``goal_high`` for goal tasks: the spaces are
    ``Box(-high, high)``, bounds the values can never leave) and implement
    :meth:`_initial_joints`, :meth:`_get_obs` and :meth:`expert_action`; they may add bodies in :meth:`_build_objects`
    and place them in :meth:`_reset_objects`.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}
    substeps: ClassVar[int] = 24
    #: physics steps of settling after a reset (0.25 s)
    settle_steps: ClassVar[int] = 60
    action_mode: ClassVar[str]
    observation_high: ClassVar[tuple[float, ...]]
    goal_high: ClassVar[tuple[float, ...]] = ()
    #: third-person camera: look-at point, distance, yaw and pitch (deg), vertical fov (deg), near, far
    view_target: ClassVar[tuple[float, float, float]] = (0.27, -0.20, 0.55)
    view_distance: ClassVar[float] = 1.8
    view_yaw_pitch: ClassVar[tuple[float, float]] = (150.0, -30.0)
    view_fov_near_far: ClassVar[tuple[float, float, float]] = (45.0, 0.1, 20.0)
    picture_with_endoscope: ClassVar[bool] = False

    def __init__(self, render_mode: str | None = None):
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        super().__init__(render_mode)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1 if self.action_mode == "droll" else 3,), dtype=np.float32)
        high = np.array(self.observation_high, dtype=np.float32)
        observation = spaces.Box(-high, high, dtype=np.float32)
        if isinstance(self, SurgicalGoalEnv):
            goal_high = np.array(self.goal_high, dtype=np.float32)
            goal = spaces.Box(-goal_high, goal_high, dtype=np.float32)
            self.observation_space = spaces.Dict({"observation": observation, "achieved_goal": goal, "desired_goal": goal})
        else:
            self.observation_space = observation
        #: the last command was outside the joint limits and was dropped
        self.command_dropped = False
        self._view: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    # -------------------------------------------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        self.hideable = Hideable(self.sim, enabled=not self.sim.gui)
        self.ground = make_ground(self.sim, self.hideable)
        self.ecm = ECM(self.sim)
        self.endoscope = Endoscope(self.sim, self.ecm, self.hideable)
        self._build_objects()
        # every reset starts from this snapshot, so an episode never depends on the contacts of the one before
        self._initial_state = self.sim.call(pb.saveState)

    def _build_objects(self) -> None:
        """Add task bodies (called once, at construction)."""

    def _initial_joints(self) -> np.ndarray:
        """ECM joints at the start of an episode (may draw from ``self.np_random``)."""
        raise NotImplementedError

    def _reset_objects(self) -> None:
        """Place the task bodies for a new episode (draw from ``self.np_random``)."""

    def _sample_goal(self) -> None:
        """Draw the episode's goal after the scene has settled."""

    def _reset_task(self) -> None:
        self.sim.call(pb.restoreState, self._initial_state)
        self.ecm.reset(self._initial_joints())
        self._reset_objects()
        self.sim.step(self.settle_steps)
        self.command_dropped = False
        self._sample_goal()

    # ------------------------------------------------------------------------------------------------- action
    def _apply_action(self, action: np.ndarray) -> None:
        if self.action_mode == "dmove":
            accepted = self.ecm.dmove(action)
        elif self.action_mode == "droll":
            accepted = self.ecm.droll(action)
        else:
            accepted = self.ecm.cvc(action)
        self.command_dropped = not accepted

    # ------------------------------------------------------------------------------------------------ picture
    def _camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if self._view is None:
            yaw, pitch = self.view_yaw_pitch
            fov, near, far = self.view_fov_near_far
            width, height = self.render_size
            view = self.sim.call(
                pb.computeViewMatrixFromYawPitchRoll, list(self.view_target), self.view_distance, yaw, pitch, 0.0, 2
            )
            self._view = (view, self.sim.call(pb.computeProjectionMatrixFOV, fov, width / height, near, far))
        return self._view

    def render(self) -> np.ndarray | None:
        """A 640x480 third-person picture (``render_mode="rgb_array"``).

        Tasks about the endoscope view (``picture_with_endoscope``) append that view, 480x480, on the right (SurRoL
        does so for the tracking tasks; MisOrient shows it too, as its goal is the orientation of that view).
        """
        if self.render_mode != "rgb_array":
            return None
        width, height = self.render_size
        view, projection = self._camera()
        hidden = self.hideable.show_all()
        rgb, _ = self.sim.render(width, height, view, projection)
        if self.picture_with_endoscope:
            endoscope, _ = self.endoscope.render(self.ecm.joints(), size=height, shadow=True)
            rgb = np.concatenate([rgb, endoscope], axis=1)
        self.hideable.hide(hidden)
        return rgb


class TrackingEnv(ECMEnv):
    """Base of StaticTrack and ActiveTrack: a target cube among 18 distractors, seen through the endoscope.

    Observation (10): robot state (6: camera eye in the RCM frame, m, and camera-frame Euler angles there) | target in
    view (0/1) | normalised image centroid of the target (2; x right, y down, image centre 0, image edges +-1) | ``w_z``,
    the last roll-correction rate of the camera controller.

    ``w_z = 25 * delta * exp(-0.1 * |h|)`` where ``delta`` is the camera roll w.r.t. its zero-joint orientation and
    ``h`` the pixel-error vector. In SurRoL only the scripted expert writes ``h``, so ``w_z`` (which enters the
    observation, StaticTrack's achieved goal and ActiveTrack's reward) depends on whether the expert was queried: during
    RL ``h`` stays 0 and ``w_z = 25 * delta``. That is the default here too (``h`` is cleared at reset and kept
    between expert calls). With ``pixel_error_from_centroid=True``, ``h`` is computed every step from the current
    centroid, ``h = (c_x * 256, c_y * 256)`` (the expert's formula), so ``w_z`` is a function of the state alone.

    Expert: image-based visual servo on the centroid, SurRoL's law: ``h = (c_x W, c_y H)`` (W = H = 256); no motion
    when ``|h| < servo_dead_zone`` and ``|w_z| < 0.1``; otherwise the least-norm camera velocity
    ``servo_gain * L^+ h / 0.01`` for the interaction matrix ``L = [[-f, 0, u], [0, -f, v]]`` (unit depth,
    ``f`` = 221.7 px), scaled down to max-norm 1, times ``servo_scale``. Calling it writes ``h`` into the camera
    controller, as in SurRoL.

    :param render_mode: ``None``, ``"rgb_array"`` (the picture shows the endoscope view on the right) or ``"human"``
    :param pixel_error_from_centroid: compute ``h`` from the centroid every step instead of only in the expert
    """

    action_mode: ClassVar[str] = "cVc"
    picture_with_endoscope: ClassVar[bool] = True
    observation_high: ClassVar[tuple[float, ...]] = (
        *ROBOT_STATE_HIGH,
        1.0,
        camera.CENTROID_LIMIT,
        camera.CENTROID_LIMIT,
        WZ_LIMIT,
    )
    cube_count: ClassVar[int] = 19
    cube_size: ClassVar[float]
    pinned_target: ClassVar[bool] = False
    servo_gain: ClassVar[float]
    servo_dead_zone: ClassVar[float]
    servo_scale: ClassVar[float]

    def __init__(self, render_mode: str | None = None, pixel_error_from_centroid: bool = False):
        self.pixel_error_from_centroid = bool(pixel_error_from_centroid)
        self.in_view = False
        self.centroid = np.zeros(2)
        super().__init__(render_mode)

    def _build_objects(self) -> None:
        self.cubes = Cubes(self.sim, self.cube_count, self.cube_size, self.hideable, pinned_target=self.pinned_target)

    def _reset_task(self) -> None:
        super()._reset_task()
        self.cubes.rest()

    def _apply_action(self, action: np.ndarray) -> None:
        if self.pixel_error_from_centroid:
            self.ecm.pixel_error = self.centroid * np.array([camera.WIDTH, camera.HEIGHT])
        super()._apply_action(action)

    def _after_physics(self) -> None:
        self.cubes.recover()

    def _tracking_observation(self) -> np.ndarray:
        """The 10-value observation; also refreshes :attr:`in_view` and :attr:`centroid`."""
        joints = self.ecm.joints()
        self.in_view, self.centroid = self.endoscope.centroid(joints, self.cubes)
        return np.concatenate([self.ecm.state(joints), [float(self.in_view)], self.centroid, [self.ecm.wz]]).astype(np.float32)

    def _servo(self, observation: np.ndarray) -> np.ndarray:
        """The visual-servo expert's action for a 10-value observation."""
        centroid, wz = np.asarray(observation[7:9], dtype=np.float64), float(observation[9])
        pixel_error = centroid * np.array([camera.WIDTH, camera.HEIGHT])
        self.ecm.pixel_error = pixel_error
        if np.linalg.norm(pixel_error) < self.servo_dead_zone and abs(wz) < 0.1:
            return np.zeros(3, dtype=np.float32)
        u, v = pixel_error
        interaction = np.array([[-camera.FOCAL, 0.0, u], [0.0, -camera.FOCAL, v]])
        action = self.servo_gain * np.linalg.pinv(interaction) @ pixel_error / 0.01
        action /= max(1.0, float(np.max(np.abs(action))))
        return (self.servo_scale * action).astype(np.float32)
