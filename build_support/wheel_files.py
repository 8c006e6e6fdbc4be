"""setuptools ``build_py`` that adds the rl-zoo3 start-up files and the hyperparameter files to the wheel.

Used by ``setup.cfg`` (``[options] cmdclass``) at build time only; it is not installed. It writes into the build
folder, so the files land in the wheel and in its RECORD (``pip uninstall`` removes them):

* ``sb3_dex_zoo.pth`` and ``sb3_dex_zoo.start`` at the wheel root: the start-up hook of ``_sb3_dex_zoo_hook``
  (the ``.pth`` import line for today's Pythons; the PEP 829 entry point, which supersedes it where supported);
* ``zoo_hyperparams/*.yml`` as ``sb3_dex/zoo_hyperparams/*.yml``.

Editable installs get neither (they link the source tree; ``python -m sb3_dex.zoo`` and the source folder serve them).
"""

from __future__ import annotations

from pathlib import Path

from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent.parent

#: file name at the wheel root -> content
STARTUP_FILES = {
    "sb3_dex_zoo.pth": "import _sb3_dex_zoo_hook; _sb3_dex_zoo_hook.install()\n",
    "sb3_dex_zoo.start": "_sb3_dex_zoo_hook:install\n",
}
HYPERPARAMS_SOURCE = ROOT / "zoo_hyperparams"
HYPERPARAMS_TARGET = Path("sb3_dex") / "zoo_hyperparams"


class BuildPy(build_py):
    """``build_py`` plus the start-up files and the hyperparameter files (not in editable mode)."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        build_lib = Path(self.build_lib)
        for name, content in STARTUP_FILES.items():
            (build_lib / name).write_text(content)
        target = build_lib / HYPERPARAMS_TARGET
        target.mkdir(parents=True, exist_ok=True)
        for source in sorted(HYPERPARAMS_SOURCE.glob("*.yml")):
            self.copy_file(str(source), str(target / source.name))

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs = list(super().get_outputs(include_bytecode))
        if getattr(self, "editable_mode", False):
            return outputs
        build_lib = Path(self.build_lib)
        outputs += [str(build_lib / name) for name in STARTUP_FILES]
        outputs += [str(build_lib / HYPERPARAMS_TARGET / p.name) for p in sorted(HYPERPARAMS_SOURCE.glob("*.yml"))]
        return outputs
