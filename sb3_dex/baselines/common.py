"""Small pieces every baseline's ``train()`` uses: an optimiser step, exploration noise, per-call loss means."""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise


def optimize(optimizer: th.optim.Optimizer, loss: th.Tensor) -> float:
    """One gradient step of ``optimizer`` on ``loss``; returns the loss value."""
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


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

    :param prefix: prefix of every key added (e.g. ``"offline_"``)
    """

    def __init__(self, prefix: str = "") -> None:
        self.prefix = prefix
        self.values: defaultdict[str, list[float]] = defaultdict(list)

    def add(self, **values: float) -> None:
        for key, value in values.items():
            self.values[self.prefix + key].append(float(value))

    def record(self, logger: Logger, **latest: Any) -> None:
        """Record the means, plus ``latest`` values as they are (e.g. ``n_updates``, excluded from tensorboard)."""
        for key, value in latest.items():
            logger.record(f"train/{key}", value, exclude="tensorboard" if key == "n_updates" else None)
        for key, values in self.values.items():
            logger.record(f"train/{key}", float(np.mean(values)))
