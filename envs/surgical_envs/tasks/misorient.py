"""MisOrient: roll the endoscope until its view of the ground is upright with respect to a reference view."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from surgical_envs.base import SurgicalGoalEnv
from surgical_envs.ecm import kinematics as kin
from surgical_envs.ecm.arm import DROLL_STEP, TIP_DISTANCE
from surgical_envs.ecm.env import ROBOT_STATE_HIGH, ECMEnv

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


class MisOrient(ECMEnv, SurgicalGoalEnv):
    """Roll the camera so that the ground looks as it does from the zero-joint pose (SurRoL's MisOrient).

    * Action (1, 'droll'): camera roll joint += 3 deg per unit.
    * Start: joints uniform in yaw [-45, 45] deg, pitch [-22.5, 33.2] deg, insertion [0, 0.24] m, roll [-45, 45] deg.
    * Observation (9): robot state (6, RCM frame) | camera-frame Euler angles in the world (3).
    * Achieved goal (1): misorientation w.r.t. the camera at zero joints (rad, see :func:`misorientation`);
      desired goal 0. Reward ``success - 1`` with success ``|achieved| < 0.01`` rad; 50 steps per episode.
    * Expert: ``a = clip(0.3 * m / 3 deg, -1, 1)``. SurRoL's ``0.3 * clip(m / 3 deg, -1, 1)`` is the same within 3 deg
      but caps the roll speed at 0.9 deg per step, so starts beyond about 40 deg cannot finish in 50 steps (12 % of
      200 seeded episodes fail); here the cap is the full action, i.e. up to 2.8 deg per step.

    :param render_mode: ``None``, ``"rgb_array"`` (the picture shows the endoscope view on the right) or ``"human"``
    """

    action_mode: ClassVar[str] = "droll"
    picture_with_endoscope: ClassVar[bool] = True
    observation_high: ClassVar[tuple[float, ...]] = (*ROBOT_STATE_HIGH, np.pi, np.pi, np.pi)
    goal_high: ClassVar[tuple[float, ...]] = (np.pi,)
    distance_threshold: ClassVar[float] = 0.01
    joints_low: ClassVar[tuple[float, ...]] = (np.deg2rad(-45.0), np.deg2rad(-22.5), 0.0, np.deg2rad(-45.0))
    joints_high: ClassVar[tuple[float, ...]] = (np.deg2rad(45.0), np.deg2rad(33.2), 0.24, np.deg2rad(45.0))
    expert_gain: ClassVar[float] = 0.3

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        reference = self.ecm.end_frame(np.zeros(4))
        self._reference = (reference[:3, 3] + TIP_DISTANCE * reference[:3, 2], self.ecm.camera_rotation(np.zeros(4)))

    def _initial_joints(self) -> np.ndarray:
        return self.np_random.uniform(self.joints_low, self.joints_high)

    def _get_obs(self) -> dict[str, np.ndarray]:
        joints = self.ecm.joints()
        frame = self.ecm.end_frame(joints)
        rotation = self.ecm.camera_rotation(joints)
        angle = misorientation(frame[:3, 3] + TIP_DISTANCE * frame[:3, 2], rotation, *self._reference)
        return {
            "observation": np.concatenate([self.ecm.state(joints), kin.euler_from_matrix(rotation)]).astype(np.float32),
            "achieved_goal": np.array([angle], dtype=np.float32),
            "desired_goal": np.zeros(1, dtype=np.float32),
        }

    def expert_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Roll servo on the misorientation angle (see the class docstring)."""
        angle = float(np.asarray(obs["achieved_goal"]).reshape(-1)[0])
        return np.array([np.clip(self.expert_gain * angle / DROLL_STEP, -1.0, 1.0)], dtype=np.float32)
