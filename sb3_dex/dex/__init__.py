from sb3_dex.dex.dex import DEX
from sb3_dex.dex.policies import DEXPolicy, MlpPolicy, MultiInputPolicy, NormalizedSACPolicy

__all__ = ["DEX", "DEXPolicy", "MlpPolicy", "MultiInputPolicy", "NormalizedSACPolicy"]
