"""Scene pieces of the ECM tasks: ground, coloured cubes with rejection sampling, moving-target trajectory."""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.interpolate import CubicSpline

from surgical_envs.sim import Simulation

#: the first ten of the usual list of twenty distinct colours (RGB 0-255); the target cube is the first (red)
CUBE_COLOURS = (
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
)
CUBE_MASS = 0.1
GROUND_COLOUR = (0.9, 0.9, 0.92, 1.0)
#: top surface of the ground (SurRoL's plane sits 1 mm below z = 0)
GROUND_HEIGHT = -0.001


class Hideable:
    """Bodies whose (single-colour) visual can be switched off for a render.

    A switched-off body is skipped by the TinyRenderer (it neither draws it nor writes it into the segmentation mask),
    which is how the endoscope renders only what can change the target's mask. Hidden is the resting state; pictures
    show everything.

    :param sim: the world of the bodies
    :param enabled: ``False`` keeps every body visible at all times (GUI mode)
    """

    def __init__(self, sim: Simulation, enabled: bool = True):
        self.sim = sim
        self.enabled = enabled
        self._colours: dict[int, list[float]] = {}
        self._visible: dict[int, bool] = {}

    def add(self, body: int, colour: tuple[float, ...]) -> None:
        """Register a body (its visual must have colour ``colour``)."""
        self._colours[body] = list(colour)
        self._visible[body] = True
        self.set_visible(body, False)

    def set_visible(self, body: int, visible: bool) -> None:
        """Show or hide one body (no-op if it is already in that state)."""
        visible = visible or not self.enabled
        if self._visible[body] != visible:
            colour = self._colours[body] if visible else [*self._colours[body][:3], 0.0]
            self.sim.call(pb.changeVisualShape, body, -1, rgbaColor=colour)
            self._visible[body] = visible

    def show_all(self) -> list[int]:
        """Make every body visible; returns those that were hidden (pass them to :meth:`hide`)."""
        hidden = [body for body, visible in self._visible.items() if not visible]
        for body in hidden:
            self.set_visible(body, True)
        return hidden

    def hide(self, bodies: list[int]) -> None:
        """Hide ``bodies``."""
        for body in bodies:
            self.set_visible(body, False)


def make_ground(sim: Simulation, hideable: Hideable) -> int:
    """The static ground: a collision plane, drawn by a second, collision-free plane 1 mm below it (hideable).

    PyBullet draws a plane shape without a visual with its built-in checker pattern. The drawn plane is lowered because
    resting cubes sink into the collision plane by the contact slop (about 0.01 mm): a surface drawn exactly at the
    plane would z-fight with their bottom edges.

    :return: body id of the collision plane
    """
    plane = sim.call(pb.createCollisionShape, pb.GEOM_PLANE)
    ground = sim.call(pb.createMultiBody, 0.0, plane, -1, [0.0, 0.0, GROUND_HEIGHT])
    sim.call(pb.changeVisualShape, ground, -1, rgbaColor=[1.0, 1.0, 1.0, 0.0])
    floor = sim.call(pb.createMultiBody, 0.0, plane, -1, [0.0, 0.0, GROUND_HEIGHT - 0.001])
    sim.call(pb.setCollisionFilterGroupMask, floor, -1, 0, 0)
    hideable.add(floor, GROUND_COLOUR)
    return ground


def cube_colour(index: int) -> tuple[float, float, float, float]:
    """RGBA colour of cube ``index``: 0 is the red target, distractors take the next nine colours twice each."""
    rgb = CUBE_COLOURS[0] if index == 0 else CUBE_COLOURS[1 + (index - 1) % (len(CUBE_COLOURS) - 1)]
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, 1.0)


