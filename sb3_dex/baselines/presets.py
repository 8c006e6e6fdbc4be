"""Every method of the DEX paper's comparison by name: the class and the constructor settings that make it.

The classes' defaults are the DEX reference's settings (learning rates, batch 128, 1000 warm-up steps except AWAC,
40 gradient steps per 50 env steps, 3x256 nets, HER future k = 4 on goal envs, the reference normaliser inside the
policy), so most presets add nothing; the DEX ablations are configurations, not classes.

The normalised DDPG, TD3 and SAC are ``ddpg_norm``, ``td3_norm`` and ``sac_norm`` here as in the zoo (their
``zoo_name``): ``ddpg``, ``td3`` and ``sac`` are SB3's own classes, in rl-zoo3 and everywhere else.

>>> from sb3_dex.baselines import make_model
>>> model = make_model("dex_ra", "NeedlePick-v0", seed=1)  # DEX with guidance in the actor loss only
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv

from sb3_dex.baselines.amp import AMP
from sb3_dex.baselines.awac import AWAC
from sb3_dex.baselines.bc import BC
from sb3_dex.baselines.col import CoL
from sb3_dex.baselines.ddpgbc import DDPGBC
from sb3_dex.baselines.sac import NormalizedSAC
from sb3_dex.baselines.sqil import SQIL
from sb3_dex.baselines.td3 import NormalizedDDPG, NormalizedTD3
from sb3_dex.baselines.vinn import VINN
from sb3_dex.dex import DEX
from sb3_dex.prodex import ProDEX

#: name → (class, constructor keyword arguments on top of the class defaults)
PRESETS: dict[str, tuple[type[BaseAlgorithm], dict[str, Any]]] = {
    # DEX and its ablations (DEX-BC has no reference config: the BC estimator is this project's)
    "dex": (DEX, {}),
    "dex_ac": (DEX, {"guidance": "none"}),
    "dex_ra": (DEX, {"guidance": "actor"}),
    "dex_bc": (DEX, {"expert_estimator": "bc"}),
    # sb3-dex's own method beyond the paper (docs/prodex.md)
    "prodex": (ProDEX, {}),
    # pure RL (no demonstrations), with the reference's normaliser
    "ddpg_norm": (NormalizedDDPG, {}),
    "td3_norm": (NormalizedTD3, {}),
    "sac_norm": (NormalizedSAC, {}),
    # demonstration-guided RL
    "ddpgbc": (DDPGBC, {}),
    "col": (CoL, {}),
    "sqil": (SQIL, {}),
    "awac": (AWAC, {}),
    "amp": (AMP, {}),
    # imitation only
    "bc": (BC, {}),
    "vinn": (VINN, {}),
}

#: name → class (``ALGORITHMS[name]`` loads a model saved by that method: ``ALGORITHMS["sqil"].load(path)``)
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {name: cls for name, (cls, _) in PRESETS.items()}


def preset(name: str, **overrides: Any) -> tuple[type[BaseAlgorithm], dict[str, Any]]:
    """The class and keyword arguments of a method, with ``overrides`` on top (``policy_kwargs`` are merged).

    :param name: a key of :data:`PRESETS`
    :param overrides: constructor arguments that replace or extend the preset's
    :return: the class and the merged keyword arguments
    """
    if name not in PRESETS:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(PRESETS)}")
    cls, kwargs = PRESETS[name]
    merged = {**copy.deepcopy(kwargs), **overrides}
    if "policy_kwargs" in merged:
        # a new dict, so that the same overrides can build several models
        merged["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), **(overrides.get("policy_kwargs") or {})}
    return cls, merged


def make_model(name: str, env: GymEnv | str, policy: str | None = None, **overrides: Any) -> BaseAlgorithm:
    """Build the model of a method on ``env``.

    :param name: a key of :data:`PRESETS`
    :param env: the environment (gymnasium id, env or VecEnv)
    :param policy: policy alias; default ``"MultiInputPolicy"`` for Dict observations, else ``"MlpPolicy"`` (each
        class maps both to the same normalised policy)
    :param overrides: constructor arguments on top of the preset (e.g. ``seed``, ``verbose``, ``learning_starts``)
    :return: the model, not yet trained
    """
    cls, kwargs = preset(name, **overrides)
    if isinstance(env, str):
        # made here, as SB3 would make it, so that its observation space picks the policy
        env = gym.make(env)
    if policy is None:
        dict_obs = isinstance(getattr(env, "observation_space", None), spaces.Dict)
        policy = "MultiInputPolicy" if dict_obs else "MlpPolicy"
    return cls(policy, env, **kwargs)
