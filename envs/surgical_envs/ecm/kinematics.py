"""Analytic kinematics of the dVRK Endoscope Camera Manipulator (ECM), in plain numpy.

The ECM is a remote-centre-of-motion (RCM) arm: outer yaw ``q1``, outer pitch ``q2`` (both rotate the shaft about the RCM
point), insertion ``q3`` (metres, along the shaft) and camera roll ``q4``. Its modified Denavit-Hartenberg (Craig)
parameters, link ``i`` being ``Rx(alpha) Tx(a) Rz(theta + offset) Tz(d)``, are

=====  ======  ===  ===============  ============  ====
joint  alpha   a    d                theta offset  type
=====  ======  ===  ===============  ============  ====
q1     +pi/2   0    0                +pi/2         R
q2     -pi/2   0    0                -pi/2         R
q3     +pi/2   0    -0.3822 + q3     0             P
q4     0       0    0.3829           0             R
=====  ======  ===  ===============  ============  ====

Frame 0 is the RCM frame; the last frame ("end frame") is the camera frame: its origin is the camera eye, which sits
``q3 + 0.0007`` m beyond the RCM along the shaft, and its z-axis is the optical axis. All functions here work in the RCM
frame; :class:`surgical_envs.ecm.arm.ECM` places that frame in the world.
"""

from __future__ import annotations

import numpy as np

MDH_ALPHA = np.array([np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
MDH_D = np.array([0.0, 0.0, -0.3822, 0.3829])
MDH_OFFSET = np.array([np.pi / 2, -np.pi / 2, 0.0, 0.0])
#: index of the prismatic (insertion) joint
PRISMATIC = 2
#: distance from the RCM to the camera eye at zero insertion (-0.3822 + 0.3829)
EYE_OFFSET = float(MDH_D[2] + MDH_D[3])


def rot_x(angle: float) -> np.ndarray:
    """Rotation matrix about x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation matrix about y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation matrix about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def link_transform(index: int, q: float) -> np.ndarray:
    """Homogeneous transform from frame ``index`` to frame ``index + 1`` at joint value ``q``."""
    theta = MDH_OFFSET[index] + (0.0 if index == PRISMATIC else q)
    d = MDH_D[index] + (q if index == PRISMATIC else 0.0)
    transform = np.eye(4)
    transform[:3, :3] = rot_x(MDH_ALPHA[index]) @ rot_z(theta)
    transform[:3, 3] = rot_x(MDH_ALPHA[index]) @ np.array([0.0, 0.0, d])
    return transform


def forward_frames(q: np.ndarray) -> list[np.ndarray]:
    """Frames 1..4 (4x4, in the RCM frame) for joints ``q``; the last one is the camera frame."""
    frames = []
    transform = np.eye(4)
    for i in range(4):
        transform = transform @ link_transform(i, q[i])
        frames.append(transform)
    return frames


def jacobian(frames: list[np.ndarray]) -> np.ndarray:
    """Geometric Jacobian (6x4) of the camera frame in the RCM frame, rows linear then angular velocity.

    :param frames: the frames of :func:`forward_frames` at the joint values of interest
    """
    stacked = np.array(frames)
    axes, origins = stacked[:, :3, 2], stacked[:, :3, 3]
    jac = np.vstack([np.cross(axes, origins[-1] - origins).T, axes.T])
    jac[:, PRISMATIC] = np.concatenate([axes[PRISMATIC], np.zeros(3)])
    return jac


def inverse_position(eye: np.ndarray) -> np.ndarray:
    """Yaw, pitch and insertion that put the camera eye at ``eye`` (RCM frame); closed form, exact.

    The eye lies on the shaft, whose direction in the RCM frame is ``(sin q1 cos q2, -sin q2, -cos q1 cos q2)``: the
    eye's direction from the RCM fixes yaw and pitch and its distance fixes the insertion.
    """
    distance = float(np.linalg.norm(eye))
    direction = eye / max(distance, 1e-12)
    q2 = float(np.arcsin(np.clip(-direction[1], -1.0, 1.0)))
    q1 = float(np.arctan2(direction[0], -direction[2]))
    return np.array([q1, q2, distance - EYE_OFFSET])


def euler_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z Euler angles (roll, pitch, yaw; ``R = Rz Ry Rx``), PyBullet's convention."""
    pitch = np.arcsin(np.clip(-rotation[2, 0], -1.0, 1.0))
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([roll, pitch, yaw])
