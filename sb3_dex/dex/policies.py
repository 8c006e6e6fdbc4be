"""Kept for files saved by earlier releases, which name their policy class by this module path."""

from sb3_dex.common.policies import DEXPolicy, NormalizedSACPolicy

MlpPolicy = DEXPolicy
MultiInputPolicy = DEXPolicy

__all__ = ["DEXPolicy", "MlpPolicy", "MultiInputPolicy", "NormalizedSACPolicy"]
