"""The dVRK PSM arm as a PyBullet multibody built by our own code (``createMultiBody``, no meshes).

Links (PyBullet indices): 0 outer yaw, 1 outer pitch, 2 insertion, 3 tool roll, 4 wrist pitch, 5 wrist yaw (the EEF),
6 and 7 the jaw fingers. Joint frames follow the modified-DH model in :mod:`surgical_envs.psm.kinematics`, so
PyBullet's joint values are the dVRK joint values (insertion multiplied by the scaling) and link 5's frame is the EEF
frame the analytic IK solves for.

SurRoL's URDF also has a tip link, an RCM link, insertion helpers and a visual-only parallelogram; none of them
collides or is driven by anything but the six joints, so they are left out (the tip is computed from the EEF pose).
Collision geometry exists only where SurRoL has it: the tool shaft (link 3), the wrist-pitch clevis (link 4) and the
two finger boxes (links 6, 7: 1.4 x 10.2 x 1.8 mm, reaching exactly to the tip).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from surgical_envs.psm import kinematics
from surgical_envs.sim import Simulation

ARM_COLOR = (0.85, 0.85, 0.88, 1.0)
TOOL_COLOR = (0.25, 0.25, 0.28, 1.0)
JAW_COLOR = (0.55, 0.55, 0.6, 1.0)

#: jaw opening used during the tasks when the jaw command is "open" (rad)
JAW_OPEN = math.radians(40)
#: finger motor force (SurRoL drives the jaw gently, so grasps start by friction)
JAW_FORCE = 2.0


def _quat(rot: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + rot[0, 0] + rot[1, 1] + rot[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2])) / 2.0, rot[2, 1] - rot[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - rot[0, 0] + rot[1, 1] - rot[2, 2])) / 2.0, rot[0, 2] - rot[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - rot[0, 0] - rot[1, 1] + rot[2, 2])) / 2.0, rot[1, 0] - rot[0, 1])
    return [x, y, z, w]


class Psm:
    """One PSM with a fixed base.

    :param sim: the world
    :param scale: task scaling (every length of the arm is multiplied by it)
    :param position: base position in unscaled metres
    :param yaw: base rotation about world z (rad)
    """

    EEF_LINK = 5
    FINGERS = (6, 7)
    ARM_JOINTS = (0, 1, 2, 3, 4, 5)
    #: links with collision geometry: tool shaft, wrist-pitch clevis, fingers
    COLLIDING_LINKS = (3, 4, 6, 7)
    #: links that SurRoL gives no collision geometry (their boxes only carry inertia)
    MASS_ONLY_LINKS = (0, 1, 2, 5)

    def __init__(self, sim: Simulation, scale: float, position: tuple[float, float, float], yaw: float):
        self.sim = sim
        self.scale = scale
        c, s = math.cos(yaw), math.sin(yaw)
        self.base_rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.base_pos = np.asarray(position, dtype=float) * scale
        self.rcm = self.base_pos + self.base_rot @ (np.asarray(kinematics.RCM_OFFSET) * scale)
        self.tip_offset = kinematics.YAW_TO_TIP * scale
        self.body = self._build()
        for link in range(-1, 8):
            self.sim.call(pb.changeDynamics, self.body, link, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
        for link in self.FINGERS:
            self.sim.call(pb.changeDynamics, self.body, link, lateralFriction=1.0, spinningFriction=0.0, rollingFriction=0.0)
        self.eef_pos = np.zeros(3)
        self.eef_orn: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        self.eef_rot = np.eye(3)
        self.jaw = 0.0
        self._jaw_target: float | None = None

    # ------------------------------------------------------------------------------------------------ building
    def _build(self) -> int:
        s = self.scale
        sim = self.sim
        box = pb.GEOM_BOX

        def visual(shapes: list[tuple[int, list[float], list[float], tuple[float, ...]]]) -> int:
            """Visual shape from (type, box half extents or (radius, length), position, colour), unscaled."""
            return sim.call(
                pb.createVisualShapeArray,
                shapeTypes=[t for t, _, _, _ in shapes],
                halfExtents=[[h * s for h in he] if t == box else [0.0, 0.0, 0.0] for t, he, _, _ in shapes],
                radii=[he[0] * s if t != box else 0.0 for t, he, _, _ in shapes],
                lengths=[he[1] * s if t != box else 0.0 for t, he, _, _ in shapes],
                visualFramePositions=[[x * s for x in pos] for _, _, pos, _ in shapes],
                rgbaColors=[list(rgba) for _, _, _, rgba in shapes],
            )

        def col_box(half: tuple[float, float, float], pos: tuple[float, float, float]) -> int:
            """Collision box from unscaled half extents and centre."""
            return sim.call(
                pb.createCollisionShape, box, halfExtents=[h * s for h in half], collisionFramePosition=[x * s for x in pos]
            )

        cyl = pb.GEOM_CYLINDER
        base_vis = visual([(box, [0.04, 0.05, 0.06], [0.0, 0.0, 0.0], ARM_COLOR)])
        # yaw link: the bar along the yaw axis from the base to the RCM (frame z points from the RCM to the base)
        yaw_vis = visual([(box, [0.02, 0.02, 0.17], [0.0, 0.0, 0.28], ARM_COLOR)])
        # pitch link: the arm behind the RCM (+y of this frame points back up the shaft)
        pitch_vis = visual([(box, [0.015, 0.2, 0.015], [-0.06, 0.25, 0.0], ARM_COLOR)])
        # insertion stage: the sterile adapter and tool housing at the back end of the shaft
        ins_vis = visual([(box, [0.03, 0.03, 0.04], [0.0, 0.0, -0.02], TOOL_COLOR)])
        # tool roll link, frame at the wrist centre, shaft going back along -z
        roll_vis = visual([(cyl, [0.0042, 0.42], [0.0, 0.0, -0.21], TOOL_COLOR)])
        roll_col = col_box((0.004, 0.004, 0.03), (0.0, 0.0, -0.03))
        # wrist pitch clevis between the pitch axis and the yaw axis, 9.1 mm along this frame's x
        clevis_half, clevis_pos = (0.0055, 0.002, 0.0025), (0.0045, 0.0, 0.0)
        clevis_vis = visual([(box, list(clevis_half), list(clevis_pos), TOOL_COLOR)])
        clevis_col = col_box(clevis_half, clevis_pos)
        yaw_link_vis = visual([(box, [0.001, 0.001, 0.001], [0.0, 0.0, 0.0], TOOL_COLOR)])
        finger_half = (0.0007, 0.0051, 0.0009)
        fingers = []
        for side in (1.0, -1.0):
            pos = (side * 0.0007, 0.0051, 0.0)
            fingers.append((col_box(finger_half, pos), visual([(box, list(finger_half), list(pos), JAW_COLOR)])))

        # links without collision in SurRoL still need inertia for their motors to act; these boxes give it and are
        # filtered out of collision detection below
        inertia = [
            col_box((0.02, 0.02, 0.17), (0.0, 0.0, 0.28)),
            col_box((0.015, 0.2, 0.015), (-0.06, 0.25, 0.0)),
            col_box((0.03, 0.03, 0.04), (0.0, 0.0, -0.02)),
            col_box((0.03, 0.03, 0.03), (0.0, 0.0, 0.0)),
        ]
        frames = kinematics.JOINT_FRAMES
        link_pos = [
            [x * s for x in kinematics.RCM_OFFSET],
            [0.0, 0.0, 0.0],
            list(frames[2][0] * s),
            list(frames[3][0] * s),
            [0.0, 0.0, 0.0],
            list(frames[5][0] * s),
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ]
        link_orn = [_quat(frames[i][1]) for i in range(6)] + [[0.0, 0.0, 0.0, 1.0]] * 2
        body = sim.call(
            pb.createMultiBody,
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=base_vis,
            basePosition=self.base_pos.tolist(),
            baseOrientation=_quat(self.base_rot),
            linkMasses=[10.0, 10.0, 5.0, 2.0, 0.5, 0.5, 0.02, 0.02],
            linkCollisionShapeIndices=[*inertia[:3], roll_col, clevis_col, inertia[3], fingers[0][0], fingers[1][0]],
            linkVisualShapeIndices=[yaw_vis, pitch_vis, ins_vis, roll_vis, clevis_vis, yaw_link_vis, *(f[1] for f in fingers)],
            linkPositions=link_pos,
            linkOrientations=link_orn,
            linkInertialFramePositions=[[0.0, 0.0, 0.0]] * 8,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 8,
            linkParentIndices=[0, 1, 2, 3, 4, 5, 6, 6],
            linkJointTypes=[pb.JOINT_REVOLUTE, pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC] + [pb.JOINT_REVOLUTE] * 5,
            linkJointAxis=[[0.0, 0.0, 1.0]] * 8,
        )
        for link in self.MASS_ONLY_LINKS:
            sim.call(pb.setCollisionFilterGroupMask, body, link, 0, 0)
        return body

    def ignore_collisions_with(self, body: int) -> None:
        """Let the tool links pass through a static body.

        Used for the fixtures (table, tray, pad, peg board, ground): the arm's position motors (PyBullet's default
        force, 1e5) always win against a fixture, in SurRoL too, so the jaw reaches the same poses either way; the
        contact only adds a solver fight that costs several normal steps and throws the fingers about.
        """
        for link in self.COLLIDING_LINKS:
            self.sim.call(pb.setCollisionFilterPair, self.body, body, link, -1, 0)

    # ----------------------------------------------------------------------------------------------- kinematics
    def ik(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray | None:
        """Joint values (insertion in metres) for a world EEF pose, or ``None`` if unreachable within the limits."""
        pos_rcm = self.base_rot.T @ (np.asarray(position) - self.rcm) / self.scale
        q = kinematics.inverse(pos_rcm, self.base_rot.T @ rotation)
        if q is None or not kinematics.within_limits(q):
            return None
        return q

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World EEF position (scaled) and rotation for joint values ``q``."""
        pos, rot = kinematics.forward(q)
        return self.rcm + self.base_rot @ pos * self.scale, self.base_rot @ rot

    # ------------------------------------------------------------------------------------------------- control
    def _targets(self, q: np.ndarray) -> list[float]:
        return [q[0], q[1], q[2] * self.scale, q[3], q[4], q[5]]

    def reset_joints(self, q: np.ndarray, jaw: float) -> None:
        """Teleport the arm to joint values ``q`` and jaw opening ``jaw`` (rad), at rest, and hold it there."""
        targets = self._targets(q)
        for joint, value in zip(self.ARM_JOINTS, targets, strict=True):
            self.sim.call(pb.resetJointState, self.body, joint, value, 0.0)
        self.sim.call(pb.resetJointState, self.body, self.FINGERS[0], -0.5 * jaw, 0.0)
        self.sim.call(pb.resetJointState, self.body, self.FINGERS[1], 0.5 * jaw, 0.0)
        self.sim.call(
            pb.setJointMotorControlArray,
            self.body,
            self.ARM_JOINTS,
            pb.POSITION_CONTROL,
            targetPositions=targets,
            targetVelocities=[0.0] * 6,
        )
        self._jaw_target = None
        self.set_jaw(jaw)

    def reset_base(self) -> None:
        """Put the fixed base back at its pose, at rest: a non-finite state that reaches the arm through a weld makes
        even a fixed base's pose non-finite, and joint resets alone do not clear it."""
        self.sim.call(pb.resetBasePositionAndOrientation, self.body, self.base_pos.tolist(), _quat(self.base_rot))
        self.sim.call(pb.resetBaseVelocity, self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def move(self, position: np.ndarray, rotation: np.ndarray) -> bool:
        """Command the EEF to a world pose through the analytic IK.

        As in SurRoL, a pose whose IK solution violates a software joint limit is dropped: the arm keeps its previous
        target.

        :return: whether the command was accepted
        """
        q = self.ik(position, rotation)
        if q is None:
            return False
        self.sim.call(
            pb.setJointMotorControlArray,
            self.body,
            self.ARM_JOINTS,
            pb.POSITION_CONTROL,
            targetPositions=self._targets(q),
        )
        return True

    def set_jaw(self, angle: float) -> None:
        """Drive the jaw to a full opening angle (rad); finger 6 goes to -angle/2, finger 7 to +angle/2."""
        if angle == self._jaw_target:
            return
        self._jaw_target = angle
        self.sim.call(
            pb.setJointMotorControlArray,
            self.body,
            self.FINGERS,
            pb.POSITION_CONTROL,
            targetPositions=[-0.5 * angle, 0.5 * angle],
            forces=[JAW_FORCE, JAW_FORCE],
        )

    # --------------------------------------------------------------------------------------------------- state
    def read(self) -> None:
        """Refresh the cached EEF pose and jaw angle from the simulation."""
        state = self.sim.call(pb.getLinkState, self.body, self.EEF_LINK, computeForwardKinematics=True)
        self.eef_pos = np.array(state[4])
        self.eef_orn = state[5]
        self.eef_rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        fingers = self.sim.call(pb.getJointStates, self.body, self.FINGERS)
        self.jaw = fingers[1][0] - fingers[0][0]

    def euler(self) -> tuple[float, float, float]:
        """EEF orientation as PyBullet's extrinsic X-Y-Z Euler angles (from the last :meth:`read`)."""
        return pb.getEulerFromQuaternion(self.eef_orn)

    def tip_position(self) -> np.ndarray:
        """World position of the jaw tip: 10.2 mm (scaled) along the EEF +y axis (from the last :meth:`read`)."""
        return self.eef_pos + self.eef_rot[:, 1] * self.tip_offset

    def state(self) -> np.ndarray:
        """Robot observation: EEF position (3), EEF Euler angles (3), jaw opening (1)."""
        return np.concatenate([self.eef_pos, self.euler(), [self.jaw]])
