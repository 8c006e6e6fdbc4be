"""The critics' values of normalised states, as every off-policy algorithm of the project computes them.

The networks of the policies of :mod:`sb3_dex.common.policies` read the normalised state, which the algorithms
compute once per minibatch; these functions call an SB3 critic's Q-networks on it directly, skipping the features
extractor that SB3's ``critic(obs, actions)`` would run again at every call.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.policies import ContinuousCritic


def q_values(
    critic: ContinuousCritic, states: th.Tensor, actions: th.Tensor, first_only: bool = False
) -> tuple[th.Tensor, ...]:
    """The critic's Q-values of ``(states, actions)``, from the normalised states (its features) directly."""
    q_input = th.cat([states, actions], dim=1)
    q_networks = critic.q_networks[:1] if first_only else critic.q_networks
    return tuple(q_net(q_input) for q_net in q_networks)


def preferred(
    critic: ContinuousCritic, states: th.Tensor, actions: th.Tensor, proposals: th.Tensor
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Per row, whichever of ``actions`` and ``proposals`` the critic values higher (clipped double Q), its value,
    and whether it is the proposal (ties keep ``actions``)."""
    both = q_values(critic, states.repeat(2, 1), th.cat((actions, proposals)))
    own_q, proposal_q = smallest(both).chunk(2)
    chosen = proposal_q > own_q
    return th.where(chosen, proposals, actions), th.maximum(own_q, proposal_q), chosen


def smallest(values: tuple[th.Tensor, ...]) -> th.Tensor:
    """The elementwise minimum of ``(B, 1)`` Q-values (TD3's clipped double Q; one critic: itself, with no extra op)."""
    if len(values) == 1:
        return values[0]
    return th.min(th.cat(values, dim=1), dim=1, keepdim=True)[0]
