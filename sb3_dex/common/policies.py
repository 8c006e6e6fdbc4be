"""The policies of the off-policy algorithms: SB3's actor-critics whose networks read the normalised
``observation ‖ desired_goal`` state.

:class:`DEXPolicy` is SB3's TD3 actor-critic, the policy of DEX and of every DDPG-family baseline;
:class:`NormalizedSACPolicy` is SB3's SAC actor-critic, the policy of the SAC family (SAC, SQIL, AWAC, AMP). Both
hold the normaliser through :class:`~sb3_dex.normalization.NormalizedInputMixin`.
"""

from __future__ import annotations

import copy
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from sb3_dex.common.critics import preferred
from sb3_dex.normalization import NormalizedInputMixin, StateExtractor, check_extractor


class DEXPolicy(NormalizedInputMixin, TD3Policy):
    """TD3 actor-critic whose networks read the normalised ``observation ‖ desired_goal`` state.

    :param observation_space: observation space (Box or Dict)
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule
    :param net_arch: hidden layers of actor and critic (default 3x256, as in the paper)
    :param activation_fn: activation function (default ReLU)
    :param input_keys: dict keys fed to the networks; ``"auto"``: observation and desired_goal for goal envs (the
        reference's input), every key otherwise; ``"all"``: every key in the space's order (SB3's CombinedExtractor)
    :param normalize_observations: keep running mean/std statistics and normalise the input
    :param raw_clip: clip of raw values before normalising (reference: 200)
    :param norm_clip: clip of normalised values (reference: 5)
    :param norm_eps: std floor (reference: 0.01)
    :param features_extractor_class: kept for SB3 compatibility; only the state extractor is supported
    :param features_extractor_kwargs: kept for SB3 compatibility
    :param normalize_images: kept for SB3 compatibility
    :param optimizer_class: optimizer (default Adam)
    :param optimizer_kwargs: optimizer keyword arguments
    :param n_critics: number of critics (DEX/DDPG: 1)
    :param share_features_extractor: share the (parameter-free) extractor between actor and critic
    :param residual_bound: 0: the actor is one network; above 0: a :class:`BoundedCorrection` of at most this much per
        action dimension added to a base network that the algorithm sets (ProDEX's ``residual``)
    :param act_with_target: act (``predict``, export, and the algorithm's exploration) with the actor's target
        network, the Polyak average of its recent weights, instead of its latest weights (ProDEX's ``averaged_actor``)
    :param choose_proposal: act with whichever of the actor's action and a proposer network's the critics value higher
        (clipped double Q); the proposer has the actor's layers and is set by the algorithm (ProDEX's
        ``deploy_proposal``: its BC estimate)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        input_keys: str | tuple[str, ...] | list[str] = "auto",
        normalize_observations: bool = True,
        raw_clip: float = 200.0,
        norm_clip: float = 5.0,
        norm_eps: float = 0.01,
        features_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 1,
        share_features_extractor: bool = False,
        residual_bound: float = 0.0,
        act_with_target: bool = False,
        choose_proposal: bool = False,
    ):
        check_extractor(features_extractor_class)
        self._init_normalizer(observation_space, input_keys, normalize_observations, raw_clip, norm_clip, norm_eps)
        self.residual_bound = residual_bound
        self.act_with_target = bool(act_with_target)
        self.choose_proposal = bool(choose_proposal)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[256, 256, 256] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )
        if self.choose_proposal:
            mu = self.actor.mu
            self.proposer = copy.deepcopy(mu.base if isinstance(mu, BoundedCorrection) else mu).requires_grad_(False)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        actor = super().make_actor(features_extractor)
        if self.residual_bound:
            # SB3 types mu as a Sequential; its actor only calls it on the states
            actor.mu = BoundedCorrection(actor.mu, self.residual_bound)  # type: ignore[assignment]
        return actor

    @property
    def acting_actor(self) -> nn.Module:
        """The network that acts: the actor, or with ``act_with_target`` its Polyak-averaged target; with
        ``choose_proposal``, the critics' choice between that network's action and the proposer's."""
        actor = self.actor_target if self.act_with_target else self.actor
        return CriticsChoice(actor, self.proposer, self.critic) if self.choose_proposal else actor

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.acting_actor(observation)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        parameters = super()._get_constructor_parameters()
        own = ("residual_bound", "act_with_target", "choose_proposal")
        return {**parameters, **{name: getattr(self, name) for name in own}}


