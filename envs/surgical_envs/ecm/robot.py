"""The ECM as the robot of a task: the arm, its endoscope and one of SurRoL's three action modes."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from surgical_envs.ecm.arm import ECM
from surgical_envs.ecm.camera import Endoscope
from surgical_envs.ecm.scene import Hideable
from surgical_envs.sim import Simulation

#: 'dmove' (camera-eye displacement), 'cVc' (camera velocity) or 'droll' (camera roll), see :class:`ECM`
ACTION_MODES = ("dmove", "cVc", "droll")
#: bounds of the robot state: eye position in the RCM frame (m; the eye is never 0.26 m from the RCM) and Euler angles
ROBOT_STATE_HIGH = (1.0, 1.0, 1.0, np.pi, np.pi, np.pi)


class EcmRobot:
    """The endoscope arm and its camera, driven in one action mode.

    :param sim: the world
    :param hideable: visibility switch of the scene bodies (the endoscope hides what cannot change its centroid)
    :param action_mode: one of :data:`ACTION_MODES`
    """

    def __init__(self, sim: Simulation, hideable: Hideable, action_mode: str):
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.action_mode = action_mode
        self.arm = ECM(sim)
        self.endoscope = Endoscope(sim, self.arm, hideable)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1 if action_mode == "droll" else 3,), dtype=np.float32)
        #: the last command was outside the joint limits and was dropped
        self.command_dropped = False

    def reset(self, joints: np.ndarray) -> None:
        """Put the arm at ``joints``, at rest, with a cleared camera controller."""
        self.arm.reset(joints)
        self.command_dropped = False

    def apply_action(self, action: np.ndarray) -> None:
        """Command the arm in the action mode; a command past a joint limit is dropped (see :attr:`command_dropped`)."""
        if self.action_mode == "dmove":
            accepted = self.arm.dmove(action)
        elif self.action_mode == "droll":
            accepted = self.arm.droll(action)
        else:
            accepted = self.arm.cvc(action)
        self.command_dropped = not accepted
