"""Action validation shared by every env that takes Box actions (the tasks here, and wrappers of other suites)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces


class InvalidActionError(ValueError):
    """An action of the wrong shape, or one holding NaN or infinity."""


def check_action(action: Any, action_space: spaces.Box, owner: str) -> np.ndarray:
    """``action`` as a float64 array of the action space's shape, or :class:`InvalidActionError` saying what is wrong.

    An action with the right number of values in another layout (e.g. a batch of one) is reshaped.

    :param action: the action given to ``step``
    :param action_space: the env's action space
    :param owner: the env's name, for the message
    :return: the action, unclipped
    """
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(f"{owner}: action must be numeric, got {action!r}") from exc
    expected = action_space.shape
    if arr.shape != expected:
        if arr.size == int(np.prod(expected)) and arr.ndim <= 2:
            arr = arr.reshape(expected)
        else:
            raise InvalidActionError(f"{owner}: action must have shape {expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidActionError(f"{owner}: action holds NaN or infinity: {arr}")
    return arr
