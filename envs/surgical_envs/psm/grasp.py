"""SurRoL's grasp rule: friction first, a weld later, one holder at a time.

* **activate**: when an arm's jaw command is "close", it becomes the holder if nobody holds yet and both of its
  fingers touch the object (contacts of the last physics step, hence one step of latency);
* **attach**: after the physics of a step, a holder without a weld gets one (a fixed constraint from its EEF link to
  the object, max force 20) once the task's lift requirement holds; until then the object is lifted by finger
  friction alone;
* **hold**: while welded, the weld and the holder are dropped when neither finger touches the object any more;
* **release**: an "open" command from the holder drops both.

The holder is one shared value for all arms, so with two arms only one can hold (bimanual hand-over: the holder
opens, then the other arm's "close" can activate).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import pybullet as pb

from surgical_envs.psm.arm import Psm
from surgical_envs.sim import Simulation

#: weld strength (N), SurRoL's value
WELD_FORCE = 20.0


class Grasp:
    """Grasp state of one graspable object shared by one or two arms.

    :param sim: the world
    :param arms: the arms, in processing order (PSM1 first)
    :param body: the graspable object's body id
    """

    def __init__(self, sim: Simulation, arms: Sequence[Psm], body: int):
        self.sim = sim
        self.arms = list(arms)
        self.body = body
        #: index of the arm that holds the object, -1 for none
        self.holder = -1
        #: PyBullet constraint id of the weld, or None
        self.weld: int | None = None

    def retarget(self, body: int) -> None:
        """Make another object the graspable one (PegTransfer picks its target block at reset); nobody may hold."""
        if self.holder >= 0:
            raise RuntimeError("the grasp can only change its object while nobody holds")
        self.body = body

    def reset(self) -> None:
        """Nobody holds, no weld."""
        self._drop_weld()
        self.holder = -1

    def touching(self, arm_index: int) -> tuple[bool, bool]:
        """Whether each finger of an arm touches the object (contacts of the last physics step)."""
        arm = self.arms[arm_index]
        return tuple(self.sim.contact(arm.body, link, self.body) for link in arm.FINGERS)  # type: ignore[return-value]

    def try_activate(self, arm_index: int) -> None:
        """Jaw command "close" from an arm: it becomes the holder if free and both fingers touch."""
        if self.holder < 0 and all(self.touching(arm_index)):
            self.holder = arm_index

    def attach_to(self, arm_index: int) -> None:
        """Make an arm the holder and weld the object to it where it is now, skipping the contact test and the lift rule.

        For tasks that start with the object in the jaw (NeedleRegrasp): the weld holds the object while the jaw closes.
        """
        self.reset()
        self.holder = arm_index
        self._attach(arm_index)

    def release(self, arm_index: int) -> None:
        """Jaw command "open" from an arm: if it is the holder, let go."""
        if self.holder == arm_index:
            self._drop_weld()
            self.holder = -1

    def update(self, lift_reached: Callable[[int], bool]) -> None:
        """After the physics of a step: weld once lifted, or drop a weld whose fingers lost the object.

        :param lift_reached: the task's lift requirement, given the holder's index
        """
        if self.holder < 0:
            return
        if self.weld is None:
            if lift_reached(self.holder):
                self._attach(self.holder)
        elif not any(self.touching(self.holder)):
            self.release(self.holder)

    def _attach(self, arm_index: int) -> None:
        arm = self.arms[arm_index]
        eef_pos, eef_orn = self.sim.call(pb.getLinkState, arm.body, arm.EEF_LINK, computeForwardKinematics=True)[4:6]
        obj_pos, obj_orn = self.sim.call(pb.getBasePositionAndOrientation, self.body)
        inv_pos, inv_orn = pb.invertTransform(eef_pos, eef_orn)
        rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
        self.weld = self.sim.call(
            pb.createConstraint,
            arm.body,
            arm.EEF_LINK,
            self.body,
            -1,
            pb.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            parentFramePosition=rel_pos,
            childFramePosition=[0.0, 0.0, 0.0],
            parentFrameOrientation=rel_orn,
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
        )
        self.sim.call(pb.changeConstraint, self.weld, maxForce=WELD_FORCE)

    def _drop_weld(self) -> None:
        if self.weld is not None:
            self.sim.call(pb.removeConstraint, self.weld)
            self.weld = None
