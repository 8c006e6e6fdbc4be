"""Closed-form kinematics of the dVRK Patient Side Manipulator (PSM).

Frames and joint values follow the published modified-DH model of the PSM (six joints: outer yaw, outer pitch,
insertion, tool roll, wrist pitch, wrist yaw). The chain starts at the remote centre of motion (RCM) and ends at the
wrist-yaw frame, which is the end-effector (EEF) frame the controller works with. Lengths are in metres, angles in
radians; the arm class multiplies lengths by the task scaling.

The RCM geometry makes the inverse kinematics analytic: the yaw axis and the EEF position fix the wrist centre, the
wrist centre fixes the shaft direction (outer yaw, pitch) and insertion, and the remaining rotation is a fixed
Z-X-Z-X-Z product that gives roll, wrist pitch and wrist yaw with ``atan2``. It is exact and takes a few microseconds,
where an iterative solver needs up to 200 iterations.
"""

from __future__ import annotations

import math

import numpy as np

#: RCM position in the PSM base frame (the yaw and pitch axes meet there)
RCM_OFFSET = (0.0, 0.4864, 0.0)
#: the insertion frame sits this far back along the shaft from the RCM at zero insertion
INSERTION_OFFSET = 0.4318
#: tool-roll joint (wrist centre) distance from the insertion frame
ROLL_OFFSET = 0.4162
#: wrist pitch axis to wrist yaw axis
PITCH_TO_YAW = 0.0091
#: wrist yaw axis to the jaw tip, along the EEF +y axis
YAW_TO_TIP = 0.0102

#: software joint limits (q1 yaw, q2 pitch, q3 insertion [m], q4 roll, q5 wrist pitch, q6 wrist yaw)
JOINT_LOWER = np.array([math.radians(-91), math.radians(-53), 0.0, math.radians(-260), math.radians(-80), math.radians(-80)])
JOINT_UPPER = np.array([math.radians(91), math.radians(53), 0.24, math.radians(260), math.radians(80), math.radians(80)])

_HALF_PI = 0.5 * math.pi
_WRIST = INSERTION_OFFSET - ROLL_OFFSET  # wrist centre lies (q3 - _WRIST) beyond the RCM


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: fixed parts of the six joint transforms (parent frame -> joint frame, before the joint motion about/along z)
JOINT_FRAMES: tuple[tuple[np.ndarray, np.ndarray], ...] = (
    (np.zeros(3), _rot_x(_HALF_PI) @ _rot_z(_HALF_PI)),
    (np.zeros(3), _rot_x(-_HALF_PI) @ _rot_z(-_HALF_PI)),
    (_rot_x(_HALF_PI) @ np.array([0.0, 0.0, -INSERTION_OFFSET]), _rot_x(_HALF_PI)),
    (np.array([0.0, 0.0, ROLL_OFFSET]), np.eye(3)),
    (np.zeros(3), _rot_x(-_HALF_PI) @ _rot_z(-_HALF_PI)),
    (np.array([PITCH_TO_YAW, 0.0, 0.0]), _rot_x(-_HALF_PI) @ _rot_z(-_HALF_PI)),
)


def forward(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """EEF (wrist-yaw frame) pose in the RCM frame.

    :param q: the six joint values (insertion in metres)
    :return: position (3,) in metres and rotation matrix (3, 3)
    """
    pos = np.zeros(3)
    rot = np.eye(3)
    for i, (offset, fixed) in enumerate(JOINT_FRAMES):
        pos = pos + rot @ offset
        rot = rot @ fixed
        if i == 2:
            pos = pos + rot[:, 2] * q[2]
        else:
            rot = rot @ _rot_z(q[i])
    return pos, rot


def inverse(pos: np.ndarray, rot: np.ndarray) -> np.ndarray | None:
    """Joint values that put the EEF at a pose given in the RCM frame.

    Angles are wrapped to (-pi, pi] as the dVRK software does. Written with scalar arithmetic: it runs every step,
    and numpy's per-call overhead on 3-vectors would dominate.

    :param pos: EEF position (3,) in metres
    :param rot: EEF rotation matrix (3, 3)
    :return: the six joint values, or ``None`` when the pose is degenerate (EEF on the yaw axis through the RCM)
    """
    px, py, pz = float(pos[0]), float(pos[1]), float(pos[2])
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot.tolist()
    # the wrist-pitch link points from the wrist centre to the EEF, perpendicular to the yaw axis (third column), in
    # the plane that holds the yaw axis and the RCM
    along = px * r02 + py * r12 + pz * r22
    ux, uy, uz = px - along * r02, py - along * r12, pz - along * r22
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    if norm < 1e-9:
        return None
    k = PITCH_TO_YAW / norm
    wx, wy, wz = px - k * ux, py - k * uy, pz - k * uz
    depth = math.sqrt(wx * wx + wy * wy + wz * wz)
    if depth < 1e-9:
        return None
    sx, sy, sz = wx / depth, wy / depth, wz / depth
    q1 = math.atan2(sx, -sz)
    q2 = math.atan2(-sy, math.hypot(sx, sz))
    s1, c1, s2, c2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
    # m = R3^T rot, R3 = [[-s1 s2, -c1, s1 c2], [-c2, 0, -s2], [s2 c1, -s1, -c1 c2]] (shaft frame); only five entries
    # of m are needed
    a0, a1, a2 = -s1 * s2, -c2, s2 * c1
    b0, b2 = -c1, -s1
    c0, c1_, c2_ = s1 * c2, -s2, -c1 * c2
    m02 = a0 * r02 + a1 * r12 + a2 * r22
    m12 = b0 * r02 + b2 * r22
    m20 = c0 * r00 + c1_ * r10 + c2_ * r20
    m21 = c0 * r01 + c1_ * r11 + c2_ * r21
    m22 = c0 * r02 + c1_ * r12 + c2_ * r22
    s5 = -math.hypot(m02, m12)  # sin(q5 - pi/2) < 0 inside the wrist-pitch limits
    two_pi = 2.0 * math.pi
    return np.array(
        [
            q1,
            q2,
            depth + _WRIST,
            math.remainder(math.atan2(m12, m02), two_pi),
            math.remainder(math.atan2(s5, -m22) + _HALF_PI, two_pi),
            math.remainder(math.atan2(-m21, m20) + _HALF_PI, two_pi),
        ]
    )


_LIMITS = tuple(zip(JOINT_LOWER.tolist(), JOINT_UPPER.tolist(), strict=True))


def within_limits(q: np.ndarray) -> bool:
    """Whether all six joint values respect the software limits."""
    return all(low <= v <= high for v, (low, high) in zip(q.tolist(), _LIMITS, strict=True))
