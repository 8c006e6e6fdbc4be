"""Expert demonstrations: the episode container, the pickle-free file format, collection and caching.

CLI: ``python -m sb3_dex.demos collect --env NeedlePick-v0 -n 100 -o demos.npz`` (see ``--help``).
"""

from sb3_dex.demos.collect import (
    CollectionError,
    NoExpertError,
    cache_path,
    cached_demonstrations,
    collect_demonstrations,
    default_cache_dir,
    find_expert,
    has_expert,
)
from sb3_dex.demos.dataset import (
    DemoEnvMismatchError,
    DemoError,
    DemoFileAccessError,
    DemoFileCorruptError,
    DemoFileError,
    DemoFormatError,
    Demonstrations,
    Episode,
    UntrustedDemoFileError,
    as_demonstrations,
    space_description,
)

__all__ = [
    "CollectionError",
    "DemoEnvMismatchError",
    "DemoError",
    "DemoFileAccessError",
    "DemoFileCorruptError",
    "DemoFileError",
    "DemoFormatError",
    "Demonstrations",
    "Episode",
    "NoExpertError",
    "UntrustedDemoFileError",
    "as_demonstrations",
    "cache_path",
    "cached_demonstrations",
    "collect_demonstrations",
    "default_cache_dir",
    "find_expert",
    "has_expert",
    "space_description",
]
