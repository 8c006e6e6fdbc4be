from sb3_dex.prodex.prodex import ProDEX

__all__ = ["ProDEX"]
