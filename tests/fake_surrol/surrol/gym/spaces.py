"""Old-gym-style spaces (the attributes the adapter reads), since the old ``gym`` package is not installed here."""

from __future__ import annotations

from collections import OrderedDict

import numpy as np


class Box:
    """An old gym Box: ``low``, ``high``, ``shape``, ``dtype``.

    :param low: lower bound (scalar)
    :param high: upper bound (scalar)
    :param shape: shape
    :param dtype: dtype name, e.g. ``"float32"``
    """

    def __init__(self, low: float, high: float, shape: tuple[int, ...], dtype: str):
        self.dtype = np.dtype(dtype)
        self.shape = tuple(shape)
        self.low = np.full(shape, low, dtype=self.dtype)
        self.high = np.full(shape, high, dtype=self.dtype)


class Dict:
    """An old gym Dict: ``spaces``, an OrderedDict sorted by key (as old gym sorts a plain dict).

    :param spaces: the sub-spaces
    """

    def __init__(self, spaces: dict[str, Box]):
        self.spaces = OrderedDict(sorted(spaces.items()))