class Cubes:
    """``count`` dynamic cubes of edge ``size`` (0.1 kg); cube 0 is the target.

    Cubes use maximal coordinates, which lets them sleep: :meth:`rest` puts them to sleep once the scene has settled,
    and a sleeping cube wakes up as soon as something touches it (and may fall asleep again after 2 s at rest). Resting
    cubes then cost no solver time, which is most of a tracking step's physics. A target that must be pinned to the
    world by a constraint (``pinned_target``) is a reduced-coordinate body instead, as PyBullet pins only those, and
    never sleeps.

    :param sim: the world to build them in
    :param count: number of cubes
    :param size: edge length in metres
    :param hideable: visibility switch the cubes are registered with
    :param pinned_target: build the target so that a constraint can pin it to the world
    """

    def __init__(self, sim: Simulation, count: int, size: float, hideable: Hideable, pinned_target: bool = False):
        self.sim = sim
        self.size = size
        #: radius of the sphere around a cube: what the endoscope's occlusion test uses
        self.bounding_radius = float(np.sqrt(3.0) * size / 2.0)
        collision = sim.call(pb.createCollisionShape, pb.GEOM_BOX, halfExtents=[size / 2] * 3)
        self.bodies: list[int] = []
        for index in range(count):
            colour = cube_colour(index)
            visual = sim.call(pb.createVisualShape, pb.GEOM_BOX, halfExtents=[size / 2] * 3, rgbaColor=list(colour))
            maximal = index > 0 or not pinned_target
            body = sim.call(
                pb.createMultiBody, CUBE_MASS, collision, visual, [0.0, 0.0, size / 2], useMaximalCoordinates=maximal
            )
            if maximal:
                sim.call(pb.changeDynamics, body, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
            hideable.add(body, colour)
            self.bodies.append(body)
        #: the bodies that can sleep
        self.sleepers = self.bodies[1:] if pinned_target else list(self.bodies)
        self.spawn = np.zeros((count, 3))

    @property
    def target(self) -> int:
        """Body id of the target cube."""
        return self.bodies[0]

    def positions(self) -> np.ndarray:
        """Current centre positions ``(count, 3)``."""
        return np.array([self.sim.base_pose(body)[0] for body in self.bodies])

    def place(self, body: int, position: np.ndarray, yaw: float) -> None:
        """Put a cube at rest at ``position`` with heading ``yaw``."""
        orientation = pb.getQuaternionFromEuler([0.0, 0.0, yaw])
        self.sim.call(pb.resetBasePositionAndOrientation, body, list(position), orientation)
        self.sim.call(pb.resetBaseVelocity, body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        if body in self.sleepers:
            self.sim.call(pb.changeDynamics, body, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)

    def spawn_at(self, index: int, position: tuple[float, float, float], yaw: float) -> None:
        """Make ``position`` cube ``index``'s spawn point (where :meth:`recover` puts it back) and place it there."""
        self.spawn[index] = position
        self.place(self.bodies[index], self.spawn[index], yaw)

    def rest(self) -> None:
        """Put the cubes that can sleep to sleep (call once they have settled)."""
        for body in self.sleepers:
            self.sim.call(pb.changeDynamics, body, -1, activationState=pb.ACTIVATION_STATE_SLEEP)

    def scatter(
        self,
        rng: np.random.Generator,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        height: float,
        min_distance: float,
        first: int = 0,
        taken: list[np.ndarray] | None = None,
        tries: int = 100,
    ) -> None:
        """Place cubes ``first..`` uniformly with a random heading, at least ``min_distance`` apart (xy).

        Rejection sampling with up to ``tries`` draws per cube; a cube that finds no free spot is put at the origin, as
        SurRoL leaves it at its load pose. ``taken`` holds xy points the cubes must also keep clear of.
        """
        placed = [np.asarray(point)[:2] for point in (taken or [])]
        for index in range(first, len(self.bodies)):
            spot = np.zeros(2)
            for _ in range(tries):
                candidate = np.array([rng.uniform(*x_range), rng.uniform(*y_range)])
                if all(np.linalg.norm(candidate - other) >= min_distance for other in placed):
                    spot = candidate
                    break
            placed.append(spot)
            self.spawn_at(index, (spot[0], spot[1], height), rng.uniform(-3.14, 3.14))

    def recover(self, limit: float = 5.0) -> None:
        """Put back at its spawn point any cube whose pose is not finite or that left the scene (fell or flew off)."""
        poses = [self.sim.base_pose(body) for body in self.bodies]
        positions = np.array([position for position, _ in poses])
        orientations = np.array([orientation for _, orientation in poses])
        lost = ~(np.isfinite(positions).all(axis=1) & np.isfinite(orientations).all(axis=1))
        with np.errstate(invalid="ignore"):
            lost |= (np.abs(positions[:, :2]) > limit).any(axis=1) | (positions[:, 2] < -0.5) | (positions[:, 2] > limit)
        for index in np.flatnonzero(lost):
            self.place(self.bodies[index], self.spawn[index], 0.0)


class LoopTrajectory:
    """A closed random path on the ground: a periodic interpolating cubic spline through twelve random points.

    The workspace is split at a random point near its centre into four quadrants (x right, y up); three points are
    drawn in each and ordered so that the loop runs upper-left (y falling), lower-left (y falling), lower-right (x
    rising), upper-right (x falling) and back. The spline is parameterised by chord length and sampled at ``samples``
    evenly spaced parameters (the last one stops short of the first, so the loop has no repeated sample).

    :param rng: random generator (the env's ``np_random``: the same seed gives the same path)
    :param x_range: workspace x limits
    :param y_range: workspace y limits
    :param samples: number of samples along the loop
    """

    def __init__(
        self, rng: np.random.Generator, x_range: tuple[float, float], y_range: tuple[float, float], samples: int = 2000
    ):
        (x0, x1), (y0, y1) = x_range, y_range
        split_x = rng.uniform((x0 + x1) / 2 - 0.1 * (x1 - x0), (x0 + x1) / 2 + 0.1 * (x1 - x0))
        split_y = rng.uniform((y0 + y1) / 2 - 0.1 * (y1 - y0), (y0 + y1) / 2 + 0.1 * (y1 - y0))

        def quadrant(xs: tuple[float, float], ys: tuple[float, float], key: int, descending: bool) -> np.ndarray:
            points = np.column_stack([rng.uniform(*xs, size=3), rng.uniform(*ys, size=3)])
            order = np.argsort(points[:, key])
            return points[order[::-1] if descending else order]

        points = np.concatenate(
            [
                quadrant((x0, split_x), (split_y, y1), 1, True),
                quadrant((x0, split_x), (y0, split_y), 1, True),
                quadrant((split_x, x1), (y0, split_y), 0, False),
                quadrant((split_x, x1), (split_y, y1), 0, True),
            ]
        )
        closed = np.vstack([points, points[:1]])
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
        spline = CubicSpline(chord / chord[-1], closed, bc_type="periodic")
        #: (samples, 2) xy points along the loop
        self.points = spline(np.linspace(0.0, 1.0, samples, endpoint=False))

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, index: int) -> np.ndarray:
        return self.points[index % len(self.points)]
