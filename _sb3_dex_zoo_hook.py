"""Start-up hook that registers sb3-dex with rl-zoo3 when, and only when, rl-zoo3 is imported.

The wheel ships ``sb3_dex_zoo.pth`` (``import _sb3_dex_zoo_hook; _sb3_dex_zoo_hook.install()``) and, for Python
versions that read PEP 829 start files, ``sb3_dex_zoo.start`` (``_sb3_dex_zoo_hook:install``). Every interpreter of
the environment runs :func:`install` at start-up, so this module must stay cheap: it imports nothing beyond what the
interpreter has already loaded and only puts a finder at the front of ``sys.meta_path``. The finder resolves
nothing itself; for the few rl-zoo3 modules that sb3-dex extends it asks the other finders for the module and, once
the module has run, hands it to ``sb3_dex.zoo.plugin`` (which imports torch and sb3-dex at that point, when rl-zoo3
is importing them anyway). Whatever goes wrong there is reported in one line and never stops the importing program.

Set ``SB3_DEX_ZOO_HOOK=0`` to switch the hook off; ``python -m sb3_dex.zoo`` registers explicitly instead.
"""

from __future__ import annotations

import os
import sys

# `typing` is not loaded at start-up: the annotations below are never evaluated
TYPE_CHECKING = False
if TYPE_CHECKING:
    from importlib.machinery import ModuleSpec
    from types import ModuleType
    from typing import Any

#: the rl-zoo3 modules that sb3-dex extends, in the order rl-zoo3 imports them
TARGETS = ("rl_zoo3.utils", "rl_zoo3.hyperparams_opt", "rl_zoo3.exp_manager")


def _report(name: str, exc: BaseException) -> None:
    sys.stderr.write(
        f"sb3-dex: could not extend {name} ({type(exc).__name__}: {exc}); rl_zoo3 carries on without that part of "
        "sb3-dex ('python -m sb3_dex.zoo' registers explicitly; SB3_DEX_ZOO_HOOK=0 turns this hook off).\n"
    )


def _extend(name: str, module: ModuleType) -> None:
    try:
        from sb3_dex.zoo.plugin import extend

        extend(name, module)
    except Exception as exc:
        _report(name, exc)


class _ExtendingLoader:
    """Runs the real loader, then extends the module. Everything else is the real loader's.

    :param loader: the loader that the other finders returned
    :param name: the module's name
    """

    def __init__(self, loader: Any, name: str) -> None:
        self._loader = loader
        self._name = name

    def __getattr__(self, attribute: str) -> Any:
        return getattr(self._loader, attribute)

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        # the module keeps the real loader, so introspection and reloads see it as if it were not hooked
        module.__loader__ = self._loader
        if getattr(module, "__spec__", None) is not None:
            module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        _extend(self._name, module)


class ZooFinder:
    """Meta path finder that finds rl-zoo3's modules through the other finders and wraps their loader."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> ModuleSpec | None:
        if fullname not in TARGETS:
            return None
        try:
            for finder in sys.meta_path:
                if finder is self or not hasattr(finder, "find_spec"):
                    continue
                spec = finder.find_spec(fullname, path, target)
                if spec is not None:
                    break
            else:
                return None
            if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                spec.loader = _ExtendingLoader(spec.loader, fullname)
            return spec
        except Exception as exc:
            # leave the import to the normal machinery, which reports its own errors
            _report(fullname, exc)
            return None


def install() -> None:
    """Put the finder at the front of ``sys.meta_path`` (once), and extend rl-zoo3 modules imported before."""
    if os.environ.get("SB3_DEX_ZOO_HOOK", "1") == "0":
        return
    if not any(isinstance(finder, ZooFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, ZooFinder())
    for name in TARGETS:
        if name in sys.modules:
            _extend(name, sys.modules[name])
