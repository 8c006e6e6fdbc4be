"""Bodies built from primitives: the shape description, the builder, and the two kinds of scene object.

Every body here is a PyBullet rigid body in maximal coordinates (``useMaximalCoordinates=True``): contacts between
rigid bodies go through Bullet's plain sequential-impulse solver, which costs a fraction of the multibody contact path
a base-only multibody would take. Inertia is not given: PyBullet derives it from the collision shapes (the bounding box
of the compound), as it does for SurRoL's URDFs, which are loaded without the inertia-from-file flag.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb
from scipy.spatial import ConvexHull

from surgical_envs.sim import Simulation

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)
#: PyBullet crashes on visual shape arrays with more entries than this
MAX_VISUAL_PARTS = 16


@dataclass(frozen=True)
class Part:
    """One primitive of a body, in the body's link frame.

    :param kind: ``"box"`` (``size`` = half extents), ``"cylinder"`` or ``"capsule"`` (``size`` = (radius, length), axis
        along local z), ``"sphere"`` (``size`` = (radius,)) or ``"hull"`` (``vertices``: the convex hull of these points)
    :param size: dimensions, see ``kind``
    :param pos: position of the primitive's centre
    :param orn: orientation quaternion (x, y, z, w)
    :param rgba: colour of the visual shape; ``None`` means the part is not drawn
    :param collide: whether the part has collision geometry
    :param vertices: points of a ``"hull"`` part, shape (n, 3)
    """

    kind: str
    size: tuple[float, ...] = ()
    pos: Vec3 = (0.0, 0.0, 0.0)
    orn: Quat = _IDENTITY
    rgba: tuple[float, float, float, float] | None = None
    collide: bool = True
    vertices: np.ndarray | None = field(default=None, compare=False)

    def scaled(self, scale: float) -> Part:
        """The same part with every length multiplied by ``scale``."""
        vertices = None if self.vertices is None else self.vertices * scale
        return Part(
            self.kind,
            tuple(s * scale for s in self.size),
            (self.pos[0] * scale, self.pos[1] * scale, self.pos[2] * scale),
            self.orn,
            self.rgba,
            self.collide,
            vertices,
        )


_GEOM = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "capsule": pb.GEOM_CAPSULE, "sphere": pb.GEOM_SPHERE}


def _primitive_args(parts: list[Part]) -> dict[str, list]:
    args: dict[str, list] = {"shapeTypes": [], "halfExtents": [], "radii": [], "lengths": []}
    for part in parts:
        if part.kind not in _GEOM:
            raise ValueError(f"unknown primitive kind {part.kind!r}")
        args["shapeTypes"].append(_GEOM[part.kind])
        args["halfExtents"].append(list(part.size) if part.kind == "box" else [0.0, 0.0, 0.0])
        args["radii"].append(part.size[0] if part.kind != "box" else 0.0)
        args["lengths"].append(part.size[1] if part.kind in ("cylinder", "capsule") else 0.0)
    return args


def _hull_faces(vertices: np.ndarray) -> np.ndarray:
    """Outward-oriented triangles of the convex hull of ``vertices`` (indices into ``vertices``)."""
    hull = ConvexHull(vertices)
    centre = vertices.mean(axis=0)
    faces = hull.simplices.copy()
    for face in faces:
        a, b, c = vertices[face]
        if np.dot(np.cross(b - a, c - a), a - centre) < 0:
            face[[1, 2]] = face[[2, 1]]
    return faces


def _obj_collision(pieces: list[np.ndarray]) -> str:
    """OBJ text with one object per convex piece: PyBullet turns each into its own convex hull of one compound."""
    lines: list[str] = []
    first = 1
    for k, verts in enumerate(pieces):
        lines.append(f"o piece{k}")
        lines += [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in verts]
        lines += [f"f {a + first} {b + first} {c + first}" for a, b, c in _hull_faces(verts)]
        first += len(verts)
    return "\n".join(lines) + "\n"


def _obj_visual(pieces: list[np.ndarray]) -> str:
    """OBJ text of the hulls' triangles with one normal per face (flat shading)."""
    lines: list[str] = []
    n = 0
    for verts in pieces:
        for face in _hull_faces(verts):
            a, b, c = verts[face]
            normal = np.cross(b - a, c - a)
            normal /= np.linalg.norm(normal)
            lines += [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in (a, b, c)]
            lines.append(f"vn {normal[0]:.6g} {normal[1]:.6g} {normal[2]:.6g}")
            n += 1
            lines.append(f"f {3 * n - 2}//{n} {3 * n - 1}//{n} {3 * n}//{n}")
    return "\n".join(lines) + "\n"


_mesh_dir: str | None = None


