"""The endoscope camera at the tip of the ECM, and the image centroid of a target cube.

The camera looks from the eye (link 3) at the tip point 20 mm ahead, with the end-effector x-axis as "up"; projection:
vertical field of view 60 deg, square 256 x 256 image, near 0.01, far 10. Images come from PyBullet's CPU TinyRenderer.

Speed: the target's centroid needs only the segmentation mask, and only bodies that overlap the target on screen can
change the target's pixels. Before each centroid render every cube whose bounding sphere cannot overlap the target's (as
seen from the eye) or lies wholly behind it is switched off, and the ground (which lies below every cube) stays off; the
target's mask is then pixel-identical to that of a full render (tested) at a fraction of the cost. The projection
matrix is computed once.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from surgical_envs.ecm.arm import ECM, TIP_DISTANCE
from surgical_envs.ecm.scene import Cubes, Hideable
from surgical_envs.sim import Simulation

WIDTH = HEIGHT = 256
FOV = 60.0
NEAR, FAR = 0.01, 10.0
#: focal length in pixels of the 256-pixel image (pinhole equivalent used by the visual-servo experts)
FOCAL = (WIDTH / 2) / np.tan(np.deg2rad(FOV / 2))
#: out-of-view centroids (projected) are clipped to +-this: a point near the camera plane would project arbitrarily far
CENTROID_LIMIT = 10.0
_COLUMNS, _ROWS = np.arange(WIDTH), np.arange(HEIGHT)
#: light of the endoscope pictures
LIGHT_DIRECTION = (10.0, 0.0, 10.0)


class Endoscope:
    """The ECM's camera.

    :param sim: the world
    :param arm: the ECM carrying the camera
    :param hideable: visibility switch of the scene bodies
    """

    def __init__(self, sim: Simulation, arm: ECM, hideable: Hideable):
        self.sim = sim
        self.arm = arm
        self.hideable = hideable
        self.projection = pb.computeProjectionMatrixFOV(FOV, WIDTH / HEIGHT, NEAR, FAR)
        self._projection = np.array(self.projection).reshape(4, 4).T

    def view(self, joints: np.ndarray) -> tuple[float, ...]:
        """View matrix (PyBullet's column-major 16-tuple) for the arm at ``joints``."""
        frame = self.arm.end_frame(joints)
        eye, axis, up = frame[:3, 3], frame[:3, 2], frame[:3, 0]
        return pb.computeViewMatrix(eye.tolist(), (eye + TIP_DISTANCE * axis).tolist(), up.tolist())

    def project(self, view: tuple[float, ...], point: np.ndarray) -> np.ndarray:
        """Normalised image coordinates (x right, y down; the image spans [-1, 1]) of a world point, via NDC.

        Points outside the view give values beyond +-1 (clipped to +-``CENTROID_LIMIT``); a point behind the camera
        gives mirrored values, as the perspective division does.
        """
        clip = self._projection @ np.array(view).reshape(4, 4).T @ np.append(point, 1.0)
        w = clip[3] if abs(clip[3]) > 1e-9 else 1e-9
        return np.clip(np.array([clip[0] / w, -clip[1] / w]), -CENTROID_LIMIT, CENTROID_LIMIT)

    def render(self, joints: np.ndarray, size: int = WIDTH, shadow: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """RGB image and segmentation mask of what the camera sees (every body shown)."""
        hidden = self.hideable.show_all()
        rgb, mask = self.sim.render(
            size, size, self.view(joints), self.projection, segmentation=True, shadow=shadow, light_direction=LIGHT_DIRECTION
        )
        self.hideable.hide(hidden)
        assert mask is not None
        return rgb, mask

    def _select_occluders(self, joints: np.ndarray, cubes: Cubes) -> None:
        """Show the target and the cubes that may cover part of it; hide the rest."""
        eye = self.arm.eye_position(joints)
        offsets = cubes.positions() - eye
        distances = np.linalg.norm(offsets, axis=1)
        radius = cubes.bounding_radius
        directions = offsets / np.maximum(distances, 1e-9)[:, None]
        spread = np.arcsin(np.clip(radius / np.maximum(distances, 1e-9), 0.0, 1.0))
        separation = np.arccos(np.clip(directions @ directions[0], -1.0, 1.0))
        may_cover = (separation <= spread + spread[0] + 1e-3) & (distances - radius <= distances[0] + radius)
        may_cover[0] = True
        for body, visible in zip(cubes.bodies, may_cover, strict=True):
            self.hideable.set_visible(body, bool(visible))

    def target_mask(self, joints: np.ndarray, cubes: Cubes) -> tuple[np.ndarray, tuple[float, ...]]:
        """Boolean mask of the target cube's visible pixels, and the view matrix it was rendered with."""
        self._select_occluders(joints, cubes)
        view = self.view(joints)
        _, mask = self.sim.render(WIDTH, HEIGHT, view, self.projection, segmentation=True)
        assert mask is not None
        return mask == cubes.target, view

    def centroid(self, joints: np.ndarray, cubes: Cubes) -> tuple[bool, np.ndarray]:
        """Whether the target is in view, and its normalised image centroid (x right, y down, image centre 0).

        In view: the centroid of the target's pixels (image moments), ``(u - W/2) / (W/2)``, ``(v - H/2) / (H/2)``.
        Out of view: the target centre projected to NDC (values may exceed +-1), see :meth:`project`.
        """
        mask, view = self.target_mask(joints, cubes)
        count = int(np.count_nonzero(mask))
        if count == 0:
            return False, self.project(view, self.sim.base_pose(cubes.target)[0])
        u = float(mask.sum(axis=0) @ _COLUMNS) / count
        v = float(mask.sum(axis=1) @ _ROWS) / count
        return True, np.array([(u - WIDTH / 2) / (WIDTH / 2), (v - HEIGHT / 2) / (HEIGHT / 2)])
