"""What StaticTrack and ActiveTrack share: the cube scene, the endoscope centroid observation, the visual-servo expert.

Observation (10): robot state (6: camera eye in the RCM frame, m, and camera-frame Euler angles there) | target in
view (0/1) | normalised image centroid of the target (2; x right, y down, image centre 0, image edges +-1) | ``w_z``,
the last roll-correction rate of the camera controller.

``w_z = 25 * delta * exp(-0.1 * |h|)`` where ``delta`` is the camera roll w.r.t. its zero-joint orientation and ``h``
the pixel-error vector. In SurRoL only the scripted expert writes ``h``, so ``w_z`` (which enters the observation,
StaticTrack's achieved goal and ActiveTrack's reward) depends on whether the expert was queried: during RL ``h`` stays
0 and ``w_z = 25 * delta``. That is the default here too (``h`` is cleared at reset and kept between expert calls).
With ``pixel_error_from_centroid=True``, ``h`` is computed every step from the current centroid,
``h = (c_x * 256, c_y * 256)`` (the expert's formula), so ``w_z`` is a function of the state alone.

Expert: image-based visual servo on the centroid, SurRoL's law: ``h = (c_x W, c_y H)`` (W = H = 256); no motion when
``|h| < dead_zone`` and ``|w_z| < 0.1``; otherwise the least-norm camera velocity ``gain * L^+ h / 0.01`` for the
interaction matrix ``L = [[-f, 0, u], [0, -f, v]]`` (unit depth, ``f`` = 221.7 px), scaled down to max-norm 1, times
``scale``. Calling it writes ``h`` into the camera controller, as in SurRoL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surgical_envs.ecm import camera
from surgical_envs.ecm.arm import WZ_LIMIT
from surgical_envs.ecm.robot import ROBOT_STATE_HIGH, EcmRobot
from surgical_envs.ecm.scene import Cubes, Hideable
from surgical_envs.sim import Simulation

#: bounds of the 10-value observation
OBSERVATION_HIGH = (*ROBOT_STATE_HIGH, 1.0, camera.CENTROID_LIMIT, camera.CENTROID_LIMIT, WZ_LIMIT)
#: the cubes: the target and 18 distractors
CUBE_COUNT = 19


@dataclass(frozen=True)
class Servo:
    """Constants of the visual-servo expert.

    :param gain: gain on the least-norm camera velocity
    :param dead_zone: no motion while ``|h|`` (pixels) is below this and ``|w_z| < 0.1``
    :param scale: output scale after the max-norm clip
    """

    gain: float
    dead_zone: float
    scale: float


class Tracking:
    """A target cube among 18 distractors, seen through the endoscope (see the module docstring).

    :param sim: the world
    :param robot: the ECM with its endoscope
    :param hideable: visibility switch the cubes register with
    :param cube_size: edge of every cube (m)
    :param servo: the expert's constants
    :param pixel_error_from_centroid: compute ``h`` from the centroid every step instead of only in the expert
    :param pinned_target: build the target so that a constraint can pin it to the world
    """

    def __init__(
        self,
        sim: Simulation,
        robot: EcmRobot,
        hideable: Hideable,
        cube_size: float,
        servo: Servo,
        pixel_error_from_centroid: bool = False,
        pinned_target: bool = False,
    ):
        self.robot = robot
        self.servo = servo
        self.pixel_error_from_centroid = bool(pixel_error_from_centroid)
        self.in_view = False
        self.centroid = np.zeros(2)
        self.cubes = Cubes(sim, CUBE_COUNT, cube_size, hideable, pinned_target=pinned_target)

    def before_action(self) -> None:
        """With ``pixel_error_from_centroid``, hand the current centroid's pixel error to the camera controller."""
        if self.pixel_error_from_centroid:
            self.robot.arm.set_pixel_error(self.centroid * np.array([camera.WIDTH, camera.HEIGHT]))

    def observe(self) -> np.ndarray:
        """The 10-value observation; also refreshes :attr:`in_view` and :attr:`centroid`."""
        arm = self.robot.arm
        joints = arm.joints()
        self.in_view, self.centroid = self.robot.endoscope.centroid(joints, self.cubes)
        return np.concatenate([arm.state(joints), [float(self.in_view)], self.centroid, [arm.wz]]).astype(np.float32)

    def expert_action(self, observation: np.ndarray) -> np.ndarray:
        """The visual-servo expert's action for a 10-value observation."""
        centroid, wz = np.asarray(observation[7:9], dtype=np.float64), float(observation[9])
        pixel_error = centroid * np.array([camera.WIDTH, camera.HEIGHT])
        self.robot.arm.set_pixel_error(pixel_error)
        if np.linalg.norm(pixel_error) < self.servo.dead_zone and abs(wz) < 0.1:
            return np.zeros(3, dtype=np.float32)
        u, v = pixel_error
        interaction = np.array([[-camera.FOCAL, 0.0, u], [0.0, -camera.FOCAL, v]])
        action = self.servo.gain * np.linalg.pinv(interaction) @ pixel_error / 0.01
        action /= max(1.0, float(np.max(np.abs(action))))
        return (self.servo.scale * action).astype(np.float32)