def _mesh_file(text: str) -> str:
    """Path of a mesh file holding ``text``, written once per process and named by its content.

    PyBullet keeps what it loaded from a file name for the life of the process; reusing one name per shape keeps
    hundreds of environments from piling up copies (and it only reads the file once).
    """
    global _mesh_dir
    if _mesh_dir is None:
        _mesh_dir = tempfile.mkdtemp(prefix="surgical_envs_meshes_")
        atexit.register(shutil.rmtree, _mesh_dir, True)
    path = os.path.join(_mesh_dir, hashlib.sha1(text.encode()).hexdigest() + ".obj")
    if not os.path.exists(path):
        with open(path, "w") as f:
            f.write(text)
    return path


def _hull_vertices(parts: list[Part], offset: np.ndarray) -> list[np.ndarray]:
    verts = []
    for p in parts:
        assert p.vertices is not None
        verts.append(np.asarray(p.vertices, dtype=float) + np.asarray(p.pos) - offset)
    return verts


def collision_shape(sim: Simulation, parts: list[Part], frame_offset: Vec3 = (0.0, 0.0, 0.0)) -> int:
    """One compound collision shape from the colliding parts (all primitives, or all convex hulls).

    Convex hulls go through an OBJ file written by :func:`_mesh_file`, one object per hull: PyBullet's
    ``createCollisionShapeArray`` takes no vertex lists.

    :param frame_offset: subtracted from every part position (the shape is expressed relative to this point)
    :return: shape id, or -1 when no part collides
    """
    parts = [p for p in parts if p.collide]
    if not parts:
        return -1
    offset = np.asarray(frame_offset)
    if all(p.kind == "hull" for p in parts):
        path = _mesh_file(_obj_collision(_hull_vertices(parts, offset)))
        return sim.call(pb.createCollisionShape, pb.GEOM_MESH, fileName=path)
    if any(p.kind == "hull" for p in parts):
        raise ValueError("a body's collision parts must be all primitives or all convex hulls")
    return sim.call(
        pb.createCollisionShapeArray,
        **_primitive_args(parts),
        collisionFramePositions=[list(np.asarray(p.pos) - offset) for p in parts],
        collisionFrameOrientations=[list(p.orn) for p in parts],
    )


def visual_shape(sim: Simulation, parts: list[Part], frame_offset: Vec3 = (0.0, 0.0, 0.0)) -> int:
    """The visual shape of the drawn parts: primitives as an array, hulls merged into one triangle mesh.

    :return: shape id, or -1 when nothing is drawn
    """
    parts = [p for p in parts if p.rgba is not None]
    if not parts:
        return -1
    offset = np.asarray(frame_offset)
    hulls = [p for p in parts if p.kind == "hull"]
    if hulls:
        if len(hulls) != len(parts):
            raise ValueError("a body's visual parts must be all primitives or all convex hulls")
        # from a file, not from vertex lists: PyBullet does not free vertex-list visual meshes when a world closes
        path = _mesh_file(_obj_visual(_hull_vertices(hulls, offset)))
        return sim.call(pb.createVisualShape, pb.GEOM_MESH, fileName=path, rgbaColor=list(hulls[0].rgba))
    if len(parts) > MAX_VISUAL_PARTS:
        raise ValueError(f"PyBullet takes at most {MAX_VISUAL_PARTS} visual primitives per body, got {len(parts)}")
    args = _primitive_args(parts)
    args["rgbaColors"] = [list(p.rgba) for p in parts]
    return sim.call(
        pb.createVisualShapeArray,
        **args,
        visualFramePositions=[list(np.asarray(p.pos) - offset) for p in parts],
        visualFrameOrientations=[list(p.orn) for p in parts],
    )


def create_body(
    sim: Simulation,
    parts: list[Part],
    mass: float,
    com: Vec3 = (0.0, 0.0, 0.0),
    friction: float = 1.0,
) -> int:
    """A rigid body from primitives; ``mass = 0`` makes it static.

    :param com: centre of mass in the link frame; PyBullet's base pose of the body is this point
    :param friction: lateral friction (rolling and spinning friction stay 0)
    :return: body id
    """
    col = collision_shape(sim, parts, com)
    vis = visual_shape(sim, parts, com)
    body = sim.call(
        pb.createMultiBody,
        baseMass=mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=[0.0, 0.0, -10.0],
        useMaximalCoordinates=True,
    )
    if col >= 0:
        sim.call(pb.changeDynamics, body, -1, lateralFriction=friction, rollingFriction=0.0, spinningFriction=0.0)
    return body


