"""Scene objects built from primitives by our own code (no meshes): table, tray, needle, gauze, peg board, blocks."""

from surgical_envs.objects.base import Fixture, Marker, Part, RigidObject, collision_shape, create_body, visual_shape
from surgical_envs.objects.scene import Block, Gauze, Needle, PegBoard, Plane, Table, Tray

__all__ = [
    "Block",
    "Fixture",
    "Gauze",
    "Marker",
    "Needle",
    "Part",
    "PegBoard",
    "Plane",
    "RigidObject",
    "Table",
    "Tray",
    "collision_shape",
    "create_body",
    "visual_shape",
]
