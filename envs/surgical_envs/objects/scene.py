"""The objects of the PSM tasks, built from primitives with SurRoL's dimensions (unscaled metres; the task scaling
multiplies every length, not the masses).
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pybullet as pb

from surgical_envs.objects.base import Fixture, Part, RigidObject, Vec3
from surgical_envs.sim import Simulation

TABLE_COLOR = (0.55, 0.45, 0.36, 1.0)
TRAY_COLOR = (0.25, 0.35, 0.45, 1.0)
PAD_COLOR = (0.3, 0.55, 0.35, 1.0)
NEEDLE_COLOR = (0.85, 0.85, 0.85, 1.0)
GAUZE_COLOR = (0.96, 0.96, 0.96, 1.0)
BOARD_COLOR = (0.98, 0.84, 0.74, 1.0)
PEG_COLOR = (0.2, 0.2, 0.2, 1.0)
BLOCK_COLOR = (0.078, 0.494, 0.984, 1.0)
TARGET_COLOR = (1.0, 0.27, 0.23, 1.0)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


class Plane:
    """The ground, 1 mm below z = 0 as in SurRoL (never scaled); static and asleep like the fixtures.

    :param sim: the world
    """

    def __init__(self, sim: Simulation):
        col = sim.call(pb.createCollisionShape, pb.GEOM_PLANE)
        self.body = sim.call(pb.createMultiBody, 0.0, col, -1, [0.0, 0.0, -0.001], useMaximalCoordinates=True)
        sim.call(pb.changeDynamics, self.body, -1, lateralFriction=1.0, activationState=pb.ACTIVATION_STATE_SLEEP)


class Table(Fixture):
    """Table: collision box 0.416 x 0.538 x 0.05 whose top is 0.675 above the table frame; frame at (0.5, 0, 0.001).

    :param sim: the world
    :param scale: task scaling
    """

    #: table frame position (unscaled)
    POSITION: Vec3 = (0.5, 0.0, 0.001)
    #: top surface height above the table frame (unscaled)
    TOP = 0.675

    def __init__(self, sim: Simulation, scale: float):
        legs = [
            Part("box", (0.015, 0.015, 0.3125), (sx * 0.17, sy * 0.24, 0.3125), rgba=TABLE_COLOR, collide=False)
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
        top = Part("box", (0.208, 0.269, 0.025), (0.0, 0.0, 0.65), rgba=TABLE_COLOR)
        super().__init__(sim, [top, *legs], scale, self.POSITION)
        self.top_z = (self.POSITION[2] + self.TOP) * scale


class Tray(Fixture):
    """Tray: thin floor, four invisible 22 mm walls, optionally the foam pad (needle tasks).

    :param sim: the world
    :param scale: task scaling
    :param position: tray frame position (unscaled)
    :param pad: add the 0.101 x 0.170 x 0.0052 pad (top 6.2 mm above the tray frame)
    """

    def __init__(self, sim: Simulation, scale: float, position: Vec3, pad: bool):
        parts = [
            Part("box", (0.060, 0.098, 0.000181), (0.0, 0.0, 0.000181), rgba=TRAY_COLOR),
            Part("box", (0.060, 0.0015, 0.011), (0.0, 0.095, 0.011)),
            Part("box", (0.060, 0.0015, 0.011), (0.0, -0.095, 0.011)),
            Part("box", (0.0015, 0.098, 0.011), (0.058, 0.0, 0.011)),
            Part("box", (0.0015, 0.098, 0.011), (-0.058, 0.0, 0.011)),
            # a low visible rim so that the tray reads as a tray in pictures
            Part("box", (0.060, 0.0015, 0.002), (0.0, 0.0965, 0.002), rgba=TRAY_COLOR, collide=False),
            Part("box", (0.060, 0.0015, 0.002), (0.0, -0.0965, 0.002), rgba=TRAY_COLOR, collide=False),
            Part("box", (0.0015, 0.098, 0.002), (0.0595, 0.0, 0.002), rgba=TRAY_COLOR, collide=False),
            Part("box", (0.0015, 0.098, 0.002), (-0.0595, 0.0, 0.002), rgba=TRAY_COLOR, collide=False),
        ]
        if pad:
            parts.append(Part("box", (0.0505, 0.085, 0.0026), (0.0, 0.0, 0.0036), rgba=PAD_COLOR))
        super().__init__(sim, parts, scale, position)


class PegBoard(Fixture):
    """Peg board 0.103 x 0.154 x 0.022 with 12 pegs (r 1 mm, 28 mm long); peg frames are 22 mm above the board centre.

    :param sim: the world
    :param scale: task scaling
    :param position: board frame position (unscaled)
    """

    #: peg xy offsets in the board frame (unscaled); 0-5 are the +y group, 6-11 the -y group
    PEGS: tuple[tuple[float, float], ...] = (
        (-0.030, 0.043), (-0.010, 0.043), (0.010, 0.043), (-0.030, 0.013), (-0.010, 0.013), (0.010, 0.013),
        (-0.033, -0.027), (0.013, -0.027), (-0.0215, -0.007081), (0.0015, -0.007081), (-0.0215, -0.046919),
        (0.0015, -0.046919),
    )  # fmt: skip
    #: peg frame height above the board frame (unscaled)
    PEG_Z = 0.022

    def __init__(self, sim: Simulation, scale: float, position: Vec3):
        parts = [Part("box", (0.0515, 0.077, 0.011), rgba=BOARD_COLOR)]
        for x, y in self.PEGS:
            parts.append(Part("cylinder", (0.001, 0.028), (x, y, self.PEG_Z)))
            parts.append(Part("cylinder", (0.0015, 0.030), (x, y, self.PEG_Z), rgba=PEG_COLOR, collide=False))
        super().__init__(sim, parts, scale, position)

    def peg_position(self, index: int) -> np.ndarray:
        """World position of peg frame ``index`` (the goal point of PegTransfer)."""
        x, y = self.PEGS[index]
        return self.position + np.array([x, y, self.PEG_Z]) * self.scale


class Needle(RigidObject):
    """40 mm suture needle: a 180 degree arc of radius 20 mm on the -x side of its frame origin (the arc centre).

    Collision: a chain of boxes along the arc chords, 1.6 mm thick (the 0.6 mm wire radius plus the 0.2 mm convex
    margin PyBullet adds to SurRoL's mesh pieces: the needle rests at the same height). Boxes because small capsules
    and cylinders sink into boxes in Bullet at this size, and box-box contacts are the cheapest pair Bullet has.
    The piece count is even so that a chain joint sits exactly at the mid-arc grasp point.
    Mass 10 g, centre of mass at (-2R/pi, 0, 0); waypoint frames 0-5 as in SurRoL.

    :param sim: the world
    :param scale: task scaling
    """

    RADIUS = 0.02
    WIRE = 0.0008
    PIECES = 12
    #: waypoint frames: position (unscaled) and yaw in the needle frame
    FRAMES: tuple[tuple[Vec3, float], ...] = (
        ((0.0, 0.0, 0.0), 0.0),
        ((-0.02, 0.0, 0.0), 0.0),
        ((-0.01414, -0.01414, 0.0), math.radians(45)),
        ((-0.01414, 0.01414, 0.0), math.radians(-45)),
        ((-0.01, -0.01732, 0.0), math.radians(60)),
        ((-0.01, 0.01732, 0.0), math.radians(-60)),
    )

    def __init__(self, sim: Simulation, scale: float):
        r = self.RADIUS
        parts = []
        angles = np.linspace(0.5 * math.pi, 1.5 * math.pi, self.PIECES + 1)
        for a0, a1 in pairwise(angles):
            p0 = np.array([r * math.cos(a0), r * math.sin(a0), 0.0])
            p1 = np.array([r * math.cos(a1), r * math.sin(a1), 0.0])
            chord = p1 - p0
            half = 0.5 * float(np.linalg.norm(chord))
            yaw = math.atan2(chord[1], chord[0])
            parts.append(Part("box", (half, self.WIRE, self.WIRE), tuple(0.5 * (p0 + p1)), _yaw_quat(yaw)))
        visual_angles = np.linspace(0.5 * math.pi, 1.5 * math.pi, 17)
        for a0, a1 in pairwise(visual_angles):
            mid = 0.5 * (a0 + a1)
            length = 2.0 * r * math.sin(0.5 * (a1 - a0))
            # capsule axis is local z: tilt it onto the chord direction (tangent at the chord middle)
            orn = pb.getQuaternionFromEuler((math.pi / 2, 0.0, mid))
            centre = (r * math.cos(mid), r * math.sin(mid), 0.0)
            parts.append(Part("capsule", (0.0005, length), centre, orn, rgba=NEEDLE_COLOR, collide=False))
        super().__init__(sim, parts, scale, mass=0.01, com=(-2.0 * r / math.pi, 0.0, 0.0), frames=self.FRAMES)


class Gauze(RigidObject):
    """Gauze pad: drawn 15 x 25 mm, but colliding as a 4 x 2 x 3 mm box at its origin (as SurRoL's asset). 50 g.

    :param sim: the world
    :param scale: task scaling
    """

    def __init__(self, sim: Simulation, scale: float):
        parts = [
            Part("box", (0.002, 0.001, 0.0015)),
            Part("box", (0.0076, 0.01275, 0.00125), (0.0, 0.0, 0.00135), rgba=GAUZE_COLOR, collide=False),
        ]
        super().__init__(sim, parts, scale, mass=0.05)


class Block(RigidObject):
    """Triangular peg-transfer block, 14.5 mm tall, with a hexagonal through-hole (circumradius 4.8 mm).

    Collision: six convex prisms around the hole (one per hexagon edge, reaching out to the triangle outline), so the
    hole really fits over a peg. Mass 10 g, frame and centre of mass at the triangle centre; waypoint frames 0-2 are
    the side mid-points.

    :param sim: the world
    :param scale: task scaling
    :param rgba: colour
    """

    CORNERS = ((0.0097, 0.0), (-0.005, 0.0085), (-0.005, -0.0085))
    HOLE = 0.0048
    HALF_HEIGHT = 0.00725
    FRAMES: tuple[tuple[Vec3, float], ...] = (
        ((-0.005, 0.0, 0.0), 0.0),
        ((0.0025, 0.00433, 0.0), math.radians(-120)),
        ((0.0025, -0.00433, 0.0), math.radians(120)),
    )

    def __init__(self, sim: Simulation, scale: float, rgba: tuple[float, float, float, float] = BLOCK_COLOR):
        parts = [Part("hull", vertices=v, rgba=rgba) for v in self.pieces()]
        super().__init__(sim, parts, scale, mass=0.01, frames=self.FRAMES)

    @classmethod
    def pieces(cls) -> list[np.ndarray]:
        """Vertices (unscaled) of the six convex prisms that make up the block."""
        corners = np.array(cls.CORNERS)
        # hexagon vertices at 30 + 60k degrees: its flats face the triangle's corners and edges
        hex_angles = [math.radians(30 + 60 * k) for k in range(6)]
        hexagon = [cls.HOLE * np.array([math.cos(a), math.sin(a)]) for a in hex_angles]
        corner_angles = np.arctan2(corners[:, 1], corners[:, 0])
        pieces = []
        for k in range(6):
            a0, a1 = math.radians(30 + 60 * k), math.radians(90 + 60 * k)
            outline = [hexagon[k], cls._ray_hit(corners, a0)]
            for c, ca in zip(corners, corner_angles, strict=True):
                if _angle_between(ca, a0, a1):
                    outline.append(c)
            outline += [cls._ray_hit(corners, a1), hexagon[(k + 1) % 6]]
            xy = np.array(outline)
            pieces.append(np.concatenate([np.c_[xy, np.full(len(xy), z)] for z in (-cls.HALF_HEIGHT, cls.HALF_HEIGHT)]))
        return pieces

    @staticmethod
    def _ray_hit(corners: np.ndarray, angle: float) -> np.ndarray:
        """Where the ray from the centre at ``angle`` leaves the triangle."""
        d = np.array([math.cos(angle), math.sin(angle)])
        best = math.inf
        for i in range(3):
            a, b = corners[i], corners[(i + 1) % 3]
            e = b - a
            den = d[0] * (-e[1]) + d[1] * e[0]
            if abs(den) < 1e-12:
                continue
            t = (a[0] * (-e[1]) + a[1] * e[0]) / den
            s = (d[0] * t - a[0]) * e[0] + (d[1] * t - a[1]) * e[1]
            if t > 0 and -1e-12 <= s / float(e @ e) <= 1 + 1e-12:
                best = min(best, t)
        return best * d


def _angle_between(angle: float, low: float, high: float) -> bool:
    """Whether ``angle`` lies strictly inside the counter-clockwise sector from ``low`` to ``high``."""
    span = (high - low) % (2 * math.pi)
    return 0.0 < (angle - low) % (2 * math.pi) < span