class Fixture:
    """A static part of the scene (table, tray, peg board), placed once at construction.

    Static bodies are put to sleep so that a resting object next to them costs nothing (Bullet skips pairs in which
    neither body is awake).

    :param sim: the world
    :param parts: the body's primitives in unscaled metres
    :param scale: task scaling (every length is multiplied by it)
    :param position: position of the fixture frame, unscaled metres
    """

    def __init__(self, sim: Simulation, parts: list[Part], scale: float, position: Vec3):
        self.sim = sim
        self.scale = scale
        self.position = np.asarray(position, dtype=float) * scale
        self.body = create_body(sim, [p.scaled(scale) for p in parts], mass=0.0)
        sim.call(pb.resetBasePositionAndOrientation, self.body, self.position.tolist(), list(_IDENTITY))
        sim.call(pb.changeDynamics, self.body, -1, activationState=pb.ACTIVATION_STATE_SLEEP)


class RigidObject:
    """A dynamic object with a centre of mass away from its frame origin and named waypoint frames.

    Waypoint frames are fixed offsets from the object's frame (SurRoL models them as massless child links); they are
    computed from the base pose, so they cost no physics.

    :param sim: the world
    :param parts: primitives in unscaled metres
    :param scale: task scaling
    :param mass: kg (not scaled, as in SurRoL)
    :param com: centre of mass in the object frame, unscaled metres
    :param frames: waypoint frames: (position in unscaled metres, yaw in radians) in the object frame
    """

    def __init__(
        self,
        sim: Simulation,
        parts: list[Part],
        scale: float,
        mass: float,
        com: Vec3 = (0.0, 0.0, 0.0),
        frames: tuple[tuple[Vec3, float], ...] = (),
    ):
        self.sim = sim
        self.scale = scale
        self.com = np.asarray(com, dtype=float) * scale
        self.body = create_body(sim, [p.scaled(scale) for p in parts], mass=mass, com=tuple(self.com))
        sim.call(pb.changeDynamics, self.body, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
        # frame offsets relative to the COM (the inertial frame has the object frame's orientation)
        self._frames = [
            ((np.asarray(pos) * scale - self.com).tolist(), pb.getQuaternionFromEuler((0.0, 0.0, yaw))) for pos, yaw in frames
        ]

    def place(self, position: np.ndarray, orientation: Quat) -> None:
        """Put the object frame (not the COM) at a world pose, at rest and awake."""
        com_pos, _ = pb.multiplyTransforms(list(position), list(orientation), self.com.tolist(), list(_IDENTITY))
        self.set_com_pose(com_pos, orientation)

    def set_com_pose(self, position: tuple[float, ...] | list[float], orientation: tuple[float, ...]) -> None:
        """Put the centre of mass at a world pose, at rest and awake."""
        self.sim.call(pb.resetBasePositionAndOrientation, self.body, list(position), list(orientation))
        self.sim.call(pb.resetBaseVelocity, self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.sim.call(pb.changeDynamics, self.body, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)

    def sleep(self) -> None:
        """Deactivate the object (Bullet sleeping): it costs nothing until an awake body touches it.

        Called once the object has settled at reset; Bullet would put it to sleep by itself after two seconds at
        rest, and wakes it up on contact with an awake body (a finger, a carried object) or a constraint.
        """
        self.sim.call(pb.changeDynamics, self.body, -1, activationState=pb.ACTIVATION_STATE_SLEEP)

    def com_pose(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """World position of the centre of mass (PyBullet's base position) and the orientation."""
        return self.sim.call(pb.getBasePositionAndOrientation, self.body)

    def frame_pose(self, index: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """World pose of waypoint frame ``index``."""
        pos, orn = self.sim.call(pb.getBasePositionAndOrientation, self.body)
        offset, rot = self._frames[index]
        return pb.multiplyTransforms(pos, orn, offset, rot)

    def set_color(self, rgba: tuple[float, float, float, float]) -> None:
        """Recolour the object (PegTransfer marks its target block)."""
        self.sim.call(pb.changeVisualShape, self.body, -1, rgbaColor=list(rgba))


class Marker:
    """A visual-only sphere (the goal marker): no collision, no mass, no cost in the physics.

    :param sim: the world
    :param radius: world units of the task
    :param rgba: colour
    :param position: where it waits until the first :meth:`place`
    """

    def __init__(
        self,
        sim: Simulation,
        radius: float,
        rgba: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.5),
        position: Vec3 = (0.0, 0.0, 0.0),
    ):
        self.sim = sim
        vis = sim.call(pb.createVisualShape, pb.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))
        self.body = sim.call(
            pb.createMultiBody, baseMass=0.0, baseVisualShapeIndex=vis, basePosition=list(position), useMaximalCoordinates=True
        )

    def place(self, position: np.ndarray) -> None:
        """Move the marker."""
        self.sim.call(pb.resetBasePositionAndOrientation, self.body, list(map(float, position)), list(_IDENTITY))
