"""The reference's observation normaliser, built into SB3 policies.

Why the normaliser lives inside the policy (rather than a VecNormalize recipe): the reference normalises
``concat(observation, desired_goal)`` with running statistics that include the demonstrations, clips raw values
to +-200 and normalised values to +-5, with a std floor of 0.01, and shares one statistic for desired and
relabelled goals. Inside the policy this works on a raw env out of the box, is saved and loaded with the model
weights (``policy.pth``), is used by ``predict`` and by exported policies, and gives the kNN estimator the same
state space as the networks. With VecNormalize, DEX switches it off (and says so) to avoid normalising twice.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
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

    count: th.Tensor
    total: th.Tensor
    total_sq: th.Tensor
    mean: th.Tensor
    std: th.Tensor

    def __init__(self, dim: int, eps: float):
        super().__init__()
        self.eps = eps
        self.register_buffer("count", th.zeros((), dtype=th.float64))
        self.register_buffer("total", th.zeros(dim, dtype=th.float64))
        self.register_buffer("total_sq", th.zeros(dim, dtype=th.float64))
        self.register_buffer("mean", th.zeros(dim))
        self.register_buffer("std", th.ones(dim))

    def update(self, values: np.ndarray) -> None:
        batch = th.as_tensor(values.reshape(len(values), -1), dtype=th.float64, device=self.total.device)
        self.count += len(batch)
        self.total += batch.sum(0)
        self.total_sq += (batch**2).sum(0)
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

    enabled: th.Tensor
    mean: th.Tensor
    std: th.Tensor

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
        key_dims: list[tuple[str | None, int]]
        if input_keys is None:
            key_dims = [(None, int(np.prod(observation_space.shape)))]  # type: ignore[arg-type]
        else:
            assert isinstance(observation_space, spaces.Dict)
            key_dims = [(key, int(np.prod(observation_space.spaces[key].shape))) for key in input_keys]  # type: ignore[arg-type]
        self.state_dim = sum(dim for _, dim in key_dims)
        self.stats = nn.ModuleDict({self.group(key): RunningStat(dim, eps) for key, dim in key_dims})
        # the statistics laid out like the network input, so that forward() is a handful of ops on one tensor;
        # derived from `stats`, hence not saved but laid out again after loading
        self.register_buffer("mean", th.zeros(self.state_dim), persistent=False)
        self.register_buffer("std", th.ones(self.state_dim), persistent=False)
        self._active = enabled
        self.register_load_state_dict_post_hook(_sync_after_load)

    @staticmethod
    def group(key: str | None) -> str:
        if key is None:
            return "obs"
        return "goal" if key in GOAL_KEYS else key

    def stat(self, key: str | None) -> RunningStat:
        """The statistic that normalises ``key`` (None for Box observations)."""
        return cast(RunningStat, self.stats[self.group(key)])

    def update(self, observations: np.ndarray | dict[str, np.ndarray]) -> None:
        """Add raw observations (a batch) to the running statistics."""
        if isinstance(observations, dict):
            for key, values in observations.items():
                if self.group(key) in self.stats:
                    self.stat(key).update(np.clip(values, -self.raw_clip, self.raw_clip))
        else:
            self.stat(None).update(np.clip(observations, -self.raw_clip, self.raw_clip))
        self._lay_out()

    def _lay_out(self) -> None:
        keys: tuple[str | None, ...] = (None,) if self.input_keys is None else self.input_keys
        self.mean.copy_(th.cat([self.stat(key).mean for key in keys]))
        self.std.copy_(th.cat([self.stat(key).std for key in keys]))

    def set_enabled(self, enabled: bool) -> None:
        """Switch normalisation on or off (off: the module only flattens and concatenates)."""
        self.enabled.fill_(enabled)
        self._sync()

    def _sync(self) -> None:
        # a Python copy of the flag: reading the tensor in every forward would cost a device sync on CUDA
        self._active = bool(self.enabled)

    def forward(self, observations: PyTorchObs) -> th.Tensor:
        if self.input_keys is None:
            x = observations.flatten(1).float()  # type: ignore[union-attr]
        else:
            x = th.cat([observations[key].flatten(1) for key in self.input_keys], dim=1).float()  # type: ignore[index]
        if not self._active:
            return x
        return ((x.clamp(-self.raw_clip, self.raw_clip) - self.mean) / self.std).clamp(-self.norm_clip, self.norm_clip)


def _sync_after_load(module: ObservationNormalizer, incompatible_keys: Any) -> None:
    module._lay_out()
    module._sync()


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


class NormalizedInputMixin:
    """Gives an SB3 actor-critic policy a shared :class:`ObservationNormalizer` as the features extractor of every net.

    Subclasses call :meth:`_init_normalizer` before the SB3 policy constructor (which calls ``_build``).
    """

    normalizer: ObservationNormalizer
    observation_space: spaces.Space

    def _init_normalizer(
        self,
        observation_space: spaces.Space,
        input_keys: str | tuple[str, ...] | list[str],
        normalize_observations: bool,
        raw_clip: float,
        norm_clip: float,
        norm_eps: float,
    ) -> None:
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

    def _build(self, lr_schedule: Schedule) -> None:
        self.normalizer = ObservationNormalizer(self.observation_space, self.input_keys, **self.normalizer_kwargs)  # type: ignore[arg-type]
        super()._build(lr_schedule)  # type: ignore[misc]

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        return StateExtractor(self.observation_space, self.normalizer)

    def state(self, observations: PyTorchObs) -> th.Tensor:
        """The normalised network input for a batch of (tensor) observations: the space the estimators work in."""
        return self.normalizer(observations)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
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


def check_extractor(features_extractor_class: type[BaseFeaturesExtractor]) -> None:
    if features_extractor_class is not StateExtractor:
        raise ValueError("this policy builds its own state extractor; features_extractor_class cannot be changed")
