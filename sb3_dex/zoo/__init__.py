"""rl-zoo3 integration: ``--algo dex`` (and the project's other algorithms) in train, enjoy, record_video and tuning.

After a (non-editable) ``pip install``, a start-up hook registers everything when rl-zoo3 is imported, so rl-zoo3's
own commands work unchanged (``python -m rl_zoo3.train --algo dex --env NeedlePick-v0``). Where the hook cannot run
(editable installs, ``python -S``), ``python -m sb3_dex.zoo train|enjoy|record_video|record_training ...`` takes the
same arguments, and :func:`register_all` registers in a running interpreter. See ``docs/zoo.md``.
"""

from __future__ import annotations

from pathlib import Path


def hyperparams_dir() -> Path:
    """The folder of the packaged hyperparameter files: ``<algo>.yml`` for DEX and every baseline, and ``ddpg.yml``,
    ``td3.yml``, ``sac.yml`` for SB3's own classes.

    Inside the installed package (``sb3_dex/zoo_hyperparams``, copied there when the wheel is built), else the
    repository's top-level ``zoo_hyperparams`` (source checkouts and editable installs).
    """
    package = Path(__file__).resolve().parent.parent
    for folder in (package / "zoo_hyperparams", package.parent / "zoo_hyperparams"):
        if folder.is_dir():
            return folder
    raise FileNotFoundError(f"sb3-dex's zoo_hyperparams folder is missing (looked in {package} and {package.parent})")


def register_all() -> None:
    """Register sb3-dex's algorithms, samplers and YAML names with rl-zoo3 in this process (see :mod:`.plugin`)."""
    from sb3_dex.zoo.plugin import register_all as register

    register()


__all__ = ["hyperparams_dir", "register_all"]
