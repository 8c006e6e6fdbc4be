"""DEX policy: SB3's TD3 actor-critic with the reference's observation normaliser built in.

Why the normaliser lives inside the policy (rather than a VecNormalize recipe): the reference normalises
``concat(observation, desired_goal)`` with running statistics that include the demonstrations, clips raw values
to +-200 and normalised values to +-5, with a std floor of 0.01, and shares one statistic for desired and
relabelled goals. Inside the policy this works on a raw env out of the box, is saved and loaded with the model
weights (``policy.pth``), is used by ``predict`` and by exported policies, and gives the kNN estimator the same
state space as the networks. With VecNormalize, DEX switches it off (and says so) to avoid normalising twice.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

GOAL_KEYS = ("achieved_goal", "desired_goal")


def default_input_keys(observation_space: spaces.Space) -> tuple[str, ...] | None:
    """The reference's network input: ``observation`` and ``desired_goal`` for goal envs, every key of other dicts."""
    if not isinstance(observation_space, spaces.Dict):
        return None
    keys = tuple(observation_space.spaces)
    if "observation" in keys and "desired_goal" in keys:
        return ("observation", "desired_goal")
    return keys


class RunningStat(nn.Module):
    """Running mean and std of a vector, kept in float64 buffers so they follow the model's device and state_dict.

    :param dim: vector size
    :param eps: floor of the std (the reference uses 0.01)
    """

    def __init__(self, dim: int, eps: float):
        super().__init__()
        self.eps = eps
        self.register_buffer("count", th.zeros((), dtype=th.float64))
        self.register_buffer("total", th.zeros(dim, dtype=th.float64))
        self.register_buffer("total_sq", th.zeros(dim, dtype=th.float64))
        self.register_buffer("mean", th.zeros(dim))
        self.register_buffer("std", th.ones(dim))

    def update(self, values: np.ndarray) -> None:
        values = th.as_tensor(values.reshape(len(values), -1), dtype=th.float64, device=self.total.device)
        self.count += len(values)
        self.total += values.sum(0)
        self.total_sq += (values**2).sum(0)
        mean = self.total / self.count
        var = (self.total_sq / self.count - mean**2).clamp(min=self.eps**2)
        self.mean.copy_(mean)
        self.std.copy_(var.sqrt())


class ObservationNormalizer(nn.Module):
    """Normalise and concatenate the input keys of an observation: ``clip((clip(x, +-c_raw) - mean) / std, +-c)``.

    Goal keys share one statistic (relabelled goals are achieved goals), as in the reference.

    :param observation_space: Box or Dict observation space
    :param input_keys: dict keys fed to the networks, in order (None for Box spaces)
    :param enabled: if False the module only flattens and concatenates
    :param raw_clip: clip applied to raw values before statistics and normalisation
    :param norm_clip: clip applied to normalised values
    :param eps: std floor
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        input_keys: tuple[str, ...] | None,
        enabled: bool = True,
        raw_clip: float = 200.0,
        norm_clip: float = 5.0,
        eps: float = 0.01,
    ):
        super().__init__()
        self.input_keys = input_keys
        self.raw_clip = raw_clip
        self.norm_clip = norm_clip
        self.register_buffer("enabled", th.tensor(enabled))
        if input_keys is None:
            key_dims = [(None, int(np.prod(observation_space.shape)))]  # type: ignore[arg-type]
        else:
            assert isinstance(observation_space, spaces.Dict)
            key_dims = [(key, int(np.prod(observation_space.spaces[key].shape))) for key in input_keys]  # type: ignore[arg-type]
        self.state_dim = sum(dim for _, dim in key_dims)
        self.stats = nn.ModuleDict({self.group(key): RunningStat(dim, eps) for key, dim in key_dims})

    @staticmethod
    def group(key: str | None) -> str:
        if key is None:
            return "obs"
        return "goal" if key in GOAL_KEYS else key

    def update(self, observations: np.ndarray | dict[str, np.ndarray]) -> None:
        """Add raw observations (a batch) to the running statistics."""
        if isinstance(observations, dict):
            for key, values in observations.items():
                group = self.group(key)
                if group in self.stats:
                    self.stats[group].update(np.clip(values, -self.raw_clip, self.raw_clip))  # type: ignore[operator]
        else:
            self.stats["obs"].update(np.clip(observations, -self.raw_clip, self.raw_clip))  # type: ignore[operator]

    def forward(self, observations: PyTorchObs) -> th.Tensor:
        parts = [(None, observations)] if self.input_keys is None else [(k, observations[k]) for k in self.input_keys]  # type: ignore[index]
        out = []
        for key, values in parts:
            x = values.flatten(1).float()  # type: ignore[union-attr]
            if self.enabled:
                stat = self.stats[self.group(key)]
                x = ((x.clamp(-self.raw_clip, self.raw_clip) - stat.mean) / stat.std).clamp(-self.norm_clip, self.norm_clip)
            out.append(x)
        return th.cat(out, dim=1) if len(out) > 1 else out[0]


class StateExtractor(BaseFeaturesExtractor):
    """Features = the normalised state; the normaliser is shared by actor, critic and their targets.

    :param observation_space: the env's observation space
    :param normalizer: the policy's shared normaliser
    """

    def __init__(self, observation_space: spaces.Space, normalizer: ObservationNormalizer):
        super().__init__(observation_space, features_dim=normalizer.state_dim)
        self.normalizer = normalizer

    def forward(self, observations: PyTorchObs) -> th.Tensor:  # type: ignore[override]
        return self.normalizer(observations)


class DEXPolicy(TD3Policy):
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
    ):
        if features_extractor_class is not StateExtractor:
            raise ValueError("DEXPolicy builds its own state extractor; features_extractor_class cannot be changed")
        if input_keys == "auto":
            resolved: tuple[str, ...] | None = default_input_keys(observation_space)
        elif input_keys == "all":
            resolved = tuple(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        else:
            resolved = tuple(input_keys)
            if not isinstance(observation_space, spaces.Dict) or not set(resolved) <= set(observation_space.spaces):
                raise ValueError(f"input_keys {resolved} are not keys of the observation space {observation_space}")
        self.input_keys = resolved
        self._input_keys_arg = input_keys
        self.normalizer_kwargs = dict(enabled=normalize_observations, raw_clip=raw_clip, norm_clip=norm_clip, eps=norm_eps)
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

    def _build(self, lr_schedule: Schedule) -> None:
        self.normalizer = ObservationNormalizer(self.observation_space, self.input_keys, **self.normalizer_kwargs)  # type: ignore[arg-type]
        super()._build(lr_schedule)

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        return StateExtractor(self.observation_space, self.normalizer)

    def state(self, observations: PyTorchObs) -> th.Tensor:
        """The normalised network input for a batch of (tensor) observations: the space the estimators work in."""
        return self.normalizer(observations)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("features_extractor_class", None)
        data.pop("features_extractor_kwargs", None)
        data.update(
            input_keys=self._input_keys_arg,
            normalize_observations=bool(self.normalizer_kwargs["enabled"]),
            raw_clip=self.normalizer_kwargs["raw_clip"],
            norm_clip=self.normalizer_kwargs["norm_clip"],
            norm_eps=self.normalizer_kwargs["eps"],
        )
        return data


MlpPolicy = DEXPolicy
MultiInputPolicy = DEXPolicy
