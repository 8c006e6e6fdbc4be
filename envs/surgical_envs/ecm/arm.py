"""The dVRK Endoscope Camera Manipulator (ECM) as a PyBullet multibody built from primitives, and its three action modes.

Link indices of the body: 0 yaw, 1 pitch, 2 insertion, 3 camera roll (the end-effector: its origin is the camera eye,
its frame is the MDH end frame), 4 tip (fixed, 20 mm ahead on the optical axis: the camera look-at point). The pitch
parallelogram of the real arm is not modelled: the pitch link rotates about the remote centre directly, which is what
the parallelogram achieves, so the kinematics are the same.

Poses are computed from the analytic MDH model (:mod:`surgical_envs.ecm.kinematics`) with the joint values read from
the physics; the body's link frames coincide with the MDH frames, so both agree (tested).

Joint motors run PyBullet's position control with its default gains and force, as SurRoL does: a target is reached to
about 92 % within one 0.1 s env step, so a unit ``dmove`` moves the camera by about 9 mm, not 10 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from surgical_envs.ecm import kinematics as kin
from surgical_envs.sim import Simulation

#: world pose of the ECM base: position, and a pitch of +30 deg about the world y-axis
BASE_POSITION = np.array([-0.05, 0.0, 1.0024])
BASE_ROTATION = kin.rot_y(np.pi / 6)
#: remote centre of motion in the base frame; the RCM frame is the base frame turned by -90 deg about z
RCM_IN_BASE = np.array([0.6126, 0.0, 0.1016])
RCM_ROTATION_IN_BASE = kin.rot_z(-np.pi / 2)
#: camera eye (link 3) to look-at point (link 4), metres along the optical axis
TIP_DISTANCE = 0.02
#: rotation from the end-effector frame (link 3) to SurRoL's camera frame (its "tip" link, turned -90 deg about z)
EEF_TO_CAMERA = kin.rot_z(-np.pi / 2)

#: software joint limits (yaw, pitch, insertion, roll): a command outside them is dropped for that step
SOFT_LOW = np.array([-np.pi / 2, np.deg2rad(-45.0), -0.01, -np.inf])
SOFT_HIGH = np.array([np.pi / 2, np.deg2rad(66.4), 0.254, np.inf])
#: mechanical range of the real arm (the dVRK URDF limits): accepted targets are held inside it
HARD_LOW = np.array([-np.pi / 2, -0.784, 0.0, -np.pi / 2])
HARD_HIGH = np.array([np.pi / 2, 1.158, 0.254, np.pi / 2])

#: Cartesian step of the ``dmove`` mode, metres per unit action
DMOVE_STEP = 0.01
#: camera speed of the ``cVc`` mode per unit action, and the gain from the joint-velocity solution to a joint step
CVC_SPEED = 0.01
CVC_GAIN = 0.05
#: gain and decay of the camera-roll correction ``w_z = 25 * delta * exp(-0.1 * |h|)``
ROLL_GAIN = 25.0
ROLL_DECAY = 0.1
#: largest possible ``|w_z|`` (the roll error is folded into [-pi/2, pi/2])
WZ_LIMIT = ROLL_GAIN * np.pi / 2
#: roll step of the ``droll`` mode per unit action
DROLL_STEP = np.deg2rad(3.0)

# The 'cVc' task: end-effector rates e = (v_z, w_x, w_y, w_z) -> camera-point velocity (its only lateral motion comes
# from rotation, as the end-effector may only slide along its axis), and -> camera-frame rotation rates; both constant.
_CAMERA_RATES = EEF_TO_CAMERA @ np.array([[0.0, 0.0, TIP_DISTANCE, 0.0], [0.0, -TIP_DISTANCE, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
_ROTATION_RATES = EEF_TO_CAMERA @ np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
_CAMERA_RATES_PINV = np.linalg.pinv(_CAMERA_RATES)
#: end-effector rates per unit roll correction w_z, inside the null space of the camera-point velocity
_ROLL_RATES = (np.eye(4) - _CAMERA_RATES_PINV @ _CAMERA_RATES) @ np.linalg.pinv(_ROTATION_RATES) @ np.array([0.0, 0.0, 1.0])

JOINTS = (0, 1, 2, 3)
EEF_LINK = 3
TIP_LINK = 4

_LIGHT = (0.86, 0.86, 0.88, 1.0)
_DARK = (0.18, 0.18, 0.2, 1.0)


@dataclass(frozen=True)
class _Part:
    """One primitive of a link: a box (``size`` = half extents) or a z-axis cylinder (``size`` = (radius, length))."""

    box: bool
    size: tuple[float, ...]
    position: tuple[float, float, float]
    colour: tuple[float, float, float, float] = _LIGHT


#: geometry per link, in the link (= MDH) frames; the shaft of the insertion link runs along its z-axis and ends just
#: behind the camera eye, so nothing of the arm enters the endoscope view
_LINK_PARTS: tuple[tuple[_Part, ...], ...] = (
    (_Part(False, (0.035, 0.32), (0.0, 0.0, 0.46)),),
    (
        _Part(True, (0.02, 0.23, 0.02), (0.30, 0.23, 0.0)),
        _Part(True, (0.13, 0.02, 0.02), (0.17, 0.44, 0.0)),
        _Part(True, (0.012, 0.17, 0.015), (0.045, 0.27, 0.0)),
    ),
    (_Part(True, (0.03, 0.025, 0.04), (0.015, 0.0, 0.0)), _Part(False, (0.005, 0.34), (0.0, 0.0, 0.21), _DARK)),
    (_Part(False, (0.0065, 0.014), (0.0, 0.0, -0.0075), _DARK),),
)
_LINK_MASSES = (1.0, 1.0, 0.5, 0.05)


def _quaternion(rotation: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation matrix."""
    return Rotation.from_matrix(rotation).as_quat().tolist()


