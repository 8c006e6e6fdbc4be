"""Scene of the tray tasks (NeedleReach, NeedlePick, GauzeRetrieve): table, tray, one object dropped into it."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from surgical_envs.objects import RigidObject, Tray
from surgical_envs.psm.env import PsmEnv


class TrayTask(PsmEnv):
    """A PSM task whose object is dropped into the tray and settles there.

    The object's frame origin is dropped at (2.75 + U(-0.05, 0.05), U(-0.05, 0.05), 3.436) scaled; the offsets are
    in scaled units as in SurRoL (1 cm real).

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    """

    #: tray frame position (unscaled metres)
    tray_position: ClassVar[tuple[float, float, float]]
    #: whether the tray holds the foam pad
    tray_pad: ClassVar[bool]
    #: height the object is dropped from (scaled)
    DROP_Z = 3.436

    def _build_objects(self) -> None:
        self.tray = Tray(self.sim, self.scaling, self.tray_position, pad=self.tray_pad)
        self.fixtures.append(self.tray.body)
        self.item = self._make_item()
        self.objects.append(self.item)
        if self.has_object:
            self.obj = self.item

    def _make_item(self) -> RigidObject:
        """The object that lies in the tray."""
        raise NotImplementedError

    def _drop_position(self) -> np.ndarray:
        """Random drop point of the object's frame origin."""
        rng = self.np_random
        return np.array([0.55 * self.scaling + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), self.DROP_Z])
