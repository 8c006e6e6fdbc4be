"""The package list in setup.cfg covers every Python package in the source tree."""

from __future__ import annotations

import configparser
from pathlib import Path

ROOT = Path(__file__).parents[2]
ROOTS = {"sb3_dex": ROOT / "sb3_dex", "surgical_envs": ROOT / "envs" / "surgical_envs"}


def test_setup_cfg_lists_every_package():
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    listed = set(config["options"]["packages"].split())
    found = set()
    for name, folder in ROOTS.items():
        for init in folder.rglob("__init__.py"):
            relative = init.parent.relative_to(folder)
            found.add(".".join([name, *relative.parts]))
    assert listed == found, f"missing from setup.cfg: {sorted(found - listed)}; listed but absent: {sorted(listed - found)}"
