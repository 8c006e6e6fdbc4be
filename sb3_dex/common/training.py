"""Small pieces every ``train()`` uses: an optimiser step, exploration noise, per-call loss means."""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise


def optimize(optimizer: th.optim.Optimizer, loss: th.Tensor) -> th.Tensor:
    """One gradient step of ``optimizer`` on ``loss``; returns the loss, detached (reading its value is left to the
    caller: on a GPU every read waits for the device)."""
    optimizer.zero_grad()
    # gradients for the optimiser's parameters only: e.g. an actor loss through the critic computes no gradients for
    # the critic's weights (SB3 computes them and throws them away at the critic's next zero_grad); frozen parameters
    # (a residual actor's base) get none
    params = [param for group in optimizer.param_groups for param in group["params"] if param.requires_grad]
    loss.backward(inputs=params)
    optimizer.step()
    return loss.detach()


def exploration_noise(
    action_noise: ActionNoise | Literal["auto"] | None, action_space: spaces.Space | None
) -> ActionNoise | None:
    """``"auto"``: Gaussian noise with std 0.1 of the (scaled) action range, the reference's ``noise_eps``."""
    if action_noise == "auto":
        if action_space is None:
            return None
        action_dim = int(np.prod(action_space.shape))  # type: ignore[arg-type]
        return NormalActionNoise(np.zeros(action_dim), 0.1 * np.ones(action_dim))
    return action_noise if isinstance(action_noise, ActionNoise) else None


class TrainLog:
    """Collects per-gradient-step values during one ``train()`` call and records their means as ``train/<key>``.

    Tensors are kept on their device and read once, in :meth:`record`, so the update loop never waits for the device.

    :param prefix: prefix of every key added (e.g. ``"offline_"``)
    """

    def __init__(self, prefix: str = "") -> None:
        self.prefix = prefix
        self.values: defaultdict[str, list[float | th.Tensor]] = defaultdict(list)
        self.summaries: defaultdict[str, list[th.Tensor]] = defaultdict(list)

    def add(self, **values: float | th.Tensor) -> None:
        for key, value in values.items():
            self.values[self.prefix + key].append(value.detach() if isinstance(value, th.Tensor) else float(value))

    def add_summary(self, **values: th.Tensor) -> None:
        """Keep every element of ``values`` (recorded as ``train/<key>_mean``, ``_min`` and ``_max`` over the call)."""
        for key, value in values.items():
            self.summaries[self.prefix + key].append(value.detach())

    def record(self, logger: Logger, **latest: Any) -> None:
        """Record the means, plus ``latest`` values as they are (e.g. ``n_updates``, excluded from tensorboard)."""
        for key, value in latest.items():
            logger.record(f"train/{key}", value, exclude="tensorboard" if key == "n_updates" else None)
        for key, values in self.values.items():
            logger.record(f"train/{key}", _mean(values))
        for key, tensors in self.summaries.items():
            everything = th.cat([tensor.flatten() for tensor in tensors])
            low, high = th.aminmax(everything)
            logger.record(f"train/{key}_mean", everything.mean().item())
            logger.record(f"train/{key}_min", low.item())
            logger.record(f"train/{key}_max", high.item())


def _mean(values: list[float | th.Tensor]) -> float:
    tensors = [value for value in values if isinstance(value, th.Tensor)]
    if len(tensors) == len(values):
        return th.stack(tensors).float().mean().item()
    return float(np.mean([float(value) for value in values]))
