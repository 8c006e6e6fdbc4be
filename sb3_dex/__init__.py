"""sb3_dex: DEX (Demonstration-guided EXploration) for Stable-Baselines3."""

import logging

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer, DemoSamples
from sb3_dex.compat import surrol as _surrol  # noqa: F401  (registers the SurRoL/<Task>-v0 ids; SurRoL loads lazily)
from sb3_dex.demos import Demonstrations, Episode, collect_demonstrations
from sb3_dex.dex import DEX, DEXPolicy
from sb3_dex.estimators import BCExpert, ExpertEstimator, KNNExpert
from sb3_dex.prodex import ProDEX
from sb3_dex.version import __version__

_logger = logging.getLogger("sb3_dex")
if not _logger.handlers and not logging.getLogger().handlers:
    # DEX reports what it does on the user's behalf (collecting demos, CPU fallback, ...): visible unless configured
    _handler = logging.StreamHandler()
    _handler.setFormatter(logging.Formatter("%(message)s"))
    _logger.addHandler(_handler)
    _logger.setLevel(logging.INFO)

__all__ = [
    "DEX",
    "BCExpert",
    "DEXPolicy",
    "DemoHerReplayBuffer",
    "DemoReplayBuffer",
    "DemoSamples",
    "Demonstrations",
    "Episode",
    "ExpertEstimator",
    "KNNExpert",
    "ProDEX",
    "__version__",
    "collect_demonstrations",
]
