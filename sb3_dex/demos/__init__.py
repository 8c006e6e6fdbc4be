"""Expert demonstrations: the episode container, the pickle-free file format, collection and caching.

CLI: ``python -m sb3_dex.demos collect --env NeedlePick-v0 -n 100 -o demos.npz`` (see ``--help``).
"""

from sb3_dex.demos.collect import (
    NoExpertError,
    cache_path,
    cached_demonstrations,
    collect_demonstrations,
    default_cache_dir,
    find_expert,
    has_expert,
)
from sb3_dex.demos.dataset import DemoError, Demonstrations, Episode, as_demonstrations, space_description

__all__ = [
    "DemoError",
    "Demonstrations",
    "Episode",
    "NoExpertError",
    "as_demonstrations",
    "cache_path",
    "cached_demonstrations",
    "collect_demonstrations",
    "default_cache_dir",
    "find_expert",
    "has_expert",
    "space_description",
]
