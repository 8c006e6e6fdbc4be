"""The methods the DEX paper compares against, built on DEX's machinery (demo buffers, normaliser, estimators).

=========  ==============================  ======================================================================
name       class                           what it is
=========  ==============================  ======================================================================
dex        :class:`~sb3_dex.DEX`           DEX
dex_ac     ``DEX(guidance="none")``        DEX without guidance: DDPG + HER with the demos in replay
dex_ra     ``DEX(guidance="actor")``       DEX with guidance in the actor loss only
dex_bc     ``DEX(expert_estimator="bc")``  DEX with a BC network as the expert estimator
ddpg_norm  :class:`NormalizedDDPG`         DDPG + HER as in the reference (action penalty, target clip), no demos
td3_norm   :class:`NormalizedTD3`          SB3's TD3 + HER on the reference's normalised state, no demos
sac_norm   :class:`NormalizedSAC`          SAC + HER as in the reference (action penalty), no demos
ddpgbc     :class:`DDPGBC`                 DDPG + Q-filtered behaviour cloning on demo batches
col        :class:`CoL`                    BC pre-training, then DDPGBC without Q-filter
sqil       :class:`SQIL`                   SAC with rewards 0 (replay) and 1 (demos)
awac       :class:`AWAC`                   offline advantage-weighted actor-critic on demos, then online
amp        :class:`AMP`                    SAC with a discriminator ("adversarial motion prior") reward
bc         :class:`BC`                     behaviour cloning
vinn       :class:`VINN`                   kNN regression over the demos as the policy
=========  ==============================  ======================================================================

The names are those of :func:`make_model` and of the benchmark's ``--algos``, and, for every class (not the DEX
ablations), of rl-zoo3's ``--algo``; ``ddpg``, ``td3`` and ``sac`` stay SB3's own classes.

Every network reads the reference's normalised ``observation ‖ desired_goal`` state (the policy's own normaliser,
statistics of every stored transition and of the demos where a method uses demos), so the comparison with DEX is
fair; goal envs get HER (future, k = 4), plain Box envs a plain replay buffer.
"""

from sb3_dex.baselines.amp import AMP, Discriminator
from sb3_dex.baselines.awac import AWAC
from sb3_dex.baselines.bc import BC, ActorPolicy, BCPolicy
from sb3_dex.baselines.col import CoL
from sb3_dex.baselines.ddpgbc import DDPGBC
from sb3_dex.baselines.imitation import ImitationAlgorithm
from sb3_dex.baselines.presets import ALGORITHMS, PRESETS, make_model, preset
from sb3_dex.baselines.sac import NormalizedSAC
from sb3_dex.baselines.sqil import SQIL
from sb3_dex.baselines.td3 import NormalizedDDPG, NormalizedTD3
from sb3_dex.baselines.vinn import VINN, KNNPolicy, VINNPolicy

__all__ = [
    "ALGORITHMS",
    "AMP",
    "AWAC",
    "BC",
    "DDPGBC",
    "PRESETS",
    "SQIL",
    "VINN",
    "ActorPolicy",
    "BCPolicy",
    "CoL",
    "Discriminator",
    "ImitationAlgorithm",
    "KNNPolicy",
    "NormalizedDDPG",
    "NormalizedSAC",
    "NormalizedTD3",
    "VINNPolicy",
    "make_model",
    "preset",
]
