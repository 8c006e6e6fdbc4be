"""The algorithms that sb3-dex offers to rl-zoo3, by ``--algo`` name.

Two sources, merged: :data:`ALGOS` (one line per algorithm) and every algorithm class that the modules in
:data:`ALGORITHM_MODULES` export in ``__all__`` (registered under the class attribute ``zoo_name`` if it has one,
else under its lower-case class name). A module that does not exist is skipped; one that fails to import is reported
and skipped, so one broken baseline never hides DEX.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
from collections.abc import Iterator

from stable_baselines3.common.base_class import BaseAlgorithm

logger = logging.getLogger("sb3_dex.zoo")

#: ``--algo`` name -> ``"module:Class"``
ALGOS: dict[str, str] = {
    "dex": "sb3_dex.dex:DEX",
    "prodex": "sb3_dex.prodex:ProDEX",
}

#: modules whose exported algorithm classes are registered as well
ALGORITHM_MODULES: tuple[str, ...] = ("sb3_dex.baselines",)

_loaded: dict[str, type[BaseAlgorithm]] | None = None


def zoo_name(algorithm: type[BaseAlgorithm]) -> str:
    """The ``--algo`` name of an exported algorithm class: its ``zoo_name`` attribute, else its lower-case name."""
    # the class's own attribute only: a subclass (AMP of NormalizedSAC, say) is an algorithm of its own
    return str(vars(algorithm).get("zoo_name", algorithm.__name__.lower()))


def _exported_algorithms(module_name: str) -> Iterator[type[BaseAlgorithm]]:
    if importlib.util.find_spec(module_name) is None:
        return
    module = importlib.import_module(module_name)
    for name in getattr(module, "__all__", ()):
        value = getattr(module, name, None)
        if isinstance(value, type) and issubclass(value, BaseAlgorithm) and vars(value).get("zoo_name", "") is not None:
            yield value


def registered_algorithms() -> dict[str, type[BaseAlgorithm]]:
    """``--algo`` name -> class of every algorithm sb3-dex registers (imported once, then cached)."""
    global _loaded
    if _loaded is None:
        found: dict[str, type[BaseAlgorithm]] = {}
        for name, target in ALGOS.items():
            module_name, _, class_name = target.partition(":")
            found[name] = getattr(importlib.import_module(module_name), class_name)
        for module_name in ALGORITHM_MODULES:
            try:
                for algorithm in _exported_algorithms(module_name):
                    found.setdefault(zoo_name(algorithm), algorithm)
            except Exception as exc:
                logger.warning(
                    "sb3-dex: %s could not be imported (%s: %s); its algorithms are not registered.",
                    module_name,
                    type(exc).__name__,
                    exc,
                )
        _loaded = found
    return dict(_loaded)
