"""One PyBullet physics world per environment instance.

SurRoL runs every task in PyBullet's implicit default client, so two environments in one process share a world.
Here every :class:`Simulation` owns its own client: a train env and an eval env in the same process are isolated,
and :meth:`Simulation.close` releases the world.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pybullet as pb

#: PyBullet's default physics step (SurRoL never changes it).
TIME_STEP = 1.0 / 240.0


class Simulation:
    """A PyBullet world with its own client id.

    The one way the package talks to a world: :meth:`call` or the helpers below, which pass ``physicsClientId``
    explicitly (cheaper than ``pybullet_utils.bullet_client``, which builds a ``functools.partial`` on every attribute
    access). PyBullet's client-free math (quaternions, Euler angles, transforms, camera matrices) is called directly.

    :param gui: open a GUI window (``render_mode="human"``) instead of a headless DIRECT server
    """

    def __init__(self, gui: bool = False):
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client < 0:
            where = " with a GUI (is a display available?)" if gui else ""
            raise RuntimeError("PyBullet could not start a physics server" + where)
        self.gui = gui
        self.call(pb.setTimeStep, TIME_STEP)
        self._substeps = 1
        # sort Bullet's contact pairs: the solver then sees contacts in the same order whatever happened in earlier
        # episodes, so a reused world replays a seed exactly like a fresh one
        self.call(pb.setPhysicsEngineParameter, deterministicOverlappingPairs=1)
        self.call(pb.setGravity, 0, 0, -9.81)
        if gui:
            self.call(pb.configureDebugVisualizer, pb.COV_ENABLE_GUI, 0)

    @property
    def connected(self) -> bool:
        return self.client >= 0 and pb.isConnected(physicsClientId=self.client)

    def call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        """Call a ``pybullet`` function on this world."""
        return fn(*args, **kwargs, physicsClientId=self.client)

    def step(self, n: int) -> None:
        """Advance the physics by ``n`` steps of :data:`TIME_STEP`.

        One ``stepSimulation`` call does all ``n`` steps (PyBullet's ``numSubSteps``): the same result as ``n`` calls of
        one step, without ``n`` round trips through Python. The one difference: PyBullet clears forces applied with
        ``applyExternalForce`` after each call, so such a force now acts during all ``n`` steps instead of the first.
        """
        if n != self._substeps:
            pb.setPhysicsEngineParameter(fixedTimeStep=n * TIME_STEP, numSubSteps=n, physicsClientId=self.client)
            self._substeps = n
        pb.stepSimulation(physicsClientId=self.client)

    def base_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (x, y, z, w) of a body's base (its centre of mass, as in SurRoL)."""
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.asarray(pos), np.asarray(orn)

    def link_pose(self, body: int, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion of a link frame (``link = -1`` is the base)."""
        if link == -1:
            return self.base_pose(body)
        state = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(state[4]), np.asarray(state[5])

    def contact(self, body_a: int, link_a: int, body_b: int) -> bool:
        """Whether ``link_a`` of ``body_a`` touches any part of ``body_b`` (contacts of the last physics step)."""
        return len(pb.getContactPoints(body_a, body_b, linkIndexA=link_a, physicsClientId=self.client)) > 0

    def render(
        self,
        width: int,
        height: int,
        view: list[float] | tuple[float, ...],
        projection: list[float] | tuple[float, ...],
        segmentation: bool = False,
        shadow: bool = False,
        light_direction: tuple[float, float, float] | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Render with the CPU TinyRenderer (no display, EGL or GPU needed).

        :param shadow: cast shadows (a second render pass)
        :param light_direction: direction towards the light (PyBullet's default light if ``None``)
        :return: RGB image ``(height, width, 3)`` uint8 and, if asked, the segmentation mask ``(height, width)`` of body ids
        """
        flags = 0 if segmentation else pb.ER_NO_SEGMENTATION_MASK
        light = {} if light_direction is None else {"lightDirection": list(light_direction)}
        _, _, rgba, _, seg = pb.getCameraImage(
            width,
            height,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=pb.ER_TINY_RENDERER,
            flags=flags,
            shadow=int(shadow),
            physicsClientId=self.client,
            **light,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]
        mask = np.asarray(seg, dtype=np.int32).reshape(height, width) if segmentation else None
        return rgb, mask

    def close(self) -> None:
        if self.client >= 0:
            if pb.isConnected(physicsClientId=self.client):
                pb.disconnect(physicsClientId=self.client)
            self.client = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass
