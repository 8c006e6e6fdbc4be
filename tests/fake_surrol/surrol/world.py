"""The process's one simulated world, standing in for PyBullet's implicit default client that SurRoL always uses.

Every env instance reads and writes the same bodies, ``reset_simulation`` wipes them all, and ``disconnect`` ends
the world for every instance, as with SurRoL's calls without ``physicsClientId``.
"""

from __future__ import annotations

import numpy as np

BODIES: dict[str, np.ndarray] = {}
_STATE = {"connected": False}


def connect() -> None:
    """Connect to the (one) world."""
    _STATE["connected"] = True


def disconnect() -> None:
    """Disconnect the world, for every instance."""
    _STATE["connected"] = False
    BODIES.clear()


def reset_simulation() -> None:
    """Remove every body, whichever instance loaded it."""
    _check()
    BODIES.clear()


def set_body(name: str, value: np.ndarray) -> None:
    """Create or move a body."""
    _check()
    BODIES[name] = np.array(value, dtype=np.float64)


def get_body(name: str) -> np.ndarray:
    """The state of a body."""
    _check()
    return BODIES[name].copy()


def _check() -> None:
    if not _STATE["connected"]:
        raise RuntimeError("Not connected to physics server.")
