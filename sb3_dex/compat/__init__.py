"""Adapters that let sb3_dex train on simulators with other APIs (:mod:`sb3_dex.compat.surrol`: the original SurRoL)."""