def _shapes(sim: Simulation, parts: tuple[_Part, ...]) -> tuple[int, int]:
    """A (collision, visual) shape pair made of ``parts``."""
    kinds = [pb.GEOM_BOX if part.box else pb.GEOM_CYLINDER for part in parts]
    sizes = {
        "halfExtents": [list(part.size) if part.box else [0.0, 0.0, 0.0] for part in parts],
        "radii": [0.0 if part.box else part.size[0] for part in parts],
        "lengths": [0.0 if part.box else part.size[1] for part in parts],
    }
    positions = [list(part.position) for part in parts]
    collision = sim.call(pb.createCollisionShapeArray, kinds, collisionFramePositions=positions, **sizes)
    colours = [list(part.colour) for part in parts]
    visual = sim.call(pb.createVisualShapeArray, kinds, visualFramePositions=positions, rgbaColors=colours, **sizes)
    return collision, visual


class ECM:
    """The endoscope camera arm in a :class:`~surgical_envs.sim.Simulation`, with SurRoL's action modes.

    Besides the joint state the arm keeps two values of SurRoL's camera controller: ``pixel_error`` (the vector ``h``
    of the roll-correction decay, set by the visual-servo experts through :meth:`set_pixel_error`) and ``wz``, the last
    roll-correction rate.

    :param sim: the world to build the arm in
    """

    def __init__(self, sim: Simulation):
        self.sim = sim
        #: RCM frame in the world (4x4)
        self.rcm = np.eye(4)
        self.rcm[:3, :3] = BASE_ROTATION @ RCM_ROTATION_IN_BASE
        self.rcm[:3, 3] = BASE_POSITION + BASE_ROTATION @ RCM_IN_BASE
        self._frames_of: tuple[bytes, list[np.ndarray]] = (b"", [])
        self.body = self._build()
        #: camera rotation (world) at zero joints: the reference of the roll correction
        self.reference_camera_rotation = self.camera_rotation(np.zeros(4))
        self.pixel_error = np.zeros(2)
        self.wz = 0.0
        self.targets = np.zeros(4)

    def _build(self) -> int:
        _, base_visual = _shapes(
            self.sim,
            (
                _Part(True, (0.07, 0.08, 0.07), (-0.06, 0.0, RCM_IN_BASE[2])),
                _Part(True, (0.05, 0.05, 0.2), tuple(BASE_ROTATION.T @ np.array([-0.12, 0.0, 0.28]))),
            ),
        )
        link_frames = [kin.link_transform(i, 0.0) for i in range(4)]
        positions = [RCM_IN_BASE.tolist()] + [frame[:3, 3].tolist() for frame in link_frames[1:]] + [[0.0, 0.0, TIP_DISTANCE]]
        orientations = [_quaternion(RCM_ROTATION_IN_BASE @ link_frames[0][:3, :3])]
        orientations += [_quaternion(frame[:3, :3]) for frame in link_frames[1:]] + [[0.0, 0.0, 0.0, 1.0]]
        shapes = [_shapes(self.sim, parts) for parts in _LINK_PARTS]
        body = self.sim.call(
            pb.createMultiBody,
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=base_visual,
            basePosition=BASE_POSITION.tolist(),
            baseOrientation=_quaternion(BASE_ROTATION),
            linkMasses=[*_LINK_MASSES, 0.0],
            linkCollisionShapeIndices=[collision for collision, _ in shapes] + [-1],
            linkVisualShapeIndices=[visual for _, visual in shapes] + [-1],
            linkPositions=positions,
            linkOrientations=orientations,
            linkInertialFramePositions=[[0.0, 0.0, 0.0]] * 5,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 5,
            linkParentIndices=[0, 1, 2, 3, 4],
            linkJointTypes=[pb.JOINT_REVOLUTE, pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC, pb.JOINT_REVOLUTE, pb.JOINT_FIXED],
            linkJointAxis=[[0.0, 0.0, 1.0]] * 5,
        )
        # as in SurRoL's model only the pitch, insertion and camera links collide (the yaw link's shape only gives inertia)
        self.sim.call(pb.setCollisionFilterGroupMask, body, 0, 0, 0)
        return body

    # ------------------------------------------------------------------------------------------------- joints
    def reset(self, joints: np.ndarray) -> None:
        """Put the joints at ``joints`` at rest, hold them there, and clear the camera controller."""
        joints = np.asarray(joints, dtype=np.float64)
        for index, value in zip(JOINTS, joints, strict=True):
            self.sim.call(pb.resetJointState, self.body, index, float(value), 0.0)
        self.pixel_error = np.zeros(2)
        self.wz = 0.0
        self._command(joints)

    def set_pixel_error(self, pixel_error: np.ndarray) -> None:
        """The image error ``h`` (pixels) the roll correction decays with, from the next ``cVc`` command on."""
        self.pixel_error = np.asarray(pixel_error, dtype=np.float64)

    def joints(self) -> np.ndarray:
        """Current joint values (yaw, pitch, insertion in metres, roll)."""
        return np.array([state[0] for state in self.sim.call(pb.getJointStates, self.body, JOINTS)])

    def move_joints(self, joints: np.ndarray) -> bool:
        """Command joint targets; a command outside the software limits is dropped (the previous target stays).

        :return: whether the command was accepted
        """
        joints = np.asarray(joints, dtype=np.float64)
        if not (np.all(np.isfinite(joints)) and np.all(joints >= SOFT_LOW) and np.all(joints <= SOFT_HIGH)):
            return False
        self._command(joints)
        return True

    def _command(self, joints: np.ndarray) -> None:
        self.targets = np.clip(joints, HARD_LOW, HARD_HIGH)
        self.sim.call(pb.setJointMotorControlArray, self.body, JOINTS, pb.POSITION_CONTROL, targetPositions=self.targets)

    # -------------------------------------------------------------------------------------------------- poses
    def frames(self, joints: np.ndarray) -> list[np.ndarray]:
        """MDH frames 1..4 in the RCM frame (:func:`~surgical_envs.ecm.kinematics.forward_frames`), cached per joint value."""
        key = np.asarray(joints, dtype=np.float64).tobytes()
        if key != self._frames_of[0]:
            self._frames_of = (key, kin.forward_frames(joints))
        return self._frames_of[1]

    def end_frame(self, joints: np.ndarray) -> np.ndarray:
        """World pose (4x4) of the end-effector frame (link 3): origin at the camera eye, z along the optical axis."""
        return self.rcm @ self.frames(joints)[-1]

    def camera_rotation(self, joints: np.ndarray) -> np.ndarray:
        """World rotation of SurRoL's camera frame (its tip link) for ``joints``."""
        return self.end_frame(joints)[:3, :3] @ EEF_TO_CAMERA

    def eye_position(self, joints: np.ndarray) -> np.ndarray:
        """World position of the camera eye."""
        return self.end_frame(joints)[:3, 3]

    def to_rcm(self, point: np.ndarray) -> np.ndarray:
        """World point(s) ``(..., 3)`` in the RCM frame."""
        return (np.asarray(point) - self.rcm[:3, 3]) @ self.rcm[:3, :3]

    def state(self, joints: np.ndarray) -> np.ndarray:
        """SurRoL's robot state (6): camera-eye position in the RCM frame (m) and Euler angles of the camera frame there."""
        end = self.frames(joints)[-1]
        return np.concatenate([end[:3, 3], kin.euler_from_matrix(end[:3, :3] @ EEF_TO_CAMERA)])

    # ------------------------------------------------------------------------------------------- action modes
    def dmove(self, action: np.ndarray) -> bool:
        """'dmove': move the camera eye by ``DMOVE_STEP * action`` in the RCM frame (closed-form position IK)."""
        joints = self.joints()
        eye = self.frames(joints)[-1][:3, 3] + DMOVE_STEP * np.asarray(action)
        return self.move_joints(np.append(kin.inverse_position(eye), joints[3]))

    def droll(self, action: np.ndarray) -> bool:
        """'droll': turn the camera roll joint by ``DROLL_STEP * action``."""
        joints = self.joints()
        joints[3] += DROLL_STEP * float(np.asarray(action).reshape(-1)[0])
        return self.move_joints(joints)

    def roll_error(self, joints: np.ndarray) -> float:
        """In-plane roll of the camera w.r.t. its zero-joint orientation, from the world-xy blocks of both rotations."""
        r1, r2 = self.reference_camera_rotation, self.camera_rotation(joints)
        x = r1[0, 0] * r2[1, 0] - r1[1, 0] * r2[0, 0] + r1[0, 1] * r2[1, 1] - r1[1, 1] * r2[0, 1]
        y = r1[0, 0] * r2[1, 1] - r1[1, 0] * r2[0, 1] - r1[0, 1] * r2[1, 0] + r1[1, 1] * r2[0, 0]
        # SurRoL uses arctan(x / y), not arctan2: the angle is folded into (-pi/2, pi/2]
        return float(np.arctan(x / y)) if y != 0.0 else float(np.copysign(np.pi / 2, x))

    def cvc(self, action: np.ndarray) -> bool:
        """'cVc': a camera velocity command turned into an RCM-compatible joint step.

        The end-effector may only move along its own axis and rotate (no lateral motion at the remote centre). The
        camera point, ``TIP_DISTANCE`` ahead of the end-effector, must move with velocity ``v_c = CVC_SPEED * action``
        while the rotation about the optical axis follows ``w_z`` (the roll correction) inside the null space of that
        task; the resulting twist is mapped to joints with the pseudo-inverse of the MDH Jacobian.
        """
        joints = self.joints()
        v_cam = CVC_SPEED * np.asarray(action, dtype=np.float64)
        v_cam = v_cam * min(1.0, CVC_SPEED / max(float(np.max(np.abs(v_cam))), 1e-12))
        self.wz = ROLL_GAIN * self.roll_error(joints) * float(np.exp(-ROLL_DECAY * np.linalg.norm(self.pixel_error)))
        rates = _CAMERA_RATES_PINV @ v_cam + _ROLL_RATES * self.wz
        frames = self.frames(joints)
        rotation = frames[-1][:3, :3]
        # SurRoL maps the end-effector twist to the RCM frame with -R (both halves); the action semantics rest on it
        base_twist = np.concatenate([-rotation @ np.array([0.0, 0.0, rates[0]]), -rotation @ rates[1:]])
        return self.move_joints(joints + CVC_GAIN * np.linalg.pinv(kin.jacobian(frames)) @ base_twist)