class CriticsChoice(nn.Module):
    """Per observation, whichever of an actor's action and a proposer network's the critics value higher (clipped
    double Q; ties keep the actor's): ProDEX's acting rule, as one module that predicts and exports.

    :param actor: the actor (its features extractor gives the states)
    :param proposer: a network from the states to actions in [-1, 1]
    :param critic: the critics that choose
    """

    def __init__(self, actor: Actor, proposer: nn.Module, critic: ContinuousCritic):
        super().__init__()
        self.actor, self.proposer, self.critic = actor, proposer, critic

    def forward(self, observations: PyTorchObs) -> th.Tensor:
        states = self.actor.extract_features(observations, self.actor.features_extractor)
        return preferred(self.critic, states, self.actor.mu(states), self.proposer(states))[0]


class BoundedCorrection(nn.Module):
    """``clip(base(s) + bound·c(s), -1, 1)``: a base policy plus a learnt correction ``c`` in [-1, 1] (residual policy
    learning, Silver et al., 2018), so the actor never strays further than ``bound`` from its base.

    The base is not trained through this module (its owner sets its weights); the correction's last layer starts at
    zero, so the module starts as its base.

    :param base: the base network, ending in tanh; the correction is a copy of its layers
    :param bound: the largest correction per action dimension
    """

    def __init__(self, base: nn.Sequential, bound: float):
        super().__init__()
        self.bound = bound
        self.correction = copy.deepcopy(base)
        last = [layer for layer in self.correction if isinstance(layer, nn.Linear)][-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.base = base.requires_grad_(False)

    def forward(self, states: th.Tensor) -> th.Tensor:
        return (self.base(states) + self.bound * self.correction(states)).clamp(-1, 1)


class NormalizedSACPolicy(NormalizedInputMixin, SACPolicy):
    """SAC actor-critic (tanh-squashed Gaussian actor, twin critics) whose networks read the normalised state.

    :param observation_space: observation space (Box or Dict)
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule
    :param net_arch: hidden layers of actor and critics (default 3x256, as in the reference)
    :param activation_fn: activation function (default ReLU)
    :param input_keys: dict keys fed to the networks (see :class:`DEXPolicy`)
    :param normalize_observations: keep running mean/std statistics and normalise the input
    :param raw_clip: clip of raw values before normalising (reference: 200)
    :param norm_clip: clip of normalised values (reference: 5)
    :param norm_eps: std floor (reference: 0.01)
    :param use_sde: SB3's state-dependent exploration
    :param log_std_init: initial log std (gSDE only)
    :param use_expln: gSDE's ``expln`` instead of ``exp``
    :param clip_mean: clip of the Gaussian mean (gSDE only)
    :param features_extractor_class: kept for SB3 compatibility; only the state extractor is supported
    :param features_extractor_kwargs: kept for SB3 compatibility
    :param normalize_images: kept for SB3 compatibility
    :param optimizer_class: optimizer (default Adam)
    :param optimizer_kwargs: optimizer keyword arguments
    :param n_critics: number of critics (SAC: 2)
    :param share_features_extractor: share the (parameter-free) extractor between actor and critic
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        input_keys: str | tuple[str, ...] | list[str] = "auto",
        normalize_observations: bool = True,
        raw_clip: float = 200.0,
        norm_clip: float = 5.0,
        norm_eps: float = 0.01,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ):
        check_extractor(features_extractor_class)
        self._init_normalizer(observation_space, input_keys, normalize_observations, raw_clip, norm_clip, norm_eps)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[256, 256, 256] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            use_sde=use_sde,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )
