"""MisOrient: roll the endoscope until its view of the ground is upright with respect to a reference view."""

from __future__ import annotations

import numpy as np

from surgical_envs.base import GoalTask
from surgical_envs.ecm import kinematics as kin
from surgical_envs.ecm.arm import DROLL_STEP, TIP_DISTANCE
from surgical_envs.ecm.env import EcmGoalEnv, goal_space
from surgical_envs.ecm.robot import ROBOT_STATE_HIGH, EcmRobot
from surgical_envs.ecm.scene import Hideable
from surgical_envs.sim import Simulation

#: the two pinhole cameras of the misorientation measure: current view (512 x 512, vertical fov 60 deg) and
#: reference view (1920 x 1080, fov 120 deg); only directions matter, so intrinsics and mirroring cancel out, but the
#: values are kept to state the measure as SurRoL defines it
CURRENT_FOCAL = (512 / 2) / np.tan(np.deg2rad(30.0))
REFERENCE_FOCAL = (1920 / 2) / np.tan(np.deg2rad(60.0))


def _image_axes(position: np.ndarray, rotation: np.ndarray, focal: float, point: np.ndarray) -> np.ndarray:
    """2x2 matrix whose columns are the image displacements of ``point + 0.1 x`` and ``point + 0.1 y`` from ``point``."""
    points = point + np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    local = (points - position) @ rotation
    pixels = -focal * local[:, :2] / local[:, 2:3]
    return (pixels[1:] - pixels[0]).T


def misorientation(
    position: np.ndarray, rotation: np.ndarray, reference_position: np.ndarray, reference_rotation: np.ndarray
) -> float:
    """Signed in-plane misorientation (rad) of a camera pose w.r.t. a reference camera pose, SurRoL's measure.

    The optical axis (camera z) meets the ground plane ``z = 0`` at ``P``; the world x- and y-directions at ``P`` are
    projected into both cameras, and the linear part ``M`` of the exact affine map taking the current image directions
    to the reference ones gives the angle ``-atan2(M10 - M01, M00 + M11)`` (the rotation of ``M``'s polar factor).
    Images are mirrored in both axes as in SurRoL (the sign flip of the pixel coordinates).
    """
    axis = rotation[:, 2]
    # a camera looking level or upwards never meets the ground: measure at 1 m along the axis instead
    depth = -position[2] / axis[2] if axis[2] < -1e-6 else 1.0
    point = position + max(depth, 1e-3) * axis
    current = _image_axes(position, rotation, CURRENT_FOCAL, point)
    reference = _image_axes(reference_position, reference_rotation, REFERENCE_FOCAL, point)
    linear = reference @ np.linalg.inv(current)
    return float(-np.arctan2(linear[1, 0] - linear[0, 1], linear[0, 0] + linear[1, 1]))


class MisOrientTask(GoalTask):
    """Roll the camera so that the ground looks as it does from the zero-joint pose (SurRoL's MisOrient).

    * Start: joints uniform in yaw [-45, 45] deg, pitch [-22.5, 33.2] deg, insertion [0, 0.24] m, roll [-45, 45] deg.
    * Observation (9): robot state (6, RCM frame) | camera-frame Euler angles in the world (3).
    * Achieved goal (1): misorientation w.r.t. the camera at zero joints (rad, see :func:`misorientation`);
      desired goal 0. Reward ``success - 1`` with success ``|achieved| < 0.01`` rad.
    * Expert: ``a = clip(0.3 * m / 3 deg, -1, 1)``. SurRoL's ``0.3 * clip(m / 3 deg, -1, 1)`` is the same within 3 deg
      but caps the roll speed at 0.9 deg per step, so starts beyond about 40 deg cannot finish in 50 steps (12 % of
      200 seeded episodes fail); here the cap is the full action, i.e. up to 2.8 deg per step.

    :param sim: the world
    :param robot: the ECM ('droll')
    :param hideable: visibility switch of the scene (the task adds nothing hideable)
    """

    JOINTS_LOW = (np.deg2rad(-45.0), np.deg2rad(-22.5), 0.0, np.deg2rad(-45.0))
    JOINTS_HIGH = (np.deg2rad(45.0), np.deg2rad(33.2), 0.24, np.deg2rad(45.0))
    EXPERT_GAIN = 0.3

    def __init__(self, sim: Simulation, robot: EcmRobot, hideable: Hideable):
        super().__init__(distance_threshold=0.01)
        self.arm = robot.arm
        self.observation_space = goal_space((*ROBOT_STATE_HIGH, np.pi, np.pi, np.pi), (np.pi,))
        reference = self.arm.end_frame(np.zeros(4))
        #: the reference camera: look-at point and rotation at zero joints
        self.reference = (reference[:3, 3] + TIP_DISTANCE * reference[:3, 2], self.arm.camera_rotation(np.zeros(4)))

    def initial_joints(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.JOINTS_LOW, self.JOINTS_HIGH)

    def place_objects(self, rng: np.random.Generator, seeded: bool) -> None:
        """Nothing to place: the ground is the scene."""

    def start(self, rng: np.random.Generator) -> None:
        """The goal is always 0."""

    def before_action(self) -> None:
        """Nothing to prepare."""

    def after_physics(self) -> None:
        """Nothing moves by itself."""

    def observe(self) -> dict[str, np.ndarray]:
        joints = self.arm.joints()
        frame = self.arm.end_frame(joints)
        rotation = self.arm.camera_rotation(joints)
        angle = misorientation(frame[:3, 3] + TIP_DISTANCE * frame[:3, 2], rotation, *self.reference)
        return {
            "observation": np.concatenate([self.arm.state(joints), kin.euler_from_matrix(rotation)]).astype(np.float32),
            "achieved_goal": np.array([angle], dtype=np.float32),
            "desired_goal": np.zeros(1, dtype=np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Roll servo on the misorientation angle (see the class docstring)."""
        angle = float(np.asarray(obs["achieved_goal"]).reshape(-1)[0])
        return np.array([np.clip(self.EXPERT_GAIN * angle / DROLL_STEP, -1.0, 1.0)], dtype=np.float32)


class MisOrient(EcmGoalEnv):
    """MisOrient-v0: the ECM in 'droll' mode (camera roll joint += 3 deg per unit); see :class:`MisOrientTask`. 50 steps
    per episode.

    :param render_mode: ``None``, ``"rgb_array"`` (the picture shows the endoscope view on the right) or ``"human"``
    """

    def __init__(self, render_mode: str | None = None):
        super().__init__(MisOrientTask, "droll", render_mode, picture_with_endoscope=True)
