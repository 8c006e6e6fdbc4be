"""SurRoL's scripted PSM expert: walk a list of waypoints, one action per step.

For each arm the position part is d = (p_wp - p_eef) / (0.01 S), divided by max|d| when that exceeds 1, times the
task gain c; the rotation part is the error of the rotated Euler angle (yaw in yaw mode, pitch in NeedleRegrasp's
pitch mode) times a gain, clipped to a bound, not wrapped, as in SurRoL. In yaw mode the gain is 1: the env turns
30 degrees per unit, so the radian error is used directly as the action. A waypoint is done when for every arm
|a_pos| 0.01 / c (the remaining distance in real metres, before normalisation) and |a_rot| are below the task's
tolerances; the action computed for it is still emitted. After the last waypoint the expert emits the task's idle
action.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ArmTarget:
    """Where one arm should go.

    :param position: EEF target, scaled world units
    :param jaw: jaw action (only the sign matters to the env: < 0 closes)
    :param angle: target of the EEF Euler angle the env rotates (yaw, or pitch in pitch mode; rad), ``None`` for no
        rotation
    """

    position: np.ndarray
    jaw: float
    angle: float | None = None


@dataclass(frozen=True)
class ExpertGains:
    """Task constants of the waypoint expert.

    :param gain: position gain c
    :param position_tolerance: completion distance, real metres
    :param angle_tolerance: completion bound on |a_rot|
    :param angle_clip: bound of the rotation action
    :param angle_gain: rotation action per radian of angle error
    """

    gain: float
    position_tolerance: float
    angle_tolerance: float = 0.01
    angle_clip: float = 0.4
    angle_gain: float = 1.0


class WaypointExpert:
    """Follows waypoints (each a tuple of per-arm targets) with SurRoL's gains and completion tests.

    :param scale: task scaling S
    :param gains: the task's constants
    :param idle: action after the last waypoint
    """

    def __init__(self, scale: float, gains: ExpertGains, idle: np.ndarray):
        self.scale = scale
        self.gains = gains
        self.idle = np.asarray(idle, dtype=np.float64)
        self.waypoints: list[tuple[ArmTarget, ...]] = []
        self.current = 0

    def plan(self, waypoints: list[tuple[ArmTarget, ...]]) -> None:
        """Start a new plan (called at reset, from the settled scene)."""
        self.waypoints = waypoints
        self.current = 0

    def act(self, positions: list[np.ndarray], angles: list[float]) -> np.ndarray:
        """Action for the arms' observed EEF positions and rotated Euler angles."""
        if self.current >= len(self.waypoints):
            return self.idle.copy()
        g = self.gains
        action = []
        done = True
        for target, pos, angle in zip(self.waypoints[self.current], positions, angles, strict=True):
            d = (target.position - pos) / (0.01 * self.scale)
            largest = float(np.max(np.abs(d)))
            if largest > 1.0:
                d = d / largest
            a_pos = g.gain * d
            a_rot = 0.0
            if target.angle is not None:
                a_rot = float(np.clip(g.angle_gain * (target.angle - angle), -g.angle_clip, g.angle_clip))
            done &= float(np.linalg.norm(a_pos)) * 0.01 / g.gain < g.position_tolerance and abs(a_rot) < g.angle_tolerance
            action.extend([*a_pos, a_rot, target.jaw])
        if done:
            self.current += 1
        return np.array(action)


def grasp_yaw(frame_yaw: float, current_yaw: float) -> float:
    """The jaw is symmetric: of ``frame_yaw`` and ``frame_yaw + pi`` (wrapped to [-pi, pi)), the one closer to
    ``current_yaw`` (plain difference, as the expert's rotation error is not wrapped either)."""
    flipped = float(np.remainder(frame_yaw + 2 * np.pi, 2 * np.pi) - np.pi)
    return frame_yaw if abs(frame_yaw - current_yaw) <= abs(flipped - current_yaw) else flipped
